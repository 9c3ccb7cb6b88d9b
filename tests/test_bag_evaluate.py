"""Offline evaluation (cctm-eval / evaluate_bag) on synthetic sweep bags, the twist fit it
relies on (cctm_model.estimation.tag_fit), and the bad-input cases: missing topics, mismatched
actuators, damaged bags, unknown types."""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import ARMS, CONFIG

from cctm_model import ArmModel
from cctm_model.bag import (
    ActuatorMismatchError,
    BagError,
    BagReader,
    BagReadError,
    BagWarning,
    BagWriter,
    MissingTopicError,
    make_typestore,
)
from cctm_model.bag.evaluate import EvaluateOptions, evaluate_bag
from cctm_model.bag.report import summary_line
from cctm_model.bag.steps import ArmRecording, Captures, Series, group_steps
from cctm_model.bag.synthetic import SweepBagOptions, write_sweep_bag
from cctm_model.estimation.tag_fit import FitError, fit_twist_to_positions
from cctm_model.kinematics.backbone import backbone_poses

HELICAL = ARMS / "helical_50mm.yaml"
PLANAR = ARMS / "planar_50mm.yaml"
REPORT_FILES = ("summary.csv", "curvature.png", "tip_error.png", "backbones.png")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def typestore():
    return make_typestore()


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_yaml(HELICAL)


@pytest.fixture(scope="module")
def exact_bag(tmp_path_factory, arm, typestore):
    """Sweep whose tags come from the model itself, with ramps between the steps."""
    path = tmp_path_factory.mktemp("eval") / "exact"
    return write_sweep_bag(
        path,
        arm,
        typestore=typestore,
        options=SweepBagOptions(steps=3, hold=1.0, ramp=0.3, custom_data={"cctm.arm_config": str(HELICAL)}),
    )


@pytest.fixture(scope="module")
def stiffer_bag(tmp_path_factory, arm, typestore):
    """Tags from a truth arm whose bending stiffness is 1.5x the model's."""
    truth = arm.with_stiffness(bending=1.5 * arm.spec.muscle.stiffness.bending)
    path = tmp_path_factory.mktemp("eval") / "stiffer"
    return write_sweep_bag(path, arm, truth, typestore=typestore, options=SweepBagOptions(steps=3, hold=1.0))


# ---------------------------------------------------------------------------- fitting


def test_fit_recovers_a_known_twist_from_noiseless_points():
    rng = np.random.default_rng(11)
    s = np.array([0.2, 0.4, 0.6, 0.8, 1.0])
    for _ in range(20):
        # curved helices of arm-like size: length ~0.4 m, bending and torsion up to ~2 rad
        xi = np.concatenate([[rng.uniform(0.3, 0.5)], rng.normal(0, 0.02, 2), rng.uniform(-2, 2, 3)])
        pts = backbone_poses(xi, s)[:, :3, 3]
        xi0 = xi + rng.normal(0, 0.1, 6)
        np.testing.assert_allclose(fit_twist_to_positions(s, pts, xi0), xi, rtol=0, atol=1e-8)


def test_fit_keeps_the_invisible_rotation_of_a_straight_backbone():
    xi = np.array([0.42, 0, 0, 0.7, 0, 0])  # straight: wx leaves no trace in positions
    s = np.array([0.5, 1.0])
    xi0 = np.array([0.40, 0.01, 0, -0.3, 0, 0])
    got = fit_twist_to_positions(s, backbone_poses(xi, s)[:, :3, 3], xi0)
    np.testing.assert_allclose(got[[0, 1, 2, 4, 5]], xi[[0, 1, 2, 4, 5]], atol=1e-8)
    assert got[3] == pytest.approx(-0.3, abs=1e-6)


