"""`make demo` (python -m cctm_sim_driver.demo): the live suite under bringup with
--params-file config/sim_realistic.yaml and --record, the scenario, the offline evaluation and
the calibration, and the output folder the README describes: bag/, report/ (CSV and PNGs,
the calibration's too), calibrated_muscle.yaml, steps.csv and logs/. Run once, on the quick
scenario (3 muscles x 3 steps) to keep the suite short; slow (about a minute)."""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys

import pytest
from helpers import ARMS, CONFIG, REPO
from ros_harness import next_domain_id, popen, ros_env

from cctm_model import ArmModel
from cctm_model.bag import BagReader


def test_the_demo_leaves_bag_report_steps_calibration_and_logs(tmp_path):
    out = tmp_path / "demo"
    cmd = [
        sys.executable,
        "-m",
        "cctm_sim_driver.demo",
        "--scenario",
        str(CONFIG / "scenarios" / "quick.yaml"),
        "--out",
        str(out),
    ]
    # popen: the demo (and the suite it brings up) dies with the test process if that is killed
    proc = popen(
        cmd,
        cwd=REPO,
        env=ros_env(next_domain_id()),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        stdout, stderr = proc.communicate(timeout=600)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
        pytest.fail(f"the demo did not finish in 600 s:\n{(stdout + stderr)[-3000:]}")
    text = stdout + stderr
    assert proc.returncode == 0, text
    assert stdout.rstrip().splitlines()[-1] == f"demo: output folder {out}", text[
        -3000:
    ]  # it names its folder at the end

    # bag/: what bringup --record recorded, the suite's topics, naming the arm
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    with BagReader(out / "bag") as r:
        assert r.report.clean, r.report.problems
        counts = {t: i.count for t, i in r.topics.items()}
        assert r.custom_data.get("cctm.arm_config", "").endswith("helical_50mm.yaml")
    for a in arm.actuator_names:
        assert counts[f"/regulators/{a}/pressure"] > 0 and counts[f"/regulators/{a}/setpoint"] > 0, counts
    for topic in ("/equilibrium/twist", "/equilibrium/state", "/camera/tags", "/measured/twist"):
        assert counts[topic] > 0, counts

    # steps.csv: one row per scenario step, the model's prediction and the tags' tip
    with open(out / "steps.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["step"] for r in rows][:3] == ["m1 0 kPa", "m1 190 kPa", "m1 380 kPa"] and len(rows) == 9, rows
    for r in rows:
        assert all(
            math.isfinite(float(r[k]))
            for k in ("curvature_rad", "model_tip_x_m", "tag_tip_x_m", "tip_error_m")
        ), r
    assert (
        float(rows[2]["curvature_rad"]) > 0.5 > float(rows[0]["curvature_rad"])
    )  # m1 at p_max bends the arm

    # report/: cctm-eval's CSV and plots, and the calibration's plots
    report = out / "report"
    with open(report / "summary.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) >= 3  # steps too short under load are left out (noted)
    for png in (
        "curvature.png",
        "tip_error.png",
        "backbones.png",
        "calibration_curvature.png",
        "calibration_tip_error.png",
        "calibration_tag_rms.png",
    ):
        assert (report / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png

    # calibrated_muscle.yaml: an ordinary muscle file, usable for the arm; calibrated_arm.yaml:
    # the arm with its calibrated base-tag mount, pointing at it
    calibrated = arm.with_muscle(out / "calibrated_muscle.yaml")
    assert calibrated.actuator_names == arm.actuator_names
    calibrated_arm = ArmModel.from_yaml(out / "calibrated_arm.yaml")
    assert calibrated_arm.spec.muscle.stiffness == calibrated.spec.muscle.stiffness
    # as much of the base mount as the recording's steps allow (demo.calibration_fit)
    fitted = next(line for line in stdout.splitlines() if line.startswith("demo: calibration of "))
    assert ("base_mount" in fitted) == ("base_mount" in (out / "calibrated_arm.yaml").read_text()), fitted

    # logs/: one per child of bringup, the recorder's included
    logs = {p.stem: p.read_text(errors="replace") for p in (out / "logs").glob("*.log")}
    assert set(logs) == {
        "regulator_sim",
        "camera_sim",
        "model_node",
        "inverse_node",
        "fit_node",
        "recorder",
    }, logs.keys()
    assert "wrote " in logs["recorder"]
    assert not any("Traceback" in t for t in logs.values()), {
        k: t[-500:] for k, t in logs.items() if "Traceback" in t
    }


def test_the_demo_calibrates_as_much_of_the_mount_as_its_steps_allow():
    from cctm_model.calibration.calibrate import CalibrationError, _split
    from cctm_model.calibration.parameters import parse_fit, scalars_of
    from cctm_sim_driver.demo import calibration_fit

    for steps in range(3, 30):
        fit = calibration_fit(steps)
        if fit is None:  # too few for even two parameters
            with pytest.raises(CalibrationError, match="too few steps"):
                _split(steps, 0.3, 0, 2)
        else:
            _split(steps, 0.3, 0, len(scalars_of(parse_fit(fit))))  # cctm-calibrate's rule holds
    assert calibration_fit(6) == "bending,length_scale"
    assert calibration_fit(10) == "bending,length_scale,base_mount_roll"
    assert calibration_fit(19) == "bending,length_scale,base_mount"
