"""cctm-eval --strain linear (issue 21, item 5): each step's layout tags fitted with a strain
linear in s as well as with one constant twist, and the report giving both tips.

The truths: an unloaded arm stiffer than the model (a constant twist per step: both fits
must find the same tip) and the same arm under gravity (no constant twist: the linear fit
must see it). The default evaluation must carry no linear-strain field at all.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.bag.compare import check_strain
from cctm_model.bag.evaluate import EvaluateOptions, evaluate_bag
from cctm_model.bag.report import LINEAR_COLUMNS
from cctm_model.bag.synthetic import SweepBagOptions, write_sweep_bag
from cctm_model.cli.evaluate import build_parser, main, options
from cctm_model.estimation.linear_strain import linear_strain_poses
from cctm_model.kinematics.backbone import backbone_poses

HELICAL = ARMS / "helical_50mm.yaml"
TWO = ARMS / "two_section_spatial.yaml"
# the rest and one muscle at two pressures: three steps keep the linear fits quick
LEVELS = [[0.0, 0.0, 0.0], [190e3, 0.0, 0.0], [0.0, 0.0, 380e3]]

#: summary.csv's header before --strain existed (the default report must keep it exactly)
DEFAULT_HEADER = (
    "arm,step,inflated,captures,used,t_start_s,t_end_s,p_m1_pa,p_m2_pa,p_m3_pa,"
    "model_curvature_rad,model_torsion_rad,model_tip_x_m,model_tip_y_m,model_tip_z_m,"
    "measured_curvature_rad,measured_torsion_rad,measured_tip_x_m,measured_tip_y_m,measured_tip_z_m,"
    "tip_error_m,arm_length_m,normalized_tip_error,tag_rms_error_m,fit_rms_m,outlier_ids,"
    "outlier_observations,level,visit,visits,visit_spread_m"
).split(",")


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_yaml(HELICAL)


@pytest.fixture(scope="module")
def stiffer(arm):
    """An unloaded truth 1.5 times as stiff in bending: a constant twist per step, not the model's."""
    return arm.with_stiffness(bending=1.5 * arm.spec.muscle.stiffness.bending)


@pytest.fixture(scope="module")
def rig_bag(tmp_path_factory, arm, stiffer):
    """Noiseless layout tags of the stiffer truth in a camera frame."""
    path = tmp_path_factory.mktemp("strain") / "rig"
    return write_sweep_bag(
        path, arm, stiffer, options=SweepBagOptions(levels=LEVELS, hold=1.0, layout_tags=True)
    )


@pytest.fixture(scope="module")
def linear_eval(rig_bag, tmp_path_factory):
    out = tmp_path_factory.mktemp("strain") / "report"
    ev = evaluate_bag(
        rig_bag.path, HELICAL, report_dir=out, options=EvaluateOptions(strain="linear", plots=False)
    )
    return ev, out


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


# ------------------------------------------------------------------ (a) both tips reported


def test_linear_strain_through_evaluate_options_reports_both_tips(linear_eval, arm):
    ev, out = linear_eval
    assert ev.strain == "linear" and len(ev.steps) == len(LEVELS)
    for s in ev.steps:
        assert s.linear_tip.shape == (3,) and s.linear_strain.shape == (12,)
        # the linear tip is the fitted strain's backbone at s = 1 (not exp of the mean twist)
        np.testing.assert_allclose(s.linear_tip, linear_strain_poses(s.linear_strain, [1.0])[0, :3, 3])
        assert s.linear_tip_error == pytest.approx(np.linalg.norm(s.model_tip - s.linear_tip))
        assert s.normalized_linear_tip_error == pytest.approx(s.linear_tip_error / s.arm_length)
        assert s.linear_fit_rms < 1e-6
    assert np.all(ev.tip_error[1:] > 1e-3)  # the truth is not the model: the tips differ
    rows = _csv(out / "summary.csv")
    header = rows[0]
    assert header[: len(DEFAULT_HEADER)] == DEFAULT_HEADER and header[len(DEFAULT_HEADER) :] == LINEAR_COLUMNS
    for row, s in zip(rows[1:], ev.steps):
        d = dict(zip(header, row))
        assert float(d["tip_error_m"]) == s.tip_error  # today's figure, next to the linear one
        assert [float(d[f"linear_tip_{c}_m"]) for c in "xyz"] == s.linear_tip.tolist()
        assert float(d["linear_tip_error_m"]) == s.linear_tip_error
        assert float(d["linear_normalized_tip_error"]) == s.normalized_linear_tip_error
        assert float(d["linear_fit_rms_m"]) == s.linear_fit_rms
    table = (out / "summary.txt").read_text()
    assert "tip err mm" in table and "lin tip err mm" in table and "lin rms mm" in table
    assert "(linear strain)" in table.splitlines()[-1] and "note: strain linear:" in table


def test_cctm_eval_strain_linear(rig_bag, linear_eval, tmp_path, capsys):
    assert options(build_parser().parse_args([str(rig_bag.path), "--strain", "linear"])).strain == "linear"
    out = tmp_path / "cli"
    argv = [str(rig_bag.path), "--arm", str(HELICAL), "-o", str(out), "--no-plots", "--no-progress"]
    assert main([*argv, "--strain", "linear"]) == 0
    printed = capsys.readouterr().out
    assert "lin tip err mm" in printed and "(linear strain)" in printed
    ev, report = linear_eval
    rows = _csv(out / "summary.csv")
    assert rows[0][-len(LINEAR_COLUMNS) :] == LINEAR_COLUMNS
    assert rows == _csv(report / "summary.csv")  # the command line is EvaluateOptions(strain="linear")


