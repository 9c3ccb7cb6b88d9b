"""cctm-calibrate (cctm_model.calibrate): muscle parameters fitted to rig-style tag bags
written from a known truth arm (bag.synthetic), noiseless and noisy; the calibrated YAML;
the command end to end; and the clear errors on bad input."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
import yaml
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.bag.evaluate import evaluate_bag, read_bag_steps
from cctm_model.bag.synthetic import write_sweep_bag
from cctm_model.calibrate import CalibrationError, TagStep, apply_parameters, calibrate, calibrated_muscle, muscle_yaml, parse_fit
from cctm_model.config import load_muscle

HELICAL = ARMS / "helical_50mm.yaml"
PLANAR = ARMS / "planar_50mm.yaml"
TRUTH = {"bending": 1.4e-4, "length_scale": 1.03}  # nominal: 1.0e-4 m^2 and 1
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_yaml(HELICAL)


@pytest.fixture(scope="module")
def truth(arm):
    return apply_parameters(arm, TRUTH)


@pytest.fixture(scope="module")
def clean_bag(tmp_path_factory, arm, truth):
    return write_sweep_bag(tmp_path_factory.mktemp("cal") / "clean", arm, truth, steps=4, hold=1.0, layout_tags=True)


@pytest.fixture(scope="module")
def noisy_bag(tmp_path_factory, arm, truth):
    """1 cm and 0.02 rad of noise, a fifth of the tags missed per capture, 3 % outliers."""
    path = tmp_path_factory.mktemp("cal") / "noisy"
    return write_sweep_bag(
        path, arm, truth, steps=4, hold=2.0, layout_tags=True, position_noise=0.01, orientation_noise=0.02, dropout=0.2, outlier_rate=0.03, seed=1
    )


def tag_steps(bag, arm) -> list[TagStep]:
    m = read_bag_steps(bag.path, arm, progress=False)
    return [TagStep(s.pressures, med.ids, med.poses[:, :3, 3], str(k)) for k, (s, med) in enumerate(zip(m.steps, m.medians))]


# --------------------------------------------------------------------------- the core


def test_length_scale_scales_the_contraction_curve(arm):
    m = calibrated_muscle(arm.spec.muscle, {"length_scale": 1.03, "bending": 1.4e-4})
    p = np.linspace(0.0, 380e3, 7)
    np.testing.assert_allclose(m.contraction.length(p), 1.03 * arm.contraction.length(p), rtol=1e-12)
    assert m.stiffness.bending == 1.4e-4 and m.stiffness.shear == arm.spec.muscle.stiffness.shear
    # the twist is linear in the free lengths: the whole twist scales with k at fixed stiffness
    p3 = [200e3, 0.0, 50e3]
    np.testing.assert_allclose(apply_parameters(arm, {"length_scale": 1.03}).equilibrium_twist(p3), 1.03 * arm.equilibrium_twist(p3), rtol=1e-12)


def test_noiseless_calibration_recovers_the_truth(arm, clean_bag):
    cal = calibrate(arm, tag_steps(clean_bag, arm))
    assert cal.fit == ("bending", "length_scale")
    assert cal.values["bending"] == pytest.approx(1.4e-4, rel=1e-6)
    assert cal.values["length_scale"] == pytest.approx(1.03, abs=1e-8)
    assert cal.values["shear"] == cal.nominal["shear"]  # not fitted, kept
    held = cal.errors(held_out=True)
    assert held["steps"] == round(0.3 * len(cal.steps))
    assert held["nominal_tip_error"] > 0.02  # the nominal model misses the truth by a few % of L
    assert held["calibrated_tip_error"] < 1e-6 and held["calibrated_tag_rms"] < 1e-6
    assert cal.rms < 1e-6


def test_noisy_calibration_recovers_the_truth_within_tolerance(arm, noisy_bag):
    """Tolerances: bending within 15 %, the length scale within 1 % (over five noise seeds
    the errors were at most 8 % and 0.5 %, each within about 2.5 reported sigma)."""
    cal = calibrate(arm, tag_steps(noisy_bag, arm), holdout=0.3, seed=0)
    assert cal.values["bending"] == pytest.approx(1.4e-4, rel=0.15)
    assert cal.values["length_scale"] == pytest.approx(1.03, abs=0.01)
    assert 0 < cal.standard_errors["bending"] < 0.15 * 1.4e-4 and 0 < cal.standard_errors["length_scale"] < 0.01
    assert not cal.notes  # both determined, neither at a bound
    held = cal.errors(held_out=True)
    assert held["calibrated_tip_error"] < 0.75 * held["nominal_tip_error"]
    assert held["calibrated_tag_rms"] < held["nominal_tag_rms"]
    assert all(np.isfinite([r.calibrated_tip_error for r in cal.steps]))


def test_a_poorly_determined_parameter_is_said(arm, noisy_bag):
    cal = calibrate(arm, tag_steps(noisy_bag, arm), "bending,length_scale,shear")
    assert any("poorly determined" in n and "shear" in n for n in cal.notes)


def test_the_held_out_steps_are_seeded(arm, clean_bag):
    steps = tag_steps(clean_bag, arm)
    held = [tuple(r.held_out for r in calibrate(arm, steps, holdout=0.3, seed=s).steps) for s in (0, 0, 1)]
    assert held[0] == held[1] != held[2]
    assert not any(r.held_out for r in calibrate(arm, steps, holdout=0.0).steps)


def test_yaml_reads_back_and_says_how_it_was_made(arm, clean_bag, tmp_path):
    cal = calibrate(arm, tag_steps(clean_bag, arm))
    text = muscle_yaml(cal, [clean_bag.path], "cctm-calibrate ...")
    path = tmp_path / "muscle_cal.yaml"
    path.write_text(text)
    m = load_muscle(path)
    assert m.stiffness.bending == cal.values["bending"]
    np.testing.assert_allclose(m.contraction.coefficients, cal.values["length_scale"] * np.array(arm.contraction.coefficients), rtol=1e-15)
    header = [line for line in text.splitlines() if line.startswith("#")]
    joined = "\n".join(header)
    for expected in ("cctm-calibrate on 20", str(clean_bag.path), "bending: 0.0001 ->", "length_scale: 1.0 ->", "Held out (seed 0", "tip error/L", "Command:"):
        assert expected in joined
    # an arm file whose muscle: points at it runs the calibrated model
    d = yaml.safe_load(HELICAL.read_text())
    d["muscle"] = str(path)
    calibrated = ArmModel.from_dict(d)
    np.testing.assert_allclose(calibrated.equilibrium_twist([300e3, 0, 0]), cal.calibrated_arm.equilibrium_twist([300e3, 0, 0]), rtol=1e-12)


# ---------------------------------------------------------------------------- the CLI


def test_cctm_calibrate_end_to_end(noisy_bag, tmp_path):
    from ros_harness import executable

    out, plots = tmp_path / "calibrated" / "muscle.yaml", tmp_path / "plots"
    res = subprocess.run(
        [executable("cctm_model", "cctm-calibrate"), str(noisy_bag.path), "--arm", str(HELICAL), "-o", str(out), "--plots", str(plots), "--seed", "2"],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert res.returncode == 0, res.stderr
    assert "bending" in res.stdout and "held out" in res.stdout and f"wrote {out}" in res.stdout
    assert "calibrating" in res.stderr  # the progress bar
    m = load_muscle(out)
    assert m.stiffness.bending == pytest.approx(1.4e-4, rel=0.15)
    for name in ("calibration_curvature.png", "calibration_tip_error.png"):
        assert (plots / name).read_bytes()[:8] == PNG_MAGIC
    # cctm-eval with the calibrated muscle: closer to the measurement than the nominal one
    nominal = evaluate_bag(noisy_bag.path, HELICAL, progress=False)
    calibrated = evaluate_bag(noisy_bag.path, HELICAL, out, progress=False)
    assert np.mean(calibrated.normalized_tip_error) < 0.75 * np.mean(nominal.normalized_tip_error)


def run_cli(*args):
    from ros_harness import executable

    return subprocess.run([executable("cctm_model", "cctm-calibrate"), *map(str, args), "--no-progress"], capture_output=True, text=True, timeout=120)


def test_cli_errors_are_clear(tmp_path, arm, clean_bag):
    no_tags = write_sweep_bag(tmp_path / "notags", arm, steps=2, hold=0.5, include_tags=False)
    backbone = write_sweep_bag(tmp_path / "backbone", arm, steps=2, hold=0.5)
    d = yaml.safe_load(HELICAL.read_text())
    del d["tags"]
    d["muscle"] = str(HELICAL.parent / d["muscle"])
    bare = tmp_path / "bare.yaml"
    bare.write_text(yaml.safe_dump(d))
    out = tmp_path / "m.yaml"
    cases = [
        ((no_tags.path, "--arm", HELICAL, "-o", out), "no usable tag observations on /camera/tags"),
        ((backbone.path, "--arm", HELICAL, "-o", out), "calibration needs tags of the arm's layout"),
        ((clean_bag.path, "--arm", bare, "-o", out), "has no tag layout"),
        ((clean_bag.path, "--arm", HELICAL, "-o", out, "--fit", "bending,stiffness"), "unknown parameter(s) 'stiffness'"),
        ((clean_bag.path, "--arm", HELICAL, "-o", out, "--holdout", "0.8"), "too few steps"),
    ]
    for args, message in cases:
        res = run_cli(*args)
        assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr, (args, res.stderr)
    assert not out.exists()


def test_core_errors(arm, clean_bag):
    steps = tag_steps(clean_bag, arm)
    with pytest.raises(CalibrationError, match=r"unknown parameter\(s\) 'kbar'"):
        parse_fit("bending,kbar")
    with pytest.raises(CalibrationError, match="no parameter to fit"):
        parse_fit(" , ")
    with pytest.raises(CalibrationError, match="too few steps: 3 usable"):
        calibrate(arm, steps[:3], holdout=0.0)
    with pytest.raises(CalibrationError, match="holdout must be a share"):
        calibrate(arm, steps, holdout=1.0)
    with pytest.raises(CalibrationError, match="length_scale must be finite and > 0"):
        calibrated_muscle(arm.spec.muscle, {"length_scale": -1.0})
    d = yaml.safe_load(PLANAR.read_text())
    del d["tags"]
    with pytest.raises(CalibrationError, match="has no tag layout"):
        calibrate(ArmModel.from_dict(d, base_dir=PLANAR.parent), [])
