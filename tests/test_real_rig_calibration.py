"""Calibration on a simulated rig as hard as a real one (issue 19's "done when").

The rig: the loaded equilibrium of a stiffer arm with some torsion, hanging under gravity;
the base tag's mount rotated 0.25 rad about the arm axis and a few mm off; every other tag
glued ~2 deg / 1 mm off; the muscles clamped ~2 deg off their angles; the sweep visited up
and down (two trials) through a 4 mm hysteresis; 1 cm / 0.02 rad tag noise, dropout,
outliers, tags occluded for whole steps and outlier bursts. The base tag's own mount error is
the base mount (the other tags' gluing errors are drawn for them only), so the base mount's
roll is what the data can recover; the muscle it rides on (m3) turns it too, by its clamping
error, which the true roll below includes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.bag.evaluate import EvaluateOptions, StepOptions, evaluate_bag, read_bag_steps
from cctm_model.bag.synthetic import SweepBagOptions, write_sweep_bag
from cctm_model.calibration.calibrate import CalibrationError, TagStep, apply_parameters, calibrate
from cctm_model.cli.calibrate import REFUSED
from cctm_model.cli.calibrate import main as calibrate_main
from cctm_model.config import spec_with_geometry
from cctm_model.lie.se3 import se3_inverse, so3_log

HELICAL = ARMS / "helical_50mm.yaml"
BASE_MOUNT = [0.25, 0.0, 0.0, 0.002, -0.001, 0.002]
SEEDS = (1, 2, 3)


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_yaml(HELICAL)


def rig_truth(
    arm: ArmModel, seed: int, base_mount=BASE_MOUNT, clamping: float = 0.035, gluing=True
) -> ArmModel:
    """``clamping`` [rad]: 1 sigma of each muscle's angular placement error; ``gluing``: the
    tags other than the base tag glued 2 deg / 1 mm off (1 sigma per axis)."""
    rng = np.random.default_rng([seed, 19])
    errors = {
        m.id: np.concatenate([rng.normal(0, 0.001, 3), rng.normal(0, 0.035, 3)])
        for m in arm.tags.markers
        if m.id != arm.tags.base
    }
    if not gluing:
        errors = None
    spec = spec_with_geometry(
        arm.spec, actuator_angles=rng.normal(0, clamping, arm.n_actuators), tag_mount_errors=errors,
        base_mount=base_mount,
    )  # fmt: skip
    return apply_parameters(ArmModel(spec), {"bending": 1.4e-4, "torsion": 2e-5})


def rig_options(seed: int) -> SweepBagOptions:
    return SweepBagOptions(
        steps=4, hold=2.0, layout_tags=True, position_noise=0.01, orientation_noise=0.02, dropout=0.1,
        outlier_rate=0.02, outlier_distance=0.1, truth_gravity=[9.81, 0.0, 0.0], trials=2, hysteresis=0.004,
        occlusion=0.03, outlier_bursts=0.05, seed=seed,
    )  # fmt: skip


def true_roll(arm: ArmModel, truth: ArmModel) -> float:
    """The base tag's true mount rotation about the arm axis (its pose, true against nominal)."""
    k = arm.tags.index(arm.tags.base)
    C = truth.tag_mounts[k] @ se3_inverse(arm.tag_mounts[k])
    return float(so3_log(C[:3, :3])[0])


def steps_of(bag, arm) -> list[TagStep]:
    m = read_bag_steps(bag.path, arm, options=StepOptions(progress=False))
    return [
        TagStep(m.steps[k].pressures, med.ids, med.poses[:, :3, 3], f"#{k}")
        for k, med in enumerate(m.medians)
        if med is not None
    ]


@pytest.fixture(scope="module")
def rigs(tmp_path_factory, arm):
    """Per seed: (truth, bag, steps)."""
    out = {}
    for seed in SEEDS:
        truth = rig_truth(arm, seed)
        bag = write_sweep_bag(tmp_path_factory.mktemp("rig") / "bag", arm, truth, options=rig_options(seed))
        out[seed] = (truth, bag, steps_of(bag, arm))
    return out