# --------------------------------------------- (b) a constant-twist truth: the tips agree


def test_on_a_constant_twist_truth_the_linear_and_constant_tips_agree(linear_eval):
    ev, _ = linear_eval
    for s in ev.steps:
        np.testing.assert_allclose(s.linear_tip, s.measured_tip, atol=1e-6)
        assert abs(s.linear_tip_error - s.tip_error) < 1e-6
        np.testing.assert_allclose(s.linear_strain[6:], 0.0, atol=1e-5)  # xi_1: no strain gradient
        np.testing.assert_allclose(s.linear_strain[:6], s.measured_twist, atol=1e-5)


def test_under_gravity_the_linear_tip_is_its_own(tmp_path, arm):
    """A truth hanging under its weight is no constant twist: the linear fit follows its tags
    far better and its tip is not the constant fit's (the linear figures are not a copy)."""
    bag = write_sweep_bag(
        tmp_path / "hanging",
        arm,
        options=SweepBagOptions(
            levels=LEVELS[:2],
            hold=1.0,
            layout_tags=True,
            frame_id="arm_base",
            truth_gravity=[0.0, 0.0, -9.81],
        ),
    )
    ev = evaluate_bag(bag.path, HELICAL, options=EvaluateOptions(strain="linear", plots=False))
    assert np.all(ev.linear_fit_rms < 0.5 * ev.fit_rms)
    gaps = [np.linalg.norm(s.linear_tip - s.measured_tip) for s in ev.steps]
    assert min(gaps) > 1e-3, gaps
    for s in ev.steps:  # the Magnus backbone's tip, which exp(mean strain) is not here
        magnus = linear_strain_poses(s.linear_strain, [1.0])[0, :3, 3]
        mean = backbone_poses(s.linear_strain[:6] + 0.5 * s.linear_strain[6:], [1.0])[0, :3, 3]
        np.testing.assert_allclose(s.linear_tip, magnus, atol=1e-12)
        assert np.linalg.norm(mean - magnus) > 1e-6
    assert np.all(np.abs(ev.linear_tip_error - ev.tip_error) > 1e-4)


# ------------------------------------------------------------ (c) bad values, clear errors


def test_an_invalid_strain_is_refused(rig_bag, capsys):
    with pytest.raises(SystemExit) as exc:
        main([str(rig_bag.path), "--arm", str(HELICAL), "--strain", "quadratic"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert (
        "--strain" in err and "invalid choice: 'quadratic'" in err and "constant" in err and "linear" in err
    )
    with pytest.raises(ValueError, match="strain must be one of constant, linear, got 'quadratic'"):
        EvaluateOptions(strain="quadratic")


def test_a_linear_strain_needs_layout_tags_of_one_section(tmp_path, arm, capsys):
    bag = write_sweep_bag(tmp_path / "backbone", arm, options=SweepBagOptions(levels=LEVELS[:1], hold=1.0))
    assert main([str(bag.path), "--arm", str(HELICAL), "--no-plots", "--strain", "linear"]) == 2
    assert "layout tags (ids) only, not to tags with arc positions" in capsys.readouterr().err
    assert main([str(bag.path), "--arm", str(HELICAL), "--no-plots"]) == 0  # constant: as before
    capsys.readouterr()
    with pytest.raises(ValueError, match="single-section arm only .* has 2 sections"):
        check_strain(ArmModel.from_yaml(TWO), "linear", layout_tags=True)
    check_strain(ArmModel.from_yaml(TWO), "constant", layout_tags=True)


# ------------------------------------------------------ (d) the default report is unchanged


def test_the_default_report_has_no_linear_fields(rig_bag, linear_eval, tmp_path):
    out = tmp_path / "default"
    ev = evaluate_bag(rig_bag.path, HELICAL, report_dir=out, options=EvaluateOptions(plots=False))
    assert ev.strain == "constant"
    assert all(s.linear_tip is None and s.linear_strain is None for s in ev.steps)
    assert np.all(np.isnan(ev.linear_tip_error)) and np.all(np.isnan(ev.linear_fit_rms))
    rows = _csv(out / "summary.csv")
    assert rows[0] == DEFAULT_HEADER
    table = (out / "summary.txt").read_text()
    assert "lin " not in table and "linear" not in table
    # the constant-twist figures are those of the linear evaluation, to the last digit
    lin, lin_out = linear_eval
    assert [r[: len(DEFAULT_HEADER)] for r in _csv(lin_out / "summary.csv")] == rows
    assert [s.tip_error for s in lin.steps] == [s.tip_error for s in ev.steps]
    # --strain constant is the default, byte for byte
    explicit = tmp_path / "explicit"
    argv = [str(rig_bag.path), "--arm", str(HELICAL), "-o", str(explicit), "--no-plots", "--no-progress"]
    assert main([*argv, "--strain", "constant"]) == 0
    assert (explicit / "summary.csv").read_bytes() == (out / "summary.csv").read_bytes()
    assert (explicit / "summary.txt").read_bytes() == (out / "summary.txt").read_bytes()
