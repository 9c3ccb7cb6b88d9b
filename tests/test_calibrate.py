"""cctm-calibrate (cctm_model.calibration.calibrate): muscle parameters fitted to rig-style tag bags
written from a known truth arm (bag.synthetic), noiseless and noisy; the calibrated YAML;
the command end to end; and the clear errors on bad input. The loaded model: axial
stiffness and mass recovered from a loaded truth (camera_sim's TruthModel), the
identifiability rule, the arm file with the fitted mass."""

from __future__ import annotations

import dataclasses
import subprocess

import numpy as np
import pytest
import yaml
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.bag.evaluate import EvaluateOptions, StepOptions, evaluate_bag, read_bag_steps
from cctm_model.bag.synthetic import SweepBagOptions, write_sweep_bag
from cctm_model.calibration.calibrate import (
    CalibrationError,
    TagStep,
    apply_parameters,
    arm_yaml,
    calibrate,
    calibrated_muscle,
    muscle_yaml,
    parse_fit,
)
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
    return write_sweep_bag(
        tmp_path_factory.mktemp("cal") / "clean",
        arm,
        truth,
        options=SweepBagOptions(steps=4, hold=1.0, layout_tags=True),
    )


@pytest.fixture(scope="module")
def noisy_bag(tmp_path_factory, arm, truth):
    """1 cm and 0.02 rad of noise, a fifth of the tags missed per capture, 3 % outliers."""
    path = tmp_path_factory.mktemp("cal") / "noisy"
    return write_sweep_bag(
        path,
        arm,
        truth,
        options=SweepBagOptions(
            steps=4,
            hold=2.0,
            layout_tags=True,
            position_noise=0.01,
            orientation_noise=0.02,
            dropout=0.2,
            outlier_rate=0.03,
            seed=1,
        ),
    )


def tag_steps(bag, arm) -> list[TagStep]:
    m = read_bag_steps(bag.path, arm, options=StepOptions(progress=False))
    return [
        TagStep(s.pressures, med.ids, med.poses[:, :3, 3], str(k))
        for k, (s, med) in enumerate(zip(m.steps, m.medians))
    ]


# --------------------------------------------------------------------------- the core


def test_length_scale_scales_the_contraction_curve(arm):
    m = calibrated_muscle(arm.spec.muscle, {"length_scale": 1.03, "bending": 1.4e-4})
    p = np.linspace(0.0, 380e3, 7)
    np.testing.assert_allclose(m.contraction.length(p), 1.03 * arm.contraction.length(p), rtol=1e-12)
    assert m.stiffness.bending == 1.4e-4 and m.stiffness.shear == arm.spec.muscle.stiffness.shear
    # the twist is linear in the free lengths: the whole twist scales with k at fixed stiffness
    p3 = [200e3, 0.0, 50e3]
    np.testing.assert_allclose(
        apply_parameters(arm, {"length_scale": 1.03}).equilibrium_twist(p3),
        1.03 * arm.equilibrium_twist(p3),
        rtol=1e-12,
    )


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
    assert (
        0 < cal.standard_errors["bending"] < 0.15 * 1.4e-4 and 0 < cal.standard_errors["length_scale"] < 0.01
    )
    assert not cal.notes  # both determined, neither at a bound
    held = cal.errors(held_out=True)
    assert held["calibrated_tip_error"] < 0.75 * held["nominal_tip_error"]
    assert held["calibrated_tag_rms"] < held["nominal_tag_rms"]
    assert all(np.isfinite([r.calibrated_tip_error for r in cal.steps]))