@pytest.fixture(scope="module")
def mount_only_rigs(tmp_path_factory, arm):
    """The same rigs (loaded, torsion, hysteresis, noise, occlusions, bursts) with the tags and
    muscles where the arm file says, but the base tag's mount rotated 0.25 rad about the arm
    axis."""
    out = {}
    for seed in SEEDS:
        truth = rig_truth(arm, seed, base_mount=[0.25, 0.0, 0.0, 0.0, 0.0, 0.0], clamping=0.0, gluing=False)
        bag = write_sweep_bag(tmp_path_factory.mktemp("rig") / "bag", arm, truth, options=rig_options(seed))
        out[seed] = (truth, bag, steps_of(bag, arm))
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_the_mount_roll_is_recovered_and_the_held_out_tags_come_near_the_floor(arm, rigs, seed):
    truth, _, steps = rigs[seed]
    cal = calibrate(arm, steps, "bending,length_scale,base_mount_roll", holdout=0.3, seed=0)
    assert "base_mount_roll" in cal.fit
    nominal, calibrated, floor, on = cal.judgement()
    assert on.endswith("held-out steps") and cal.improved
    assert calibrated <= 1.5 * floor < nominal, (nominal, calibrated, floor)
    # the muscle alone cannot do it: the bending plane stays off by the mount
    muscle_only = calibrate(arm, steps, "bending,length_scale", holdout=0.3, seed=0)
    assert muscle_only.judgement()[1] > 2 * floor
    # The roll: here it also takes up what only looks like one. A base tag 67 mm from the axis
    # moved 2 mm across it turns the frame by ~0.03 rad, and the other tags' gluing and the
    # other muscles' clamping errors turn the bending planes a little (the roll is the one
    # parameter that turns them): seen up to 0.05 rad from the base tag's own rotation. The
    # full base_mount separates the offset (below); the roll alone is recovered to 0.02 rad
    # when the roll is the rig's only geometry error (test_the_mount_roll_is_recovered_...).
    assert abs(cal.values["base_mount_roll"] - true_roll(arm, truth)) < 0.06


@pytest.mark.parametrize("seed", SEEDS)
def test_the_full_base_mount_on_the_full_rig(arm, rigs, seed):
    truth, _, steps = rigs[seed]
    cal = calibrate(arm, steps, "bending,length_scale,base_mount", holdout=0.3, seed=0)
    assert "base_mount" in cal.fit
    nominal, calibrated, floor, _ = cal.judgement()
    assert calibrated <= 1.5 * floor < nominal, (nominal, calibrated, floor)
    assert abs(cal.values["base_mount_roll"] - true_roll(arm, truth)) < 0.03


@pytest.mark.parametrize("seed", SEEDS)
def test_the_mount_roll_is_recovered_to_0_02_rad(arm, mount_only_rigs, seed):
    truth, _, steps = mount_only_rigs[seed]
    cal = calibrate(arm, steps, "bending,length_scale,base_mount_roll", holdout=0.3, seed=0)
    assert abs(cal.values["base_mount_roll"] - true_roll(arm, truth)) < 0.02
    nominal, calibrated, floor, _ = cal.judgement()
    assert calibrated <= 1.5 * floor < nominal, (nominal, calibrated, floor)


def test_the_held_out_steps_never_reach_the_fit(arm, rigs):
    """Garbage in the held-out steps (same count, so the same draw) leaves every fitted value
    and the parameters chosen exactly as they were; only the judgement changes."""
    _, _, steps = rigs[1]
    fit = "bending,length_scale,base_mount_roll"
    cal = calibrate(arm, steps, fit, holdout=0.3, seed=0)
    held = [r.held_out for r in cal.steps]
    assert len(held) == len(steps) and any(held)
    rng = np.random.default_rng(5)
    garbage = [
        dataclasses.replace(st, positions=st.positions + rng.normal(0, 0.05, st.positions.shape)) if h else st
        for st, h in zip(steps, held)
    ]
    again = calibrate(arm, garbage, fit, holdout=0.3, seed=0)
    assert [r.held_out for r in again.steps] == held
    assert again.fit == cal.fit and again.values == cal.values
    assert again.standard_errors == cal.standard_errors
    assert again.judgement()[1] > 2 * cal.judgement()[1]


def test_what_the_data_cannot_see_or_tell_apart_is_said(arm, rigs):
    _, _, steps = rigs[1]
    # the base tag rides on m3: turning every muscle turns the measured frame with them
    cal = calibrate(arm, steps, "bending,actuator_phase", holdout=0.3, seed=0)
    assert "actuator_phase" not in cal.fit
    assert any(n.startswith("actuator_phase changes no residual") for n in cal.notes)
    # a base tag on the backbone: the muscles' phase is the base mount's roll, reversed
    layout = arm.tags
    k = layout.index(layout.base)
    m = layout.markers[k]
    on_backbone = dataclasses.replace(
        m, actuator=None, actuator_name=None, offset=arm.spec.actuators[m.actuator].transform @ m.offset
    )
    markers = layout.markers[:k] + (on_backbone,) + layout.markers[k + 1 :]
    other = ArmModel(dataclasses.replace(arm.spec, tags=dataclasses.replace(layout, markers=markers)))
    np.testing.assert_allclose(other.tag_mounts, arm.tag_mounts, atol=1e-15)
    cal = calibrate(other, steps, "bending,base_mount_roll,actuator_phase", holdout=0.3, seed=0, select=False)
    assert any("cannot tell base_mount_roll and actuator_phase apart" in n for n in cal.notes), cal.notes


