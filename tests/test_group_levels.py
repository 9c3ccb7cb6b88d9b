"""cctm-eval and a pressure level visited in separate trials (steps at the same pressures,
e.g. up and down sweeps): kept apart by default, each step with its visit index, and said so;
pooled into one step per level with group_levels / --group-levels; the spread between the
visits of a level; summary.csv's old columns first, the new ones appended."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.bag.evaluate import EvaluateOptions, StepOptions, evaluate_bag, read_bag_steps, visit_spread
from cctm_model.bag.steps import PressureStep, assign_levels, levels_note, pool_levels
from cctm_model.bag.synthetic import SweepBagOptions, write_sweep_bag
from cctm_model.cli import evaluate as cli

HELICAL = ARMS / "helical_50mm.yaml"
# summary.csv of a one-section arm as it was before the visit columns (code outside the
# repository reads these by name and position)
OLD_COLUMNS = [
    "arm", "step", "inflated", "captures", "used", "t_start_s", "t_end_s",
    "p_m1_pa", "p_m2_pa", "p_m3_pa", "model_curvature_rad", "model_torsion_rad",
    "model_tip_x_m", "model_tip_y_m", "model_tip_z_m", "measured_curvature_rad", "measured_torsion_rad",
    "measured_tip_x_m", "measured_tip_y_m", "measured_tip_z_m",
    "tip_error_m", "arm_length_m", "normalized_tip_error", "tag_rms_error_m",
    "fit_rms_m", "outlier_ids", "outlier_observations",
]  # fmt: skip
NEW_COLUMNS = ["level", "visit", "visits", "visit_spread_m"]
QUIET = dict(progress=False)


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_yaml(HELICAL)


def _levels(arm, *rows):
    """(S, 3) levels: m1 at each of ``rows`` [Pa], m2 and m3 at rest."""
    p = np.zeros((len(rows), arm.n_actuators))
    p[:, 0] = rows
    return p


A, B = 150e3, 300e3
# An up-down sweep: each level twice. The second visits of A and B are 2 kPa and 1.5 kPa off
# (within the 3 kPa step tolerance): their shapes differ, as hysteresis would make them.
UP_DOWN = (0.0, A, B, A + 2000.0, 0.0, B + 1500.0)


@pytest.fixture(scope="module")
def up_down_bag(tmp_path_factory, arm):
    """Layout tags in the arm base frame, 2 mm noise: 3 levels visited in 6 steps."""
    path = tmp_path_factory.mktemp("levels") / "up_down"
    opts = SweepBagOptions(
        levels=_levels(arm, *UP_DOWN), hold=1.0, layout_tags=True, frame_id="arm_base", position_noise=0.002
    )
    return write_sweep_bag(path, arm, options=opts)


@pytest.fixture(scope="module")
def camera_bag(tmp_path_factory, arm):
    """The same sweep seen by a camera (the frame aligned by the base tag)."""
    path = tmp_path_factory.mktemp("levels") / "camera"
    opts = SweepBagOptions(levels=_levels(arm, *UP_DOWN), hold=1.0, layout_tags=True, position_noise=0.002)
    return write_sweep_bag(path, arm, options=opts)


def _positions(medians) -> dict:
    return {int(i): medians.poses[k, :3, 3] for k, i in enumerate(medians.ids)}


# ------------------------------------------------------------------------ the levels


def _step(p, t):
    return PressureStep(np.arange(3), np.arange(1, 3), np.array([p, 0.0]), t, t + 1.0)


def test_levels_are_visits_within_the_tolerance_of_each_other():
    steps = assign_levels([_step(p, t) for t, p in enumerate([0.0, 2500.0, 5000.0, 1000.0, 5000.0])], 3000.0)
    # 5000 is within 3000 of 2500 but not of 0: a new level (every visit within the tolerance)
    assert [(s.level, s.visit, s.visits) for s in steps] == [
        (0, 1, 3),
        (0, 2, 3),
        (1, 1, 2),
        (0, 3, 3),
        (1, 2, 2),
    ]
    assert levels_note(steps, False) == (
        "2 levels visited in 5 steps (1 level in 3 trials, 1 level in 2 trials); "
        "kept apart (--group-levels to pool them)"
    )
    assert levels_note(assign_levels([_step(0.0, 0), _step(9000.0, 1)], 3000.0), False) == (
        "no level visited twice (2 steps)"
    )


def test_pool_levels_joins_the_captures_of_the_visits():
    class Caps:
        pressures = np.array([[0.0, 0], [1, 0], [2, 0], [10, 0], [11, 0], [30, 0], [40, 0]])

    steps = [
        PressureStep(np.array([0, 1, 2]), np.array([1, 2]), np.array([1.5, 0]), 0.0, 1.0, 0, 1, 2),
        PressureStep(np.array([5, 6]), np.array([6]), np.array([40.0, 0]), 2.0, 3.0, 1, 1, 1),
        PressureStep(np.array([3, 4]), np.array([3, 4]), np.array([10.5, 0]), 4.0, 5.0, 0, 2, 2),
    ]
    pooled = pool_levels(steps, Caps())
    assert [(s.level, s.visit, s.visits) for s in pooled] == [(0, 0, 2), (1, 0, 1)]
    assert pooled[0].used.tolist() == [1, 2, 3, 4] and pooled[0].captures.tolist() == [0, 1, 2, 3, 4]
    assert pooled[0].pressures[0] == pytest.approx(np.median([1, 2, 10, 11]))  # 6: no visit's own
    assert (pooled[0].t_start, pooled[0].t_end) == (0.0, 5.0)


def test_visit_spread_is_the_rms_distance_between_the_visits(arm, up_down_bag):
    m = read_bag_steps(up_down_bag.path, arm, options=StepOptions(**QUIET))
    first, second = m.medians[1], m.medians[3]  # level A's two visits
    p1, p2 = _positions(first), _positions(second)
    ids = sorted(set(p1) & set(p2))
    by_hand = np.sqrt(np.mean([np.sum((p1[i] - p2[i]) ** 2) for i in ids]))
    assert visit_spread([first, second]) == pytest.approx(by_hand, rel=1e-12)
    assert visit_spread([first, None, second]) == pytest.approx(by_hand, rel=1e-12)
    assert np.isnan(visit_spread([first])) and np.isnan(visit_spread([None, None]))
    # three visits: the RMS over the three pairs
    third = m.medians[5]
    p3 = _positions(third)
    ids = sorted(set(p1) & set(p2) & set(p3))
    d2 = [np.sum((a[i] - b[i]) ** 2) for a, b in ((p1, p2), (p1, p3), (p2, p3)) for i in ids]
    assert visit_spread([first, second, third]) == pytest.approx(np.sqrt(np.mean(d2)), rel=1e-12)


# ------------------------------------------------------------- kept apart and pooled


def test_kept_apart_by_default_with_the_visit_index(arm, up_down_bag, tmp_path):
    ev = evaluate_bag(
        up_down_bag.path, arm, report_dir=tmp_path / "r", options=EvaluateOptions(plots=False, **QUIET)
    )
    assert len(ev.steps) == 6 and ev.repeated_levels
    assert [(s.level, s.visit, s.visits) for s in ev.steps] == [
        (0, 1, 2), (1, 1, 2), (2, 1, 2), (1, 2, 2), (0, 2, 2), (2, 2, 2),
    ]  # fmt: skip
    note = "3 levels visited in 6 steps (2 trials each); kept apart (--group-levels to pool them)"
    assert any(n.startswith(note) for n in ev.notes)
    text = (tmp_path / "r" / "summary.txt").read_text()
    assert note in text and "level   visit spread mm" in text and " 2/2 " in text
    # the two visits of a level have the same spread: their pair's
    spread = ev.visit_spread
    assert spread[1] == spread[3] and spread[2] == spread[5] and spread[0] == spread[4]
    assert np.all(spread[[1, 2]] > 5e-4)  # the visits 2 kPa and 1.5 kPa apart differ by > 0.5 mm


def test_group_levels_pools_the_visits(arm, up_down_bag, tmp_path):
    apart = read_bag_steps(up_down_bag.path, arm, options=StepOptions(**QUIET))
    pooled = read_bag_steps(up_down_bag.path, arm, options=StepOptions(group_levels=True, **QUIET))
    assert len(apart.steps) == 6 and len(pooled.steps) == 3
    assert [(s.level, s.visit, s.visits) for s in pooled.steps] == [(0, 0, 2), (1, 0, 2), (2, 0, 2)]
    assert any(n.startswith("3 levels pooled from 6 steps (2 trials each)") for n in pooled.notes)
    assert not any("kept apart" in n for n in pooled.notes)
    tags = apart.recording.tags  # nothing skipped: the captures are the recording's tags
    assert apart.captures_total == len(tags) and not apart.skipped
    for step, med in zip(pooled.steps, pooled.medians):
        visits = [k for k, s in enumerate(apart.steps) if s.level == step.level]
        assert sorted(step.used.tolist()) == sorted(i for k in visits for i in apart.steps[k].used.tolist())
        # the pooled medians are over the captures of both visits, by hand
        sightings = {}
        for c in (tags[i] for i in step.used):
            for j, tag_id in enumerate(c.ids.tolist()):
                sightings.setdefault(tag_id, []).append(c.positions[j])
        got = _positions(med)
        assert set(got) == set(sightings)
        for tag_id, pos in sightings.items():
            np.testing.assert_allclose(got[tag_id], np.median(pos, axis=0), atol=1e-12)
        # ... and the spread is the one between the two visits' own medians
        assert pooled.spreads[step.level] == pytest.approx(visit_spread([apart.medians[k] for k in visits]))
    # level A: the median pressure over both visits, 1 kPa from each visit's own
    assert pooled.steps[1].pressures[0] == pytest.approx(A + 1000.0)
    assert [apart.steps[k].pressures[0] for k in (1, 3)] == pytest.approx([A, A + 2000.0])
    got = _positions(pooled.medians[1])
    for k in (1, 3):  # the pooled tags are neither visit's medians
        own = _positions(apart.medians[k])
        assert max(np.max(np.abs(got[i] - own[i])) for i in own) > 1e-4


def test_the_evaluation_of_pooled_levels(arm, camera_bag, tmp_path):
    apart = evaluate_bag(camera_bag.path, arm, options=EvaluateOptions(plots=False, **QUIET))
    pooled = evaluate_bag(
        camera_bag.path,
        arm,
        report_dir=tmp_path / "p",
        options=EvaluateOptions(plots=False, group_levels=True, **QUIET),
    )
    assert len(pooled.steps) == 3 and [s.index for s in pooled.steps] == [0, 1, 2]
    # the camera is aligned from the visits' medians either way
    np.testing.assert_allclose(pooled.base_transform, apart.base_transform, atol=1e-12)
    assert [s.used for s in pooled.steps] == [2 * apart.steps[0].used] * 3
    np.testing.assert_allclose(pooled.visit_spread, apart.visit_spread[:3], rtol=1e-12)
    text = (tmp_path / "p" / "summary.txt").read_text()
    assert "3 levels pooled from 6 steps (2 trials each)" in text and " all 2 " in text
    with open(tmp_path / "p" / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["visit"] for r in rows] == ["0"] * 3 and [r["visits"] for r in rows] == ["2"] * 3
    assert [float(r["visit_spread_m"]) for r in rows] == pytest.approx(pooled.visit_spread.tolist())
    assert float(rows[1]["p_m1_pa"]) == pytest.approx(A + 1000.0)


def test_summary_csv_keeps_its_old_columns_first(arm, up_down_bag, tmp_path):
    ev = evaluate_bag(
        up_down_bag.path, arm, report_dir=tmp_path / "r", options=EvaluateOptions(plots=False, **QUIET)
    )
    with open(tmp_path / "r" / "summary.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == OLD_COLUMNS + NEW_COLUMNS
    body = [dict(zip(rows[0], r)) for r in rows[1:]]
    assert [(int(r["level"]), int(r["visit"]), int(r["visits"])) for r in body] == [
        (s.level, s.visit, s.visits) for s in ev.steps
    ]
    assert [float(r["visit_spread_m"]) for r in body] == pytest.approx(ev.visit_spread.tolist())
    assert [float(r["tag_rms_error_m"]) for r in body] == pytest.approx(ev.tag_rms_error.tolist())


# ---------------------------------------------------------------------------- cli


def test_cli_group_levels_flag(up_down_bag, tmp_path, capsys):
    base = [str(up_down_bag.path), "--arm", str(HELICAL), "--no-plots", "--no-progress", "-o"]
    assert cli.options(cli.build_parser().parse_args(base + ["x"])).group_levels is False
    assert cli.options(cli.build_parser().parse_args(base + ["x", "--group-levels"])).group_levels is True

    assert cli.main(base + [str(tmp_path / "apart")]) == 0
    out = capsys.readouterr().out
    assert "3 levels visited in 6 steps (2 trials each); kept apart (--group-levels to pool them)" in out
    assert cli.main(base + [str(tmp_path / "pooled"), "--group-levels"]) == 0
    out = capsys.readouterr().out
    assert "3 levels pooled from 6 steps (2 trials each)" in out and "kept apart" not in out
    summary = out.splitlines()[
        out.splitlines().index(next(x for x in out.splitlines() if x.startswith("arm  "))) + 1
    ]
    assert summary.split()[:2] == ["helical_50mm", "3"]
    with open(tmp_path / "pooled" / "summary.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 3


# ---------------------------------------------------------------------- no repeats


def test_a_bag_without_repeats_says_no_level_visited_twice(arm, tmp_path):
    opts = SweepBagOptions(levels=_levels(arm, 0.0, A, B), hold=1.0, layout_tags=True, frame_id="arm_base")
    bag = write_sweep_bag(tmp_path / "once", arm, options=opts)
    apart = evaluate_bag(
        bag.path, arm, report_dir=tmp_path / "r", options=EvaluateOptions(plots=False, **QUIET)
    )
    pooled = evaluate_bag(bag.path, arm, options=EvaluateOptions(plots=False, group_levels=True, **QUIET))
    assert "note: no level visited twice (3 steps)" in (tmp_path / "r" / "summary.txt").read_text()
    for ev in (apart, pooled):
        assert len(ev.steps) == 3 and not ev.repeated_levels
        assert not any("trial" in n or "pooled" in n or "kept apart" in n for n in ev.notes)
        assert np.all(np.isnan(ev.visit_spread)) and {s.visits for s in ev.steps} == {1}
    assert [s.visit for s in apart.steps] == [1, 1, 1] and [s.visit for s in pooled.steps] == [0, 0, 0]
    np.testing.assert_allclose(pooled.tip_error, apart.tip_error, atol=1e-12)
    assert "spread mm" not in (tmp_path / "r" / "summary.txt").read_text()


def test_the_rest_level_of_a_one_at_a_time_sweep_without_tags(arm, tmp_path):
    # each muscle's sweep starts at rest: the rest level is visited once per muscle
    bag = write_sweep_bag(
        tmp_path / "sweep", arm, options=SweepBagOptions(steps=3, hold=0.5, include_tags=False)
    )
    apart = evaluate_bag(bag.path, arm, options=EvaluateOptions(plots=False, **QUIET))
    pooled = evaluate_bag(bag.path, arm, options=EvaluateOptions(plots=False, group_levels=True, **QUIET))
    assert len(apart.steps) == 12 and len(pooled.steps) == 10
    assert (
        "10 levels visited in 12 steps (1 level in 3 trials, 9 levels in 1 trial); "
        "kept apart (--group-levels to pool them)"
    ) in apart.notes  # no tags: no spread to say
    assert "10 levels pooled from 12 steps (1 level in 3 trials, 9 levels in 1 trial)" in pooled.notes
    rest = [s for s in apart.steps if s.inflated == "none"]
    assert [s.visit for s in rest] == [1, 2, 3] and pooled.steps[0].used == sum(s.used for s in rest)
    assert np.all(np.isnan(apart.visit_spread))