def test_fit_with_orientations_sees_the_torsion_of_a_straight_backbone():
    from cctm_model.kinematics.backbone import backbone_poses as poses

    xi = np.array([0.42, 0, 0, -4.5, 0, 0])  # straight and twisted, like the helical arm at rest
    s = np.array([0.25, 0.5, 0.75, 1.0])
    g = poses(xi, s)
    xi0 = np.array([0.40, 0.01, 0, -3.0, 0.1, 0])
    got = fit_twist_to_positions(s, g[:, :3, 3], xi0, rotations=g[:, :3, :3])
    np.testing.assert_allclose(got, xi, atol=1e-8)


def test_fit_rejects_unusable_input():
    with pytest.raises(FitError, match="at least two points"):
        fit_twist_to_positions([0.0, 1.0], np.zeros((2, 3)), np.zeros(6))
    with pytest.raises(FitError, match="shape"):
        fit_twist_to_positions([0.5, 1.0], np.zeros((3, 3)), np.zeros(6))
    with pytest.raises(FitError, match="finite"):
        fit_twist_to_positions([0.5, 1.0], np.full((2, 3), np.nan), np.zeros(6))


# ------------------------------------------------------------------------- evaluation


def test_same_model_zero_noise_gives_zero_error(exact_bag, arm, tmp_path):
    ev = evaluate_bag(exact_bag.path, HELICAL, report_dir=tmp_path / "report")
    assert len(ev.steps) == len(exact_bag.levels)  # 3 muscles x (rest + 3 levels)
    assert ev.has_tags
    assert (
        ev.captures_skipped["in transients (steps shorter than min_captures / min_step_duration)"] > 0
    )  # the ramps
    assert any("measured pressures" in n for n in ev.notes)  # no setpoints in this bag
    assert ev.messages_used == exact_bag.message_count and ev.messages_skipped == 0
    assert np.all(ev.tip_error <= 1e-6)
    np.testing.assert_allclose(ev.measured_curvature, ev.model_curvature, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ev.measured_torsion, ev.model_torsion, rtol=0, atol=1e-6)
    # the steps' pressures are the commanded levels, in order
    np.testing.assert_allclose(ev.pressures, exact_bag.levels, atol=1e-6)
    assert {s.inflated for s in ev.steps} == {"none", "m1", "m2", "m3"}
    assert all(
        0 < s.used < s.captures for s in ev.steps
    )  # which ones: test_a_step_is_estimated_from_its_last_half
    for name in REPORT_FILES:
        assert (tmp_path / "report" / name).is_file()


def test_orientations_option_on_noiseless_tags(exact_bag):
    ev = evaluate_bag(exact_bag.path, HELICAL, options=EvaluateOptions(use_orientations=True))
    assert any("positions and orientations" in n for n in ev.notes)
    assert np.all(ev.tip_error <= 1e-6)
    np.testing.assert_allclose(ev.measured_torsion, ev.model_torsion, atol=1e-6)  # even at rest


@pytest.mark.parametrize("setpoints", [True, False])
def test_steps_of_a_lagging_regulator(tmp_path, arm, typestore, setpoints):
    """Measured pressures approach each level as a first-order lag (tau 0.15 s, hold 2 s, as
    the simulated regulators and the sweep scenario): steps come from the setpoints when the
    bag has them, else from the settled pressures."""
    bag = write_sweep_bag(
        tmp_path / "lag",
        arm,
        typestore=typestore,
        options=SweepBagOptions(
            steps=3, hold=2.0, time_constant=0.15, setpoints=setpoints, pressure_rate=50.0, tag_rate=30.0
        ),
    )
    ev = evaluate_bag(bag.path, HELICAL)
    assert any(("commanded setpoints" if setpoints else "measured pressures") in n for n in ev.notes)
    assert len(ev.steps) == len(bag.levels)
    np.testing.assert_allclose(ev.pressures, bag.levels, atol=100.0)  # settled: ~e^(-1.5 / 0.15) of a step
    assert np.all(ev.tip_error <= 1e-3)