def test_a_poorly_determined_parameter_is_said(arm, noisy_bag):
    """Shear with bending on a one-muscle sweep: fitted anyway (select=False) it is said to
    be poorly determined; by default the cross-validation leaves it out, and says so."""
    steps = tag_steps(noisy_bag, arm)
    forced = calibrate(arm, steps, "bending,length_scale,shear", select=False)
    assert forced.fit == ("bending", "length_scale", "shear")
    assert any("poorly determined" in n and "shear" in n for n in forced.notes)
    cal = calibrate(arm, steps, "bending,length_scale,shear")
    assert cal.requested == ("bending", "length_scale", "shear") and "shear" not in cal.fit
    assert any(n.startswith("not fitted: shear") and "cross-validation" in n for n in cal.notes)
    assert len(cal.selection) == 8 and cal.selection[0].names == ()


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
    np.testing.assert_allclose(
        m.contraction.coefficients,
        cal.values["length_scale"] * np.array(arm.contraction.coefficients),
        rtol=1e-15,
    )
    header = [line for line in text.splitlines() if line.startswith("#")]
    joined = "\n".join(header)
    for expected in (
        "cctm-calibrate on 20",
        str(clean_bag.path),
        "bending: 0.0001 ->",
        "length_scale: 1.0 ->",
        "Held out (seed 0",
        "tip error/L",
        "Command:",
    ):
        assert expected in joined
    # an arm file whose muscle: points at it runs the calibrated model
    d = yaml.safe_load(HELICAL.read_text())
    d["muscle"] = str(path)
    calibrated = ArmModel.from_dict(d)
    np.testing.assert_allclose(
        calibrated.equilibrium_twist([300e3, 0, 0]),
        cal.calibrated_arm.equilibrium_twist([300e3, 0, 0]),
        rtol=1e-12,
    )


# ---------------------------------------------------------------------------- the CLI


