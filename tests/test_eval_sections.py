"""cctm-eval for multi-section arms: the joint section-twist fit and the evaluation of a bag.

The expected tips are products of exponentials written out here (scipy's expm of the hat
matrix of each section's own single-section twist, the links of the arm file), not the
core's chain_tip; the truth arm of a bag is the same arm with another bending stiffness.
"""

import csv

import numpy as np
import pytest
from helpers import ARMS, hat
from scipy.linalg import expm

from cctm_model import ArmModel
from cctm_model.arm.multi_section import fit_section_twists
from cctm_model.bag.evaluate import EvaluateOptions, evaluate_bag
from cctm_model.bag.synthetic import DEFAULT_EXTRINSIC, SweepBagOptions, write_sweep_bag
from cctm_model.cli.evaluate import main
from cctm_model.estimation.tag_fit import FitError

TWO = ARMS / "two_section_spatial.yaml"
STEPS, HOLD = 2, 0.5


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_yaml(TWO)


@pytest.fixture(scope="module")
def stiffer(arm):
    """The truth of a mismatched model: every section 1.4 times as stiff in bending."""
    return arm.with_stiffness(bending=1.4 * arm.sections[0].muscle.stiffness.bending)


def independent_tip(arm, p):
    """L_0 expm(xi_0^) L_1 expm(xi_1^), each xi_k its section's own single-section twist."""
    T = np.eye(4)
    for sec in arm.sections:
        xi = sec.model.equilibrium_twist(p[sec.slice])
        T = T @ sec.link @ expm(hat(xi))
    return T


def random_pressures(arm, rng, n):
    lim = arm.actuator_pressure_limits
    return rng.uniform(lim[:, 0], lim[:, 1], (n, arm.n_actuators))


def base_frame_tags(arm, X):
    ids = list(arm.tags.ids)
    return ids, arm.tag_poses(X, ids)


# --- fit_section_twists ---------------------------------------------------------------


def test_fit_section_twists_recovers_the_section_twists_of_noiseless_tags(arm):
    rng = np.random.default_rng(3)
    for p in random_pressures(arm, rng, 4):
        X = arm.section_twists(p)
        ids, poses = base_frame_tags(arm, X)
        rest = arm.section_twists(arm.actuator_pressure_limits[:, 0])
        for orientations in (False, True):
            fit = fit_section_twists(arm, ids, poses, initial=rest, orientations=orientations)
            np.testing.assert_allclose(fit.twists, X, atol=1e-7)
            assert fit.rms < 1e-9 and fit.outliers == () and set(fit.used) == set(ids)
        assert np.allclose(arm.fit_section_twists(ids, poses, initial=X).twists, X, atol=1e-9)


def test_fit_section_twists_rejects_an_outlier_tag(arm):
    p = np.array([0.0, 150e3, 0.0, 0.0, 0.0, 250e3])
    X = arm.section_twists(p)
    ids, poses = base_frame_tags(arm, X)
    poses = poses.copy()
    poses[ids.index(50), :3, 3] += [0.0, 0.15, 0.0]  # a tag of the upper section, 15 cm off
    fit = fit_section_twists(arm, ids, poses, initial=arm.section_twists(np.zeros(6)))
    assert fit.outliers == (50,) and 50 not in fit.used
    np.testing.assert_allclose(fit.twists, X, atol=1e-7)
    assert fit.residuals[ids.index(50)] == pytest.approx(0.15, abs=1e-6)
    plain = fit_section_twists(arm, ids, poses, initial=X, robust=False)
    assert plain.outliers == () and np.max(np.abs(plain.twists - X)) > 1e-3  # the outlier pulls a plain fit