@pytest.mark.parametrize("seed", (4, 5))
def test_a_calibration_made_worse_by_construction_is_refused(arm, tmp_path, seed, capsys):
    """The truth is the nominal arm plus noise; many parameters: nothing can be gained, and
    cctm-calibrate says so with both figures, exit 1 and no file."""
    bag = write_sweep_bag(
        tmp_path / "bag",
        arm,
        arm,
        options=SweepBagOptions(
            steps=4, hold=2.0, layout_tags=True, position_noise=0.01, orientation_noise=0.02, dropout=0.1,
            seed=seed,
        ),
    )  # fmt: skip
    out = tmp_path / "muscle.yaml"
    argv = [str(bag.path), "--arm", str(HELICAL), "-o", str(out), "--no-progress"]
    code = calibrate_main(argv + ["--fit", "bending,shear,torsion,length_scale,tag_mounts"])
    err = capsys.readouterr().err
    assert code == REFUSED == 1
    assert not out.exists()
    assert "refused, nothing written" in err and err.count(" mm ") >= 2 and "--force" in err
    # --force writes it anyway
    assert calibrate_main(argv + ["--fit", "bending,shear,torsion,length_scale,tag_mounts", "--force"]) == 0
    assert out.exists()


def test_the_arm_output_carries_the_calibrated_geometry(arm, mount_only_rigs, tmp_path, capsys):
    truth, bag, _ = mount_only_rigs[2]
    out, arm_out = tmp_path / "muscle.yaml", tmp_path / "arm.yaml"
    code = calibrate_main(
        [str(bag.path), "--arm", str(HELICAL), "-o", str(out), "--arm-output", str(arm_out), "--no-progress",
         "--fit", "bending,length_scale,base_mount_roll"]
    )  # fmt: skip
    text = capsys.readouterr().out
    assert code == 0, text
    assert "held out" in text and "floor" in text and "base_mount_roll" in text
    calibrated = ArmModel.from_yaml(arm_out)
    k = arm.tags.index(arm.tags.base)
    C = calibrated.tag_mounts[k] @ se3_inverse(arm.tag_mounts[k])
    assert abs(so3_log(C[:3, :3])[0] - true_roll(arm, truth)) < 0.02
    np.testing.assert_allclose(
        np.delete(calibrated.tag_mounts, k, 0), np.delete(arm.tag_mounts, k, 0), atol=1e-12
    )
    header = arm_out.read_text()
    assert "Geometry fitted" in header and "base_mount_roll" in header and "Judged on" in header
    assert yaml.safe_load(header)["muscle"] == "muscle.yaml"
    # the calibrated arm's own base tag now aligns the camera as the true mount does
    assert calibrated.spec.muscle.stiffness.bending != arm.spec.muscle.stiffness.bending


def test_the_evaluation_with_the_estimated_extrinsic_agrees_with_the_true_one(arm, tmp_path):
    """Every step's model tag RMS within 5 mm of the evaluation given the true extrinsic (the
    rig without a base-mount error: the estimate can only be judged against the frame the
    base tag defines, here the true one up to m3's clamping error, which the reference holds)."""
    truth = rig_truth(arm, 6, base_mount=None)
    bag = write_sweep_bag(tmp_path / "bag", arm, truth, options=rig_options(6))
    k = arm.tags.index(arm.tags.base)
    reference = arm.tag_mounts[k] @ se3_inverse(truth.tag_mounts[k]) @ bag.extrinsic
    estimated = evaluate_bag(bag.path, arm, options=EvaluateOptions())
    given = evaluate_bag(bag.path, arm, options=EvaluateOptions(base_transform=reference))
    a = np.array([c.tag_rms_error for c in estimated.steps])
    b = np.array([c.tag_rms_error for c in given.steps])
    assert a.shape == b.shape and len(a) >= 10
    assert np.nanmax(np.abs(a - b)) < 0.005, np.abs(a - b)
    assert math.isfinite(np.nanmean(a))


def test_geometry_the_data_cannot_hold_is_refused_with_the_reason(arm, rigs, two_section_arm):
    _, _, steps = rigs[1]
    with pytest.raises(
        CalibrationError, match=r"base_mount_roll: with a known camera extrinsic \(--extrinsic\)"
    ):
        calibrate(arm, steps, "bending,base_mount_roll", base_aligned=False)
    with pytest.raises(CalibrationError, match="base_mount includes base_mount_roll"):
        calibrate(arm, steps, "base_mount,base_mount_roll")
    with pytest.raises(CalibrationError, match="geometry calibration covers single-section arms"):
        calibrate(two_section_arm, steps, "bending,tag_mounts")
    # apply_parameters builds a truth with geometry, and refuses unknown names
    moved = apply_parameters(arm, {"base_mount_roll": 0.2, "tag_mounts": 0.1})
    assert abs(true_roll(arm, moved) - 0.2) < 1e-12
    with pytest.raises(CalibrationError, match="unknown parameter"):
        apply_parameters(arm, {"base_mount": 0.2})