def test_cctm_calibrate_end_to_end(noisy_bag, tmp_path):
    from ros_harness import executable

    out, plots = tmp_path / "calibrated" / "muscle.yaml", tmp_path / "plots"
    res = subprocess.run(
        [
            executable("cctm_model", "cctm-calibrate"),
            str(noisy_bag.path),
            "--arm",
            str(HELICAL),
            "-o",
            str(out),
            "--plots",
            str(plots),
            "--seed",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert res.returncode == 0, res.stderr
    assert "bending" in res.stdout and "held out" in res.stdout and f"wrote {out}" in res.stdout
    assert "calibrating" in res.stderr  # the progress bar
    m = load_muscle(out)
    assert m.stiffness.bending == pytest.approx(1.4e-4, rel=0.15)
    for name in ("calibration_curvature.png", "calibration_tip_error.png", "calibration_tag_rms.png"):
        assert (plots / name).read_bytes()[:8] == PNG_MAGIC
    # cctm-eval with the calibrated muscle: closer to the measurement than the nominal one
    nominal = evaluate_bag(noisy_bag.path, HELICAL, options=EvaluateOptions(progress=False))
    calibrated = evaluate_bag(noisy_bag.path, HELICAL, out, options=EvaluateOptions(progress=False))
    assert np.mean(calibrated.normalized_tip_error) < 0.75 * np.mean(nominal.normalized_tip_error)


def run_cli(*args):
    from ros_harness import executable

    return subprocess.run(
        [executable("cctm_model", "cctm-calibrate"), *map(str, args), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_cli_errors_are_clear(tmp_path, arm, clean_bag):
    no_tags = write_sweep_bag(
        tmp_path / "notags", arm, options=SweepBagOptions(steps=2, hold=0.5, include_tags=False)
    )
    backbone = write_sweep_bag(tmp_path / "backbone", arm, options=SweepBagOptions(steps=2, hold=0.5))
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
        (
            (clean_bag.path, "--arm", HELICAL, "-o", out, "--fit", "bending,stiffness"),
            "unknown parameter(s) 'stiffness'",
        ),
        ((clean_bag.path, "--arm", HELICAL, "-o", out, "--holdout", "0.8"), "too few steps"),
    ]
    for args, message in cases:
        res = run_cli(*args)
        assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr, (
            args,
            res.stderr,
        )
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


# --------------------------------------------------------------- the loaded model (k_a, mass)

GRAVITY = (9.81, 0.0, 0.0)  # the arm hanging down along its base x axis, as camera_sim's truth
LOADED_TRUTH = {"bending": 1.4e-4, "length_scale": 1.03, "axial_stiffness": 300.0}  # nominal k_a: 400 N/m


def loaded_steps(arm, values, *, noise, seed, levels=3, tip_mass=None):
    """TagSteps of a loaded truth (camera_sim's TruthModel: its own solve and interpolation)
    at a one-muscle-at-a-time sweep: every layout tag, base frame, Gaussian position noise
    [m] (about a step median's of 1 cm tags), the truth's tip mass recorded on the steps."""
    from cctm_model.arm.sweep import one_at_a_time
    from cctm_sim_driver.truth import TruthModel

    truth = apply_parameters(arm, values)
    if tip_mass is not None:
        truth = truth.with_masses(tip_mass=tip_mass)
    model = TruthModel(truth, torsion=None, gravity=GRAVITY)
    rng = np.random.default_rng(seed)
    s = np.array([m.s for m in arm.tags.markers])
    out = []
    for k, p in enumerate(one_at_a_time(arm, levels)[1]):
        shape = model.shape(truth.free_lengths(p))
        assert shape.converged
        positions = (shape.poses(s) @ truth.tag_mounts)[:, :3, 3] + rng.normal(0.0, noise, (s.size, 3))
        out.append(
            TagStep(
                np.asarray(p, dtype=float), np.array(arm.tags.ids), positions, f"{tip_mass}#{k}", tip_mass
            )
        )
    return out


def test_loaded_solution_interpolates_an_unloaded_helix_exactly(arm):
    xi = arm.equilibrium_twist([250e3, 0.0, 60e3])
    sol = arm.solve_loaded([250e3, 0.0, 60e3], num=20)
    s = np.array([0.0, 0.2693, 0.5738, 0.855, 1.0])
    np.testing.assert_allclose(sol.poses_at(s), arm.backbone_poses(xi, s=s), rtol=0, atol=1e-12)


def test_noiseless_loaded_calibration_recovers_axial_stiffness(arm):
    cal = calibrate(
        arm,
        loaded_steps(arm, LOADED_TRUTH, noise=0.0, seed=0),
        "bending,length_scale,axial_stiffness",
        gravity=GRAVITY,
    )
    assert cal.loaded and cal.values["mass"] == arm.spec.mass == 0.3  # the configured (weighed) mass, kept
    assert cal.values["axial_stiffness"] == pytest.approx(300.0, rel=1e-6)
    assert cal.values["bending"] == pytest.approx(1.4e-4, rel=1e-6)
    assert cal.values["length_scale"] == pytest.approx(1.03, abs=1e-8)
    assert cal.muscle.axial_stiffness == cal.values["axial_stiffness"]
    held = cal.errors(held_out=True)
    assert held["nominal_tip_error"] > 0.02  # nominal misses by a few % of L
    assert held["calibrated_tip_error"] < 1e-6 and cal.rms < 1e-6


def test_noisy_loaded_calibration_recovers_axial_stiffness(arm):
    """2 mm noise per tag (a 20-capture median of 1 cm tags). k_a within 20 %: over five
    noise seeds it came out 257 .. 331 N/m (truth 300, nominal 400), each within 2.5 reported
    sigma. The unloaded fit of the same steps puts the sag into a too-high bending (about
    3e-4 m^2); the loaded one's held-out tip error is lower."""
    steps = loaded_steps(arm, LOADED_TRUTH, noise=0.002, seed=1)
    cal = calibrate(arm, steps, "bending,length_scale,axial_stiffness", gravity=GRAVITY)
    k_a, sigma = cal.values["axial_stiffness"], cal.standard_errors["axial_stiffness"]
    assert k_a == pytest.approx(300.0, rel=0.2) and 0 < sigma < 0.15 * 300.0
    assert abs(k_a - 300.0) < 3 * sigma
    assert cal.values["length_scale"] == pytest.approx(1.03, abs=0.005)
    assert not cal.notes
    held = cal.errors(held_out=True)
    assert held["calibrated_tip_error"] < 0.5 * held["nominal_tip_error"]
    assert held["calibrated_tag_rms"] < 0.5 * held["nominal_tag_rms"]
    unloaded = calibrate(arm, steps, "bending,length_scale").errors(held_out=True)
    assert held["calibrated_tip_error"] < unloaded["calibrated_tip_error"]


def test_axial_stiffness_and_mass_from_two_tip_masses(arm):
    """Steps with the bare tip and with a known 0.3 kg payload: the payload's m g / k_a sets k_a,
    then the mass. Noiseless exact; with 2 mm noise (five seeds: k_a 276 .. 309 N/m, mass
    0.34 .. 0.44 kg, truth 300 N/m and 0.4 kg, nominal 400 and 0.3) within 15 % and 20 %."""
    truth = LOADED_TRUTH | {"mass": 0.4}
    fit = "bending,length_scale,axial_stiffness,mass"
    clean = loaded_steps(arm, truth, noise=0.0, seed=0, levels=2, tip_mass=0.0) + loaded_steps(
        arm, truth, noise=0.0, seed=0, levels=2, tip_mass=0.3
    )
    cal = calibrate(arm, clean, fit, gravity=GRAVITY)
    assert cal.values["axial_stiffness"] == pytest.approx(300.0, rel=1e-6) and cal.values[
        "mass"
    ] == pytest.approx(0.4, rel=1e-6)
    assert (
        cal.calibrated_arm.spec.mass == cal.values["mass"]
        and cal.calibrated_arm.spec.muscle.axial_stiffness == cal.values["axial_stiffness"]
    )
    noisy = loaded_steps(arm, truth, noise=0.002, seed=0, tip_mass=0.0) + loaded_steps(
        arm, truth, noise=0.002, seed=10, tip_mass=0.3
    )
    cal = calibrate(arm, noisy, fit, gravity=GRAVITY)
    assert cal.values["axial_stiffness"] == pytest.approx(300.0, rel=0.15)
    assert cal.values["mass"] == pytest.approx(0.4, rel=0.2)
    assert abs(cal.values["mass"] - 0.4) < 3 * cal.standard_errors["mass"]
    held = cal.errors(held_out=True)
    assert held["calibrated_tip_error"] < 0.5 * held["nominal_tip_error"]


def test_unidentifiable_loaded_requests_are_refused(arm):
    steps = loaded_steps(arm, LOADED_TRUTH | {"mass": 0.4}, noise=0.0, seed=0, levels=2)
    with pytest.raises(
        CalibrationError,
        match=r"axial_stiffness and mass cannot both be fitted.*same known tip mass \(0 kg\).*weigh the arm",
    ):
        calibrate(arm, steps, "axial_stiffness,mass", gravity=GRAVITY)
    # one known payload on every step is no better: only the ratios mass*g/k_a, tip_mass*g/k_a show
    payload = [dataclasses.replace(st, tip_mass=0.2) for st in steps]
    with pytest.raises(CalibrationError, match=r"same known tip mass \(0.2 kg\)"):
        calibrate(arm, payload, "bending,axial_stiffness,mass", gravity=GRAVITY)
    with pytest.raises(
        CalibrationError, match=r"axial_stiffness change the arm's shape only under a load: give the gravity"
    ):
        calibrate(arm, steps, "axial_stiffness")
    with pytest.raises(CalibrationError, match=r"mass change the arm's shape only under a load"):
        calibrate(arm, steps, "mass", gravity=(0.0, 0.0, 0.0))
    with pytest.raises(CalibrationError, match=r"axial_stiffness needs a load.*mass 0 kg"):
        calibrate(arm.with_masses(mass=0.0), steps, "axial_stiffness", gravity=GRAVITY)
    with pytest.raises(CalibrationError, match="gravity must be 3 finite values"):
        calibrate(arm, steps, "bending", gravity=(9.81, 0.0))
    # the fit of one of them alone is defined: mass with k_a known
    cal = calibrate(arm, steps, "mass", gravity=GRAVITY, holdout=0.0)
    assert cal.values["axial_stiffness"] == 400.0 and np.isfinite(cal.values["mass"])


def test_loaded_yaml_says_the_model_and_the_arm_gets_the_mass(arm, tmp_path):
    truth = LOADED_TRUTH | {"mass": 0.4}
    steps = loaded_steps(arm, truth, noise=0.0, seed=0, levels=2, tip_mass=0.0) + loaded_steps(
        arm, truth, noise=0.0, seed=0, levels=2, tip_mass=0.3
    )
    cal = calibrate(arm, steps, "axial_stiffness,mass", gravity=GRAVITY)
    muscle_path, arm_path = tmp_path / "muscle_cal.yaml", tmp_path / "arms" / "arm_cal.yaml"
    text = muscle_yaml(cal, [], "cctm-calibrate ...")
    muscle_path.write_text(text)
    assert load_muscle(muscle_path).axial_stiffness == cal.values["axial_stiffness"]
    assert (
        "under gravity [9.81, 0, 0] m/s^2 in the arm base frame" in text and "tip mass(es) 0, 0.3 kg" in text
    )
    assert "mass: 0.3 -> 0.4" in text and "set mass: in the arm file" in text
    arm_path.parent.mkdir()
    arm_path.write_text(arm_yaml(cal, muscle_path, arm_path))
    calibrated = ArmModel.from_yaml(arm_path)
    assert (
        calibrated.spec.mass == cal.values["mass"]
        and calibrated.spec.muscle.axial_stiffness == cal.values["axial_stiffness"]
    )
    assert calibrated.tags is not None and calibrated.actuator_names == arm.actuator_names
    np.testing.assert_allclose(
        calibrated.equilibrium_twist([300e3, 0, 0]),
        cal.calibrated_arm.equilibrium_twist([300e3, 0, 0]),
        rtol=1e-12,
    )
    # unloaded calibrations say so
    assert "Model: unloaded" in muscle_yaml(calibrate(arm, steps, "length_scale"), [])


def test_cctm_calibrate_loaded_end_to_end(tmp_path, arm):
    """A rig bag of a loaded truth (k_a 300 N/m, 1 cm tags): --gravity fits k_a, within 25 %."""
    truth = apply_parameters(arm, LOADED_TRUTH)
    bag = write_sweep_bag(
        tmp_path / "loaded",
        arm,
        truth,
        options=SweepBagOptions(
            steps=3,
            hold=2.0,
            layout_tags=True,
            position_noise=0.01,
            dropout=0.1,
            truth_gravity=GRAVITY,
            seed=3,
        ),
    )
    out, arm_out = tmp_path / "muscle.yaml", tmp_path / "arm.yaml"
    res = run_cli(
        bag.path,
        "--arm",
        HELICAL,
        "-o",
        out,
        "--fit",
        "bending,length_scale,axial_stiffness",
        "--gravity",
        "9.81",
        "0",
        "0",
        "--arm-output",
        arm_out,
    )
    assert res.returncode == 0, res.stderr
    assert "loaded model, gravity [9.81, 0, 0]" in res.stdout and f"wrote {out} and {arm_out}" in res.stdout
    assert load_muscle(out).axial_stiffness == pytest.approx(300.0, rel=0.25)
    assert ArmModel.from_yaml(arm_out).spec.muscle.axial_stiffness == load_muscle(out).axial_stiffness
    res = run_cli(
        bag.path,
        "--arm",
        HELICAL,
        "-o",
        tmp_path / "m2.yaml",
        "--fit",
        "axial_stiffness,mass",
        "--gravity",
        "9.81",
        "0",
        "0",
    )
    assert res.returncode == 2 and "cannot both be fitted" in res.stderr and "Traceback" not in res.stderr
    res = run_cli(bag.path, "--arm", HELICAL, "-o", tmp_path / "m2.yaml", "--fit", "axial_stiffness")
    assert res.returncode == 2 and "--gravity GX GY GZ" in res.stderr
    assert not (tmp_path / "m2.yaml").exists()