def test_fit_section_twists_needs_two_moving_tags_on_every_section(arm):
    X = arm.section_twists(np.zeros(6))
    ids = [6, 7, 8, 30, 41, 60]  # on the upper section with its own s > 0: 41 and 60 (40 is at its s = 0)
    with pytest.raises(FitError, match="too few on upper"):
        fit_section_twists(arm, ids[:-1], arm.tag_poses(X, ids[:-1]))
    fit = fit_section_twists(arm, ids, arm.tag_poses(X, ids))  # 41 and 60: enough
    np.testing.assert_allclose(fit.twists, X, atol=1e-7)
    with pytest.raises(FitError, match=r"initial must be 2 finite twists"):
        fit_section_twists(arm, ids, arm.tag_poses(X, ids), initial=np.zeros(6))


# --- the evaluation of a bag ------------------------------------------------------------


def test_noiseless_bag_of_the_nominal_arm_gives_zero_errors(arm, tmp_path):
    write_sweep_bag(tmp_path / "bag", arm, options=SweepBagOptions(layout_tags=True, steps=STEPS, hold=HOLD))
    ev = evaluate_bag(
        tmp_path / "bag", arm, report_dir=tmp_path / "report", options=EvaluateOptions(progress=False)
    )
    assert len(ev.steps) == 3 * arm.n_actuators  # per muscle: rest and STEPS levels
    np.testing.assert_allclose(ev.base_transform, DEFAULT_EXTRINSIC, atol=1e-9)  # from the base tag alone
    for s in ev.steps:
        length = sum(
            float(sec.model.shape(sec.model.equilibrium_twist(s.pressures[sec.slice])).arc_length)
            for sec in arm.sections
        )
        assert s.arm_length == pytest.approx(length, rel=1e-9)
        assert s.tip_error <= 1e-6 * length
        np.testing.assert_allclose(s.model_tip, independent_tip(arm, s.pressures)[:3, 3], atol=1e-12)
        np.testing.assert_allclose(s.measured_twist, s.model_twist, atol=1e-7)
        assert np.all(s.section_twist_error_v < 1e-8) and np.all(s.section_twist_error_w < 1e-7)
        np.testing.assert_allclose(s.measured_section_curvature, s.model_section_curvature, atol=1e-7)
    assert np.nanmax(ev.normalized_tip_error) < 1e-6
    assert {f.name for f in ev.files} == {
        "summary.csv",
        "summary.txt",
        "curvature.png",
        "tip_error.png",
        "backbones.png",
    }


def test_a_stiffer_truth_gives_the_independent_model_vs_truth_tip_difference(arm, stiffer, tmp_path):
    write_sweep_bag(
        tmp_path / "bag", arm, stiffer, options=SweepBagOptions(layout_tags=True, steps=STEPS, hold=HOLD)
    )
    ev = evaluate_bag(tmp_path / "bag", arm, options=EvaluateOptions(progress=False, use_orientations=True))
    inflated = [s for s in ev.steps if s.inflated != "none"]
    assert len(inflated) == STEPS * arm.n_actuators
    for s in ev.steps:
        expected = np.linalg.norm(
            independent_tip(arm, s.pressures)[:3, 3] - independent_tip(stiffer, s.pressures)[:3, 3]
        )
        assert s.tip_error == pytest.approx(expected, rel=1e-6, abs=1e-9)
        truth = [sec.model.equilibrium_twist(s.pressures[sec.slice]) for sec in stiffer.sections]
        model = [sec.model.equilibrium_twist(s.pressures[sec.slice]) for sec in arm.sections]
        for k in range(arm.n_sections):
            assert s.section_twist_error_w[k] == pytest.approx(
                np.linalg.norm(truth[k][3:] - model[k][3:]), rel=1e-5, abs=1e-8
            )
            assert s.section_twist_error_v[k] == pytest.approx(
                np.linalg.norm(truth[k][:3] - model[k][:3]), rel=1e-5, abs=1e-9
            )
    for s in inflated:
        assert s.tip_error > 5e-3  # millimetres of tip difference, well above the fit's 1e-9
    # An inflated lower muscle moves the whole upper section: its error shows at the tip
    # even though the upper section's own twist is right.
    lower = [s for s in inflated if s.inflated in ("m1", "m2", "m3")]
    assert all(s.section_twist_error_w[1] < 1e-7 < s.section_twist_error_w[0] for s in lower)


