"""bringup starts and stops the whole suite; scenarios run; nothing is left behind."""

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
from helpers import ARMS, CONFIG
from ros_harness import executable, next_domain_id, ros_env


def processes_on_domain(domain_id: int) -> list[str]:
    """Command lines of live processes started with ROS_DOMAIN_ID=domain_id."""
    found = []
    needle = f"ROS_DOMAIN_ID={domain_id}".encode()
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            env = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
            if needle in env:
                found.append(Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"))
        except (OSError, PermissionError):
            continue
    return found


def bringup(tmp_path, *args, domain=None):
    domain = domain or next_domain_id()
    cmd = [executable("cctm_sim_driver", "bringup"), "--log-dir", str(tmp_path / "logs"), *args]
    proc = subprocess.Popen(cmd, env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    return proc, domain


def finish(proc, timeout):
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        pytest.fail(f"bringup did not finish in {timeout} s:\n{out}")
    return out


def test_scenario_runs_and_everything_stops(tmp_path):
    proc, domain = bringup(tmp_path, "--arm", str(ARMS / "planar_50mm.yaml"), "--scenario", str(CONFIG / "scenarios" / "quick.yaml"))
    out = finish(proc, 120)
    assert proc.returncode == 0, out
    assert "all nodes up" in out
    step_lines = [line for line in out.splitlines() if " kPa " in line and "bend" in line]
    assert len(step_lines) == 6, out  # 2 muscles x (0, p/2, p_max)
    # the last step of m1 (p_max) bends the arm: the printed bending angle is far from 0
    assert "bend  0.000" not in step_lines[2] and "err" in step_lines[2], out
    assert "stopped (" in out and "=0" in out
    assert processes_on_domain(domain) == []
    for name in ("regulator_sim", "camera_sim", "model_node", "inverse_node"):
        assert (tmp_path / "logs" / f"{name}.log").exists()


def test_ctrl_c_stops_the_suite_cleanly(tmp_path):
    proc, domain = bringup(tmp_path, "--arm", str(ARMS / "helical_50mm.yaml"), "--namespace", "/arm1")
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    deadline = time.monotonic() + 60
    # wait until the suite is up, then interrupt bringup as a terminal Ctrl-C would
    while time.monotonic() < deadline and not any("all nodes up" in line for line in lines) and proc.poll() is None:
        time.sleep(0.1)
    assert any("all nodes up" in line for line in lines), "".join(lines)
    assert len(processes_on_domain(domain)) >= 5
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)
    proc.wait(60)
    reader.join(5)
    out = "".join(lines)
    assert proc.returncode == 0, out
    assert "stopped (" in out
    assert processes_on_domain(domain) == [], out


def test_a_failing_node_stops_the_rest(tmp_path):
    params = tmp_path / "bad.yaml"
    params.write_text("model_node:\n  ros__parameters:\n    num_samples: 1\n")  # outside 2..1000
    proc, domain = bringup(tmp_path, "--arm", str(ARMS / "planar_50mm.yaml"), "--params-file", str(params), "--startup-timeout", "20")
    out = finish(proc, 90)
    assert proc.returncode == 1, out
    assert "model_node exited" in out
    assert processes_on_domain(domain) == []


def test_bad_arm_config_is_a_clear_error(tmp_path):
    proc, _ = bringup(tmp_path, "--arm", str(tmp_path / "nope.yaml"))
    out = finish(proc, 30)
    assert proc.returncode == 2 and "nope.yaml" in out and "cannot be read" in out


def test_a_params_file_is_followed_by_its_overlay_for_the_arm(tmp_path):
    from cctm_sim_driver.bringup import arm_params_files

    base = tmp_path / "sim.yaml"
    base.write_text("camera_sim:\n  ros__parameters: {rate: 30.0}\n")
    (tmp_path / "sim").mkdir()
    overlay = tmp_path / "sim" / "helical_50mm.yaml"
    overlay.write_text("camera_sim:\n  ros__parameters: {truth_length_scatter: [0.01, 0.0, 0.0]}\n")
    assert arm_params_files(base, ARMS / "helical_50mm.yaml") == [base, overlay]
    assert arm_params_files(base, ARMS / "planar_50mm.yaml") == [base]  # no overlay: the file alone
    assert arm_params_files(None, ARMS / "helical_50mm.yaml") == []
    # the shipped one: only the helical arm has per-muscle settings
    shipped = ARMS.parent / "sim_realistic.yaml"
    assert arm_params_files(shipped, ARMS / "helical_50mm.yaml")[1].name == "helical_50mm.yaml"
    assert arm_params_files(shipped, ARMS / "planar_50mm.yaml") == [shipped]


def test_a_targets_scenario_drives_the_tip_through_inverse_node(tmp_path):
    """The nominal truth (no params file): inverse_node's pressures put the model's tip (of
    the measured pressures) on each target; the camera-measured error is printed (a single
    capture fitted from positions under 1 cm tag noise: a few cm on the helical arm)."""
    import re

    import numpy as np

    targets = [[0.3735, 0.0874, 0.0860], [0.3800, -0.0400, 0.0600]]
    scenario = tmp_path / "targets.yaml"
    scenario.write_text("targets:\n" + "".join(f"  - {{hold: 2.5, position: {t}}}\n" for t in targets))
    proc, domain = bringup(tmp_path, "--arm", str(ARMS / "helical_50mm.yaml"), "--scenario", str(scenario))
    out = finish(proc, 120)
    assert proc.returncode == 0, out
    lines = [line for line in out.splitlines() if line.startswith("tip ")]
    assert len(lines) == 2, out
    for line, target in zip(lines, targets):
        model = re.search(r"tip model \(([-+0-9.,]+)\)", line)
        assert model, line
        np.testing.assert_allclose([float(x) for x in model.group(1).split(",")], target, atol=2.5e-3)
        err = re.search(r"target err +([0-9.]+) mm", line)
        assert err and float(err.group(1)) < 100.0, line
    assert processes_on_domain(domain) == []