def test_different_truth_gives_an_error_and_a_report(stiffer_bag, arm, tmp_path):
    out = tmp_path / "report"
    ev = evaluate_bag(stiffer_bag.path, HELICAL, report_dir=out)
    inflated = np.array([s.inflated != "none" for s in ev.steps])
    assert np.all(ev.tip_error[inflated] > 1e-3)  # a stiffer arm bends less than modelled
    assert np.all(ev.measured_curvature[inflated] < ev.model_curvature[inflated])
    assert np.all(ev.normalized_tip_error[inflated] < 0.2)
    for name in REPORT_FILES:
        assert (out / name).stat().st_size > 0
    for name in REPORT_FILES[1:]:
        assert (out / name).read_bytes()[:8] == PNG_MAGIC
    with open(out / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(ev.steps)
    assert {
        "p_m1_pa",
        "p_m2_pa",
        "p_m3_pa",
        "model_curvature_rad",
        "measured_curvature_rad",
        "tip_error_m",
        "normalized_tip_error",
    } <= set(rows[0])
    for row, step in zip(rows, ev.steps):
        assert row["arm"] == "helical_50mm" and row["inflated"] == step.inflated
        assert float(row["tip_error_m"]) == step.tip_error
        assert float(row["normalized_tip_error"]) == pytest.approx(
            step.tip_error / step.arm_length, rel=1e-12
        )
        assert float(row["p_m1_pa"]) == step.pressures[0]


def _muscle_file(tmp_path: Path, bending: float) -> Path:
    data = yaml.safe_load((CONFIG / "muscle.yaml").read_text())
    data["stiffness"]["bending"] = bending
    path = tmp_path / "muscle_stiff.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_muscle_option_changes_the_prediction(stiffer_bag, arm, tmp_path):
    """Evaluating with the truth's muscle characterization removes the error."""
    nominal = evaluate_bag(stiffer_bag.path, HELICAL)
    stiff = _muscle_file(tmp_path, 1.5 * arm.spec.muscle.stiffness.bending)
    other = evaluate_bag(stiffer_bag.path, HELICAL, muscle=stiff)
    inflated = np.array([s.inflated != "none" for s in nominal.steps])
    assert np.all(other.model_curvature[inflated] < nominal.model_curvature[inflated] - 1e-3)
    np.testing.assert_allclose(other.measured_curvature, nominal.measured_curvature, atol=1e-9)  # same data
    assert np.all(other.tip_error <= 1e-6)


def test_cctm_eval_command(stiffer_bag, tmp_path):
    from ros_harness import executable

    out = tmp_path / "cli_report"
    stiff = _muscle_file(tmp_path, 1.5e-4)
    res = subprocess.run(
        [
            executable("cctm_model", "cctm-eval"),
            str(stiffer_bag.path),
            "--arm",
            str(HELICAL),
            "--muscle",
            str(stiff),
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    summary = res.stdout.splitlines()[
        res.stdout.splitlines().index(
            next(line for line in res.stdout.splitlines() if line.startswith("arm ") and "steps" in line)
        )
        + 1
    ]
    assert summary.split()[:2] == ["helical_50mm", str(len(stiffer_bag.levels))]
    assert "mean tip err/L" in res.stdout and "max tip err/L" in res.stdout
    for name in REPORT_FILES:
        assert (out / name).is_file()


def test_progress_bar_on_long_bags(tmp_path, typestore):
    arm = ArmModel.from_yaml(PLANAR)
    bag = write_sweep_bag(
        tmp_path / "long",
        arm,
        typestore=typestore,
        options=SweepBagOptions(steps=4, hold=2.0, pressure_rate=100.0),
    )
    assert bag.message_count > 2000
    from ros_harness import executable

    res = subprocess.run(
        [executable("cctm_model", "cctm-eval"), str(bag.path), "--arm", str(PLANAR), "--no-plots"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert "reading bag" in res.stderr and "msg" in res.stderr  # tqdm on stderr
    assert (tmp_path / "long_report" / "summary.csv").is_file()  # default report folder


def test_arm_named_in_the_bag_metadata(exact_bag):
    ev = evaluate_bag(exact_bag.path, None)
    assert ev.arm.name == "helical_50mm" and ev.steps


def test_namespace_is_found(tmp_path, typestore):
    arm = ArmModel.from_yaml(PLANAR)
    bag = write_sweep_bag(
        tmp_path / "ns",
        arm,
        typestore=typestore,
        options=SweepBagOptions(steps=2, hold=0.5, namespace="/arm1"),
    )
    ev = evaluate_bag(bag.path, PLANAR)
    assert ev.namespace == "/arm1" and np.all(ev.tip_error <= 1e-6)
    with pytest.raises(MissingTopicError, match="/arm2/regulators/<actuator>/pressure"):
        evaluate_bag(bag.path, PLANAR, options=EvaluateOptions(namespace="/arm2"))


def test_core_evaluation_never_imports_rclpy(exact_bag, tmp_path):
    """Evaluating runs without rclpy, and so does `cctm-bag info` (its CLI module)."""
    code = (
        "import sys\n"
        "from cctm_model.bag.evaluate import evaluate_bag\n"
        "from cctm_model.bag import compare, errors, options, plots, reader, recovery, report, steps\n"
        "from cctm_model.bag import synthetic, twist_fit, typestore, writer\n"
        f"ev = evaluate_bag({str(exact_bag.path)!r}, {str(HELICAL)!r}, report_dir={str(tmp_path / 'r')!r})\n"
        "assert ev.steps\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py')\n"
        "             or m.startswith('cctm_model.ros'))\n"
        "assert not bad, bad\n"
        "from cctm_model.ros.bag import cli\n"
        f"assert cli.main(['info', {str(exact_bag.path)!r}]) == 0\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py'))\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


# -------------------------------------------------------------------------- bad input


def test_missing_tags_gives_a_model_only_evaluation(tmp_path, arm, typestore):
    bag = write_sweep_bag(
        tmp_path / "notags",
        arm,
        typestore=typestore,
        options=SweepBagOptions(steps=2, hold=0.5, include_tags=False),
    )
    ev = evaluate_bag(bag.path, HELICAL, report_dir=tmp_path / "report")
    assert not ev.has_tags
    assert any("/camera/tags" in n and "model only" in n for n in ev.notes)
    assert ev.steps and np.all(np.isnan(ev.measured_curvature)) and np.all(np.isnan(ev.tip_error))
    assert np.all(np.isfinite(ev.model_curvature))
    assert "model only" in summary_line(ev)
    for name in REPORT_FILES:
        assert (tmp_path / "report" / name).is_file()


def test_missing_pressure_topic_is_named(tmp_path, arm, typestore):
    bag = write_sweep_bag(
        tmp_path / "nom3",
        arm,
        typestore=typestore,
        options=SweepBagOptions(steps=2, hold=0.5, omit_pressure_of=("m3",)),
    )
    with pytest.raises(MissingTopicError, match="/regulators/m3/pressure") as err:
        evaluate_bag(bag.path, HELICAL)
    assert "[m1, m2, m3]" in str(err.value) and "[m1, m2]" in str(err.value)


def test_no_pressure_topics_at_all(tmp_path, typestore):
    with BagWriter(tmp_path / "chatter", typestore=typestore) as w:
        w.add_topic("/chatter", "std_msgs/msg/String")
        w.write_message("/chatter", 10**9, typestore.types["std_msgs/msg/String"](data="x"))
    with pytest.raises(MissingTopicError, match=r"no pressure topics .*/chatter"):
        evaluate_bag(tmp_path / "chatter", HELICAL)


def test_actuator_mismatch_names_both_lists(tmp_path, typestore):
    arm = ArmModel.from_yaml(PLANAR)
    bag = write_sweep_bag(
        tmp_path / "lr",
        arm,
        typestore=typestore,
        options=SweepBagOptions(steps=2, hold=0.5, actuator_names=["left", "right"]),
    )
    with pytest.raises(ActuatorMismatchError, match=r"\[m1, m2\].*\[left, right\]"):
        evaluate_bag(bag.path, PLANAR)
    # a planar (2 muscle) config against a helical (3 muscle) bag
    helical = write_sweep_bag(
        tmp_path / "hel",
        ArmModel.from_yaml(HELICAL),
        typestore=typestore,
        options=SweepBagOptions(steps=1, hold=0.5),
    )
    with pytest.raises(ActuatorMismatchError, match=r"\[m1, m2\].*\[m1, m2, m3\].*m3"):
        evaluate_bag(helical.path, PLANAR)


def test_truncated_bag_is_evaluated_and_says_what_was_skipped(exact_bag, tmp_path):
    bad = tmp_path / "cut"
    shutil.copytree(exact_bag.path, bad)
    (mcap,) = bad.glob("*.mcap")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    with pytest.warns(BagWarning):
        ev = evaluate_bag(bad, HELICAL)
    assert 0 < len(ev.steps) < 10
    assert ev.messages_skipped > 0 and ev.report.messages_missing == ev.messages_skipped
    assert any("messages missing" in n for n in ev.notes)
    assert np.all(ev.tip_error <= 1e-6)  # what is left is still right
    from ros_harness import executable

    res = subprocess.run(
        [executable("cctm_model", "cctm-eval"), str(bad), "--arm", str(HELICAL), "--no-plots"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert "skipped" in res.stdout and "messages missing" in res.stdout
    assert "cut off" in res.stderr  # the warnings name the damage


def test_garbage_bag_is_an_error(exact_bag, tmp_path):
    bad = tmp_path / "noise"
    shutil.copytree(exact_bag.path, bad)
    (mcap,) = bad.glob("*.mcap")
    mcap.write_bytes(np.random.default_rng(1).integers(0, 256, 20000, dtype=np.uint8).tobytes())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        with pytest.raises(BagReadError, match="no readable messages"):
            evaluate_bag(bad, HELICAL)
    from ros_harness import executable

    res = subprocess.run(
        [executable("cctm_model", "cctm-eval"), str(bad), "--arm", str(HELICAL)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2 and "no readable messages" in res.stderr and "Traceback" not in res.stderr


def test_unknown_type_in_the_bag_is_skipped_with_a_warning(tmp_path, arm, typestore):
    path = tmp_path / "extra"
    write_sweep_bag(path, arm, typestore=typestore, options=SweepBagOptions(steps=1, hold=0.5))
    # append a topic of a type nobody knows, with no definition, into a second bag copy
    mixed = tmp_path / "mixed"

    with BagReader(path) as r, BagWriter(mixed, typestore=typestore) as w:
        for t in r.topics.values():
            w.add_topic(t.name, t.msgtype)
        w.add_topic("/mystery", "mystery_msgs/msg/Thing", msgdef="", rihs01="RIHS01_" + "0" * 64)
        for m in r.messages():
            w.write(m.topic, m.timestamp, m.data)
        w.write("/mystery", r.start_time, b"\x00\x01\x00\x00\x2a\x00\x00\x00")
    with BagReader(mixed) as r:
        with pytest.warns(BagWarning, match="mystery_msgs/msg/Thing"):
            assert sum(1 for _ in r.decoded()) == r.message_count - 1
    ev = evaluate_bag(mixed, HELICAL)  # the evaluation does not need that topic
    assert ev.steps and np.all(ev.tip_error <= 1e-6)


def test_wrong_type_on_the_tags_topic(tmp_path, arm, typestore):
    path = tmp_path / "wrongtags"
    src = write_sweep_bag(
        tmp_path / "src",
        arm,
        typestore=typestore,
        options=SweepBagOptions(steps=1, hold=0.5, include_tags=False),
    )

    with BagReader(src.path) as r, BagWriter(path, typestore=typestore) as w:
        for t in r.topics.values():
            w.add_topic(t.name, t.msgtype)
        w.add_topic("/camera/tags", "std_msgs/msg/String")
        for m in r.messages():
            w.write(m.topic, m.timestamp, m.data)
    with pytest.raises(BagError, match="/camera/tags has type std_msgs/msg/String"):
        evaluate_bag(path, HELICAL)


def test_no_arm_config_anywhere(stiffer_bag, tmp_path, arm, typestore):
    with pytest.raises(BagError, match="no arm config"):
        evaluate_bag(stiffer_bag.path, None)
    lost = write_sweep_bag(
        tmp_path / "lost",
        arm,
        typestore=typestore,
        options=SweepBagOptions(steps=1, hold=0.5, custom_data={"cctm.arm_config": "nowhere/arm.yaml"}),
    )
    with pytest.raises(BagError, match=r"nowhere/arm.yaml\) is not found; pass --arm"):
        evaluate_bag(lost.path, None)
    # a path relative to the bag's folder, as a repository's sample bags would name it
    shutil.copytree(ARMS.parent, tmp_path / "bag_config")
    assert not Path("bag_config").exists()  # not found from the working directory
    rel = write_sweep_bag(
        tmp_path / "rel",
        arm,
        typestore=typestore,
        options=SweepBagOptions(
            steps=1, hold=0.5, custom_data={"cctm.arm_config": "bag_config/arms/helical_50mm.yaml"}
        ),
    )
    ev = evaluate_bag(rel.path, None)
    assert ev.arm.name == "helical_50mm" and ev.arm.spec.source == str(
        tmp_path / "bag_config" / "arms" / "helical_50mm.yaml"
    )


# ----------------------------------------------------------- layout tags (a real rig)


def _rig_bag(path, arm, truth=None, **options):
    return write_sweep_bag(
        path, arm, truth, options=SweepBagOptions(steps=2, hold=1.0, layout_tags=True, **options)
    )


def _arm_without(path: Path, key: str) -> ArmModel:
    """The arm of ``path`` without its tags (key "tags") or without its base tag ("base")."""
    d = yaml.safe_load(path.read_text())
    if key == "tags":
        del d["tags"]
    else:
        del d["tags"]["base"]
    return ArmModel.from_dict(d, base_dir=path.parent)


def test_layout_tags_in_a_camera_frame(tmp_path, arm):
    """Ids and camera-frame poses only (empty arc_positions): the camera -> base transform
    is estimated from the base tag over the steps, then each step's twist is fitted."""
    from cctm_model.bag.synthetic import DEFAULT_EXTRINSIC

    bag = _rig_bag(tmp_path / "rig", arm)
    out = tmp_path / "report"
    ev = evaluate_bag(bag.path, HELICAL, report_dir=out)
    assert len(ev.steps) == len(bag.levels) and ev.has_tags
    np.testing.assert_allclose(ev.base_transform, DEFAULT_EXTRINSIC, atol=1e-9)
    assert any("camera -> base estimated over" in n for n in ev.notes)
    assert np.all(ev.tip_error <= 1e-6) and np.all(ev.fit_rms <= 1e-6) and np.all(ev.tag_rms_error <= 1e-6)
    np.testing.assert_allclose(
        ev.measured_torsion, ev.model_torsion, atol=1e-6
    )  # tags off the backbone see it
    assert all(
        s.tag_ids == tuple(arm.tags.ids) and not s.outliers for s in ev.steps
    )  # every tag seen, none rejected
    with open(out / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {"fit_rms_m", "outlier_ids", "outlier_observations"} <= set(rows[0])
    assert float(rows[0]["fit_rms_m"]) == ev.steps[0].fit_rms
    for name in REPORT_FILES:
        assert (out / name).is_file()
    # a known extrinsic gives the same; a wrong one shows in the fit residuals
    known = evaluate_bag(bag.path, HELICAL, options=EvaluateOptions(base_transform=DEFAULT_EXTRINSIC))
    assert any("the given extrinsic" in n for n in known.notes) and np.all(known.tip_error <= 1e-6)
    shifted = DEFAULT_EXTRINSIC.copy()
    shifted[:3, 3] += [0.0, 0.03, 0.0]
    assert np.all(
        evaluate_bag(bag.path, HELICAL, options=EvaluateOptions(base_transform=shifted)).fit_rms > 0.01
    )


def test_layout_tags_with_noise_dropout_and_outliers(tmp_path, arm):
    truth = arm.with_stiffness(bending=1.5 * arm.spec.muscle.stiffness.bending)
    opts = SweepBagOptions(
        steps=3,
        hold=2.0,
        layout_tags=True,
        position_noise=0.01,
        orientation_noise=0.02,
        dropout=0.2,
        outlier_rate=0.05,
        seed=4,
    )
    bag = write_sweep_bag(tmp_path / "stiff", arm, truth, opts)
    same_bag = write_sweep_bag(tmp_path / "same", arm, options=opts)
    # With orientations: from positions alone the fitted tip, extrapolated from tags at
    # s <= 0.86 off the backbone, scatters by up to 4 % of L under this noise.
    stiff, same = (
        evaluate_bag(b.path, HELICAL, options=EvaluateOptions(use_orientations=True)) for b in (bag, same_bag)
    )
    for ev in (stiff, same):
        assert len(ev.steps) == len(bag.levels)
        assert sum(s.outlier_observations for s in ev.steps) > 0  # the outliers were seen and left out
        assert np.all(ev.fit_rms < 0.012)  # medians of ~8 sightings with 1 cm noise
    assert np.all(same.normalized_tip_error < 0.03)
    inflated = np.array([s.inflated != "none" for s in stiff.steps])
    assert np.mean(stiff.measured_curvature[inflated]) < np.mean(stiff.model_curvature[inflated]) - 0.05
    assert np.mean(stiff.normalized_tip_error) > 2 * np.mean(same.normalized_tip_error)


def test_layout_tags_in_the_base_frame(tmp_path, arm):
    bag = _rig_bag(tmp_path / "base", arm, frame_id="arm_base")
    ev = evaluate_bag(bag.path, HELICAL)
    assert ev.base_transform is None and any("in the arm base frame" in n for n in ev.notes)
    assert np.all(ev.tip_error <= 1e-6)


def test_the_base_frame_of_a_namespaced_arm_is_its_own(tmp_path, arm):
    """In namespace /arm1 the arm base frame is arm1/arm_base (what model_node, fit_node and
    camera_sim default to there): tags in it are fitted as they are, without --base-frame."""
    bag = _rig_bag(tmp_path / "ns", arm, frame_id="arm1/arm_base", namespace="/arm1")
    ev = evaluate_bag(bag.path, HELICAL)
    assert ev.base_transform is None and any("in the arm base frame" in n for n in ev.notes)
    assert np.all(ev.tip_error <= 1e-6)
    # the root's frame name is a camera's there (aligned by the base tag), unless named
    root = _rig_bag(tmp_path / "root_frame", arm, frame_id="arm_base", namespace="/arm1")
    assert evaluate_bag(root.path, HELICAL).base_transform is not None
    assert (
        evaluate_bag(root.path, HELICAL, options=EvaluateOptions(base_frame="arm_base")).base_transform
        is None
    )


def test_layout_tags_need_a_layout_and_an_alignment(tmp_path, arm):
    from cctm_model.bag.synthetic import DEFAULT_EXTRINSIC

    bag = _rig_bag(tmp_path / "rig", arm)
    ev = evaluate_bag(bag.path, _arm_without(HELICAL, "tags"))
    assert not ev.has_tags and ev.steps and np.all(np.isnan(ev.tip_error))
    assert any("no usable message on /camera/tags" in n for n in ev.notes)
    assert (
        ev.captures_skipped[
            "tag observations without arc_positions, which need a tag layout "
            "(arm helical_50mm has no 'tags:' section)"
        ]
        == bag.counts["/camera/tags"]
    )
    no_base = _arm_without(HELICAL, "base")
    with pytest.raises(BagError, match="no base tag.*--extrinsic"):
        evaluate_bag(bag.path, no_base)
    assert np.all(
        evaluate_bag(bag.path, no_base, options=EvaluateOptions(base_transform=DEFAULT_EXTRINSIC)).tip_error
        <= 1e-6
    )
    with pytest.raises(ValueError, match="layout_tags only"):
        write_sweep_bag(tmp_path / "x", arm, options=SweepBagOptions(dropout=0.1))


def test_cctm_eval_extrinsic_option(tmp_path, arm):
    from ros_harness import executable
    from scipy.spatial.transform import Rotation

    from cctm_model.bag.synthetic import DEFAULT_EXTRINSIC

    bag = _rig_bag(tmp_path / "rig", arm)
    # URDF roll pitch yaw are scipy's extrinsic x-y-z angles
    pose = [*DEFAULT_EXTRINSIC[:3, 3], *Rotation.from_matrix(DEFAULT_EXTRINSIC[:3, :3]).as_euler("xyz")]
    res = subprocess.run(
        [
            executable("cctm_model", "cctm-eval"),
            str(bag.path),
            "--arm",
            str(HELICAL),
            "--no-plots",
            "--extrinsic",
            *map(repr, map(float, pose)),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert "the given extrinsic" in res.stdout and "fit rms mm" in res.stdout


@pytest.mark.parametrize("setpoints", [True, False])
@pytest.mark.parametrize("n", [10, 9])
def test_a_step_is_estimated_from_its_last_half(setpoints, n):
    """One step of n captures whose first half still creeps up (195..199 kPa) and whose last
    half has settled (200..204 kPa, in no order): its pressures are the median of the last half
    (the later half, with the middle capture when n is odd) and those are the captures used."""
    rng = np.random.default_rng(n)
    head, tail = n // 2, n - n // 2
    first = np.linspace(195e3, 199e3, head)
    last = rng.permutation(np.linspace(200e3, 204e3, tail)) + rng.uniform(-100.0, 100.0, tail)
    p = np.r_[first, last]
    pressures = np.stack([p, 0.5 * p, np.full(n, 1e3)], axis=1)  # (n, 3) [Pa]
    stamps = (1_000_000_000 + np.arange(n) * 100_000_000).astype(np.int64)  # 0.1 s apart
    names = ("m1", "m2", "m3")
    measured = {a: Series(stamps, pressures[:, k]) for k, a in enumerate(names)}
    commanded = (
        {a: Series(stamps[:1], np.array([sp])) for a, sp in zip(names, (205e3, 102.5e3, 1e3))}
        if setpoints
        else None
    )
    recording = ArmRecording("/arm", "/arm/tags", measured, commanded, [], 0, 0)
    captures = Captures(stamps, pressures, None, n)
    steps, skipped, _ = group_steps(
        recording, captures, step_tolerance=10e3, min_captures=3, min_step_duration=0.5
    )
    assert len(steps) == 1 and not skipped
    (step,) = steps
    np.testing.assert_array_equal(step.captures, np.arange(n))
    np.testing.assert_array_equal(step.used, np.arange(head, n))
    np.testing.assert_array_equal(step.pressures, [np.median(last), np.median(0.5 * last), 1e3])
    assert step.pressures[0] != np.median(p)  # not the whole step's median