def test_cctm_eval_cli_on_a_two_section_bag_exits_0_and_writes_its_report(arm, tmp_path, capsys):
    bag = tmp_path / "two_section"
    write_sweep_bag(
        bag,
        arm,
        options=SweepBagOptions(
            layout_tags=True, steps=STEPS, hold=HOLD, custom_data={"cctm.arm_config": str(TWO.resolve())}
        ),
    )
    out = tmp_path / "report"
    assert main([str(bag), "-o", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "two_section_spatial" in printed and "lower k mod" in printed and "upper dw" in printed
    assert {p.name for p in out.iterdir()} == {
        "summary.csv",
        "summary.txt",
        "curvature.png",
        "tip_error.png",
        "backbones.png",
    }
    with open(out / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * arm.n_actuators
    cols = set(rows[0])
    assert {f"p_m{i}_pa" for i in range(1, 7)} <= cols
    assert {
        "lower_model_curvature_rad",
        "upper_measured_torsion_rad",
        "upper_twist_error_v_m",
        "lower_twist_error_w_rad",
    } <= cols
    assert "model_curvature_rad" not in cols  # no whole-arm curvature of a chain
    for r in rows:
        assert float(r["tip_error_m"]) <= 1e-6 * float(r["arm_length_m"])
        p = np.array([float(r[f"p_m{i}_pa"]) for i in range(1, 7)])
        tip = independent_tip(arm, p)[:3, 3]
        np.testing.assert_allclose([float(r[f"model_tip_{c}_m"]) for c in "xyz"], tip, atol=1e-12)
        np.testing.assert_allclose([float(r[f"measured_tip_{c}_m"]) for c in "xyz"], tip, atol=1e-6)


def test_synthetic_multi_section_bags_are_layout_tags_only(arm, tmp_path):
    with pytest.raises(ValueError, match="2 sections: its synthetic tags are those of its layout"):
        write_sweep_bag(tmp_path / "bag", arm, options=SweepBagOptions(steps=STEPS, hold=HOLD))
    with pytest.raises(ValueError, match="loaded truth"):
        write_sweep_bag(
            tmp_path / "bag2", arm, options=SweepBagOptions(layout_tags=True, truth_gravity=[0.0, 0.0, -9.81])
        )


def test_tags_with_arc_positions_are_refused_for_a_multi_section_arm_with_exit_2(arm, tmp_path, capsys):
    # A bag of six pressures (m1..m6, as the two-section arm) whose tags lie on one backbone
    # at arc positions: a chain cannot be fitted to them.
    six = ArmModel.from_dict(
        {
            "name": "six",
            "muscle": str(ARMS.parent / "muscle.yaml"),
            "actuators": [{"name": f"m{i + 1}", "radius": 0.0254, "angle": i * np.pi / 3} for i in range(6)],
        }
    )
    bag = tmp_path / "arc_tags"
    write_sweep_bag(bag, six, options=SweepBagOptions(levels=np.zeros((2, 6)), hold=HOLD))
    assert main([str(bag), "--arm", str(TWO), "--no-plots", "--no-progress", "-o", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "arm 'two_section_spatial' has 2 sections: its tags must be those of its layout (by id)" in err


def test_cctm_calibrate_still_refuses_a_multi_section_arm_with_exit_2(arm, tmp_path, capsys):
    # read_bag_steps no longer refuses multi-section arms (cctm-eval takes them); calibration does.
    from cctm_model.cli.calibrate import main as calibrate

    bag = tmp_path / "two_section"
    write_sweep_bag(bag, arm, options=SweepBagOptions(layout_tags=True, steps=1, hold=HOLD))
    assert calibrate([str(bag), "--arm", str(TWO), "-o", str(tmp_path / "m.yaml"), "--no-progress"]) == 2
    assert (
        "arm 'two_section_spatial' has 2 sections: cctm-calibrate supports single-section arms only"
        in capsys.readouterr().err
    )
    assert not (tmp_path / "m.yaml").exists()
