"""A simulated rig as hard as a real one: the rig errors of the synthetic sweep bags
(cctm_model.bag.synthetic) and of camera_sim's truth (cctm_sim_driver.truth), all off by
default: mounting errors of the base tag, the tags and the actuators, trials up and down
with hysteresis, tags occluded for whole steps, bursts of outliers at one wrong place."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.bag import BagReader
from cctm_model.bag.synthetic import DEFAULT_EXTRINSIC, SweepBagOptions, build_parser, main, write_sweep_bag
from cctm_model.config import spec_with_geometry
from cctm_model.kinematics import PlayOperator
from cctm_model.lie.se3 import quaternion_to_matrix, se3_inverse, so3_log
from cctm_model.statics.loaded import interpolate_poses
from cctm_model.topics import CAMERA_TAGS, resolve_name

TAGS = resolve_name(CAMERA_TAGS, "/")
HOLD, RATE = 0.5, 10.0  # [s], [Hz]: 5 captures per step


def captures(path):
    """[(t [ns], {tag id: (4, 4) pose})] of the bag's camera/tags, in time order."""
    out = []
    with BagReader(path) as r:
        for m, msg in r.decoded([TAGS]):
            poses = {}
            for i, p in zip(msg.tag_ids.tolist(), msg.poses):
                g = np.eye(4)
                q = [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
                g[:3, :3] = quaternion_to_matrix(q)
                g[:3, 3] = [p.position.x, p.position.y, p.position.z]
                poses[i] = g
            out.append((m.timestamp, poses))
    return sorted(out, key=lambda c: c[0])


def step_of(bag, t_ns) -> int:
    return min(int((t_ns - bag.start_time) * 1e-9 // HOLD), len(bag.levels) - 1)


def rig(**kw) -> SweepBagOptions:
    return SweepBagOptions(**({"steps": 2, "hold": HOLD, "tag_rate": RATE, "layout_tags": True} | kw))


# ------------------------------------------------------------------- everything off: as before


def digest(path) -> str:
    h = hashlib.sha256()
    with BagReader(path) as r:
        for m in r.messages_in_order(set(r.topics)):
            h.update(m.topic.encode())
            h.update(str(m.timestamp).encode())
            h.update(bytes(m.data))
    return h.hexdigest()


# Digests of the messages these bags had before the rig errors existed (written by the code of
# commit 2475cec): with every new option off, not one byte may change. Re-recorded for issue 20,
# whose numerics changed them: matrix_to_quaternion as one linear map rounds some last bits
# otherwise (with the old function the backbone and two_section bags gave 2475cec's digests
# exactly, checked), and the loaded bag's shape is the fourth-order solver's.
BEFORE = {
    "backbone": (315, "a5a7ad0baa9819e10b635abe26e2728676953abc8b2500840248b6a79bdafa85"),
    "layout": (342, "1efe9b3c4c1a4e6d1e22cd757f205eb45785bdf3d5a611535d48b51d02d738ef"),
    "loaded": (168, "0aec68ab30e4e9d0a8b252d865beb27e09bc14313955b264afceb860405a0149"),
    "two_section": (624, "9458434272e27d47887314c036ecfb77c76f5e6f32ca74c4952348c37e4e534b"),
}


@pytest.mark.parametrize("case", sorted(BEFORE))
def test_with_every_rig_error_off_the_bag_is_byte_for_byte_the_one_before(case, tmp_path, arm_for):
    helical = arm_for("helical_50mm")
    arm, truth, o = {
        "backbone": (helical, None, SweepBagOptions(steps=2, hold=0.5, position_noise=0.002, seed=3)),
        "layout": (
            helical,
            helical.with_stiffness(bending=1.4e-4),
            SweepBagOptions(
                steps=2,
                hold=0.5,
                layout_tags=True,
                position_noise=0.003,
                orientation_noise=0.01,
                dropout=0.2,
                outlier_rate=0.1,
                ramp=0.1,
                setpoints=True,
                seed=5,
            ),
        ),
        "loaded": (
            helical,
            None,
            SweepBagOptions(
                steps=1,
                hold=0.4,
                layout_tags=True,
                position_noise=0.001,
                truth_gravity=(9.81, 0, 0),
                time_constant=0.05,
                seed=7,
            ),
        ),
        "two_section": (
            arm_for("two_section_spatial"),
            None,
            SweepBagOptions(steps=1, hold=0.4, layout_tags=True, dropout=0.1, seed=2),
        ),
    }[case]
    bag = write_sweep_bag(tmp_path / case, arm, truth, o)
    assert (bag.message_count, digest(bag.path)) == BEFORE[case]
    assert bag.truth_arm is (truth or arm)  # no geometry error: the truth itself
    np.testing.assert_array_equal(bag.trial_of_step, np.zeros(len(bag.levels), dtype=int))
    assert bag.bursts == ()
    if o.layout_tags:
        assert not bag.occluded.any()
        np.testing.assert_array_equal(bag.extrinsic, DEFAULT_EXTRINSIC)
    else:
        assert bag.occluded is None
        np.testing.assert_array_equal(bag.extrinsic, np.eye(4))


# ------------------------------------------------------------------- the rig's geometry


def test_base_mount_error_moves_only_the_base_tag_by_the_correction(tmp_path, helical_arm):
    # dropout on: the same tags are missed in both bags (the geometry draws from its own stream)
    plain = write_sweep_bag(tmp_path / "plain", helical_arm, options=rig(dropout=0.2, seed=4))
    error = np.array([0.25, 0.0, 0.0, 0.003, -0.002, 0.004])
    moved = write_sweep_bag(
        tmp_path / "moved", helical_arm, options=rig(dropout=0.2, seed=4, base_mount_error=error)
    )
    C = np.eye(4)
    C[:3, :3] = quaternion_to_matrix([np.sin(0.125), 0.0, 0.0, np.cos(0.125)])  # 0.25 rad about x
    C[:3, 3] = error[3:]
    T = DEFAULT_EXTRINSIC  # camera -> base: the base frame's C is inv(T) C T in the camera frame
    base = helical_arm.tags.base
    a, b = captures(plain.path), captures(moved.path)
    assert [t for t, _ in a] == [t for t, _ in b] and len(a) == 9 * 5
    n_base = 0
    for (_, pa), (_, pb) in zip(a, b):
        assert pa.keys() == pb.keys()
        for i in pa:
            if i == base:
                n_base += 1
                np.testing.assert_allclose(pb[i], se3_inverse(T) @ C @ T @ pa[i], atol=1e-12)
                assert np.linalg.norm(pb[i][:3, 3] - pa[i][:3, 3]) > 0.004
            else:
                np.testing.assert_allclose(pb[i], pa[i], atol=1e-14)
    assert n_base > 20
    # the truth told: its base tag (at s = 0, on the base) moved by C in the base frame
    k = helical_arm.tags.ids.index(base)
    np.testing.assert_allclose(moved.truth_arm.tag_mounts[k], C @ helical_arm.tag_mounts[k], atol=1e-12)
    np.testing.assert_array_equal(moved.truth_arm.tag_mounts[k + 1 :], helical_arm.tag_mounts[k + 1 :])


def test_tag_and_actuator_errors_are_random_of_their_size_and_place_the_tags(tmp_path, helical_arm):
    o = rig(tag_mount_error=0.035, tag_offset_error=0.001, actuator_angle_error=0.035, seed=11)
    bag = write_sweep_bag(tmp_path / "bag", helical_arm, options=o)
    truth = bag.truth_arm
    # the actuators turned about the arm axis (x) only, by angles of about 2 degrees
    rel = truth.actuator_transforms @ se3_inverse(helical_arm.actuator_transforms)
    angles = np.array([so3_log(r[:3, :3]) for r in rel])
    np.testing.assert_allclose(angles[:, 1:], 0.0, atol=1e-12)
    assert 0.003 < np.abs(angles[:, 0]).max() < 0.15 and len(set(np.round(angles[:, 0], 9))) == 3
    # each tag's mount (in its actuator frame) off by a rotation of degrees and a millimetre or so
    nominal, real = helical_arm.spec.tags.markers, truth.spec.tags.markers
    rot = np.array(
        [np.linalg.norm(so3_log(n.offset[:3, :3].T @ m.offset[:3, :3])) for n, m in zip(nominal, real)]
    )
    shift = np.array([np.linalg.norm(n.offset[:3, 3] - m.offset[:3, 3]) for n, m in zip(nominal, real)])
    # the base tag's own mount error is base_mount_error alone: glued as drawn here
    base = helical_arm.tags.index(helical_arm.tags.base)
    assert rot[base] == 0.0 and shift[base] == 0.0
    rot, shift = np.delete(rot, base), np.delete(shift, base)
    assert 0.02 < np.sqrt(np.mean(rot**2)) < 0.15, rot  # sigma sqrt(3) = 0.061 rad
    assert 0.0005 < np.sqrt(np.mean(shift**2)) < 0.01, (
        shift
    )  # |v| ~ sqrt(3) mm and the turn of the 45 mm offset
    # the tags measured are where this truth puts them (no noise): camera frame of the true extrinsic
    first = captures(bag.path)[0][1]
    ids = list(first)
    expected = se3_inverse(bag.extrinsic) @ truth.tag_poses(truth.equilibrium_twist(bag.levels[0]), ids)
    np.testing.assert_allclose(np.stack([first[i] for i in ids]), expected, atol=1e-12)
    nominal_poses = se3_inverse(bag.extrinsic) @ helical_arm.tag_poses(
        helical_arm.equilibrium_twist(bag.levels[0]), ids
    )
    assert np.abs(expected[:, :3, 3] - nominal_poses[:, :3, 3]).max() > 0.001
    # seeded: the same seed the same rig, another seed another
    again = write_sweep_bag(tmp_path / "again", helical_arm, options=o)
    other = write_sweep_bag(tmp_path / "other", helical_arm, options=dataclasses.replace(o, seed=12))
    np.testing.assert_array_equal(again.truth_arm.tag_mounts, truth.tag_mounts)
    assert np.abs(other.truth_arm.tag_mounts - truth.tag_mounts).max() > 1e-4
    # the errors are spec_with_geometry's: one sigma alone leaves the other part nominal
    only_angles = write_sweep_bag(
        tmp_path / "angles", helical_arm, options=rig(actuator_angle_error=0.035, seed=11)
    )
    np.testing.assert_array_equal(only_angles.truth_arm.actuator_transforms, truth.actuator_transforms)
    for n, m in zip(nominal, only_angles.truth_arm.spec.tags.markers):
        np.testing.assert_array_equal(n.offset, m.offset)


def test_a_truth_with_errors_is_spec_with_geometry_of_the_truth_given(tmp_path, helical_arm):
    stiff = helical_arm.with_stiffness(bending=1.4e-4)
    bag = write_sweep_bag(
        tmp_path / "b", helical_arm, stiff, options=rig(base_mount_error=[0.1, 0, 0, 0, 0, 0])
    )
    expected = ArmModel(spec_with_geometry(stiff.spec, base_mount=[0.1, 0, 0, 0, 0, 0]))
    np.testing.assert_array_equal(bag.truth_arm.tag_mounts, expected.tag_mounts)
    np.testing.assert_array_equal(bag.truth_arm.twist_map, stiff.twist_map)  # the stiffer truth kept


# ------------------------------------------------------------------- trials and hysteresis


def test_trials_alternate_up_and_down(tmp_path, helical_arm):
    bag = write_sweep_bag(tmp_path / "b", helical_arm, options=rig(trials=3))
    S = 3 * 3  # 3 muscles, 2 steps each: 3 levels per muscle
    up = bag.levels[:S]
    np.testing.assert_array_equal(bag.levels, np.concatenate([up, up[::-1], up]))
    np.testing.assert_array_equal(bag.trial_of_step, np.repeat([0, 1, 2], S))
    assert len(captures(bag.path)) == 3 * S * 5


def lengths_through_play(arm, levels, h):
    """The free lengths (S, n) after each step of levels, by hand: y <- clip(y, l - h/2, l + h/2)."""
    out, y = [], None
    for p in levels:
        x = arm.free_lengths(p)
        y = x.copy() if y is None else np.minimum(np.maximum(y, x - h / 2), x + h / 2)
        out.append(y)
    return np.array(out)


@pytest.mark.parametrize("h", [0.004, 0.0])
def test_hysteresis_gives_the_same_level_another_shape_up_and_down(h, tmp_path, helical_arm):
    bag = write_sweep_bag(tmp_path / "b", helical_arm, options=rig(trials=2, hysteresis=h))
    S = len(bag.levels) // 2
    by_step: dict = {}
    for t, poses in captures(bag.path):
        by_step.setdefault(step_of(bag, t), []).append(poses)
    expected_lengths = lengths_through_play(helical_arm, bag.levels, h)
    tip = 9  # on m3 at s = 0.855
    for k in range(S):
        back = 2 * S - 1 - k  # the same level in the down trial
        np.testing.assert_array_equal(bag.levels[k], bag.levels[back])
        for step in (k, back):
            g = (
                se3_inverse(bag.extrinsic)
                @ helical_arm.tag_poses(helical_arm.twist_from_lengths(expected_lengths[step]), [tip])[0]
            )
            for poses in by_step[step]:
                np.testing.assert_allclose(poses[tip], g, atol=1e-12)
        moved = np.linalg.norm(by_step[k][0][tip][:3, 3] - by_step[back][0][tip][:3, 3])
        if h == 0:
            assert moved < 1e-12
    if h > 0:
        # m2 half way up (step 4 of the up trial) and half way down (its twin in the down trial):
        # the lengths differ by h for m2, and the tip tag moves by millimetres
        k = 4
        np.testing.assert_allclose(bag.levels[k], [0.0, helical_arm.pressure_limits[1] / 2, 0.0])
        diff = expected_lengths[2 * S - 1 - k] - expected_lengths[k]
        np.testing.assert_allclose(diff[1], -h, atol=1e-15)
        moved = np.linalg.norm(by_step[k][0][tip][:3, 3] - by_step[2 * S - 1 - k][0][tip][:3, 3])
        assert moved > 0.002, moved


def test_hysteresis_on_the_loaded_truth_and_without_layout_tags(tmp_path, helical_arm):
    o = SweepBagOptions(steps=1, hold=0.3, trials=2, hysteresis=0.004, truth_gravity=(9.81, 0, 0))
    bag = write_sweep_bag(tmp_path / "b", helical_arm, options=o)
    by_step: dict = {}
    for t, poses in captures(bag.path):
        by_step.setdefault(min(int((t - bag.start_time) * 1e-9 // 0.3), len(bag.levels) - 1), []).append(
            poses
        )
    lengths = lengths_through_play(helical_arm, bag.levels, 0.004)
    sol = helical_arm.solve_loaded(lengths=lengths[0], gravity=(9.81, 0, 0), num=50)
    np.testing.assert_allclose(by_step[0][0][3], interpolate_poses(sol.poses, [1.0])[0], atol=1e-12)
    # the first step and its twin, the last (every muscle back at rest, shorter by h/2)
    assert np.linalg.norm(by_step[0][0][3][:3, 3] - by_step[len(bag.levels) - 1][0][3][:3, 3]) > 0.001


@pytest.mark.parametrize("h", [0.004, 0.0])
def test_hysteresis_on_a_multi_section_arm(h, tmp_path, two_section_arm):
    bag = write_sweep_bag(tmp_path / "b", two_section_arm, options=rig(steps=1, trials=2, hysteresis=h))
    S = len(bag.levels)
    first, last = {}, {}
    for t, poses in captures(bag.path):
        (first if step_of(bag, t) == 0 else last if step_of(bag, t) == S - 1 else {}).update(poses)
    np.testing.assert_array_equal(bag.levels[0], bag.levels[-1])  # rest, before and after the sweeps
    tip = max(first, key=lambda i: np.linalg.norm(first[i][:3, 3] - first[min(first)][:3, 3]))
    moved = max(np.linalg.norm(first[i][:3, 3] - last[i][:3, 3]) for i in first)
    if h:
        lengths = lengths_through_play(two_section_arm, bag.levels, h)
        np.testing.assert_allclose(lengths[-1] - lengths[0], -h / 2, atol=1e-15)  # every muscle came down
        g = se3_inverse(bag.extrinsic) @ two_section_arm.tag_poses(
            two_section_arm.section_twists_from_lengths(lengths[-1]), [tip]
        )
        np.testing.assert_allclose(last[tip], g[0], atol=1e-12)
        assert moved > 0.002, moved
    else:
        assert moved < 1e-12


# ------------------------------------------------------------------- occlusion and outlier bursts


def test_occlusion_hides_a_tag_for_every_capture_of_a_step(tmp_path, helical_arm):
    bag = write_sweep_bag(tmp_path / "b", helical_arm, options=rig(occlusion=0.3, trials=2, seed=2))
    ids = helical_arm.tags.ids
    assert bag.occluded.shape == (len(bag.levels), len(ids))
    assert 0.15 < bag.occluded.mean() < 0.45  # 144 draws of p = 0.3
    seen = np.zeros_like(bag.occluded, dtype=int)
    n = np.zeros(len(bag.levels), dtype=int)
    for t, poses in captures(bag.path):
        k = step_of(bag, t)
        n[k] += 1
        seen[k] += [i in poses for i in ids]
    np.testing.assert_array_equal(n, 5)
    # no dropout: a tag is seen in all captures of a step or, occluded, in none
    np.testing.assert_array_equal(seen, np.where(bag.occluded, 0, 5))
    # and on top of dropout: an occluded tag is never seen, the others sometimes missed
    both = write_sweep_bag(
        tmp_path / "d", helical_arm, options=rig(occlusion=0.3, trials=2, seed=2, dropout=0.3)
    )
    np.testing.assert_array_equal(both.occluded, bag.occluded)  # its own stream
    seen[:] = 0
    for t, poses in captures(both.path):
        seen[step_of(both, t)] += [i in poses for i in ids]
    assert not seen[bag.occluded].any()
    assert 0 < (seen[~bag.occluded] < 5).sum() and seen[~bag.occluded].sum() > 0


def test_a_burst_moves_one_tag_by_one_vector_in_consecutive_captures(tmp_path, helical_arm):
    o = dict(outlier_distance=0.1, seed=6, trials=2)
    plain = write_sweep_bag(tmp_path / "plain", helical_arm, options=rig(**o))
    bursty = write_sweep_bag(
        tmp_path / "bursty", helical_arm, options=rig(outlier_bursts=0.5, burst_length=3, **o)
    )
    assert 3 <= len(bursty.bursts) <= 15, bursty.bursts  # 18 steps, p = 0.5
    a, b = captures(plain.path), captures(bursty.path)
    times = [t for t, _ in a]
    assert times == [t for t, _ in b]
    moved = {}  # t -> (tag id, displacement)
    for (t, pa), (_, pb) in zip(a, b):
        assert pa.keys() == pb.keys()
        for i in pa:
            d = pb[i][:3, 3] - pa[i][:3, 3]
            np.testing.assert_array_equal(pb[i][:3, :3], pa[i][:3, :3])
            if np.linalg.norm(d) > 0:
                assert t not in moved  # one tag per capture
                moved[t] = (i, d)
    assert len(moved) == 3 * len(bursty.bursts)
    for burst in bursty.bursts:
        assert len(burst.stamps) == 3
        k = times.index(burst.stamps[0])
        assert list(burst.stamps) == times[k : k + 3]  # consecutive captures
        assert {step_of(bursty, t) for t in burst.stamps} == {burst.step}
        np.testing.assert_allclose(np.linalg.norm(burst.displacement), 0.1, rtol=1e-12)
        for t in burst.stamps:
            i, d = moved[t]
            assert i == burst.tag_id
            np.testing.assert_allclose(d, burst.displacement, atol=1e-12)  # the same vector each time
    assert len({b.tag_id for b in bursty.bursts}) > 1 and len(
        {tuple(b.displacement) for b in bursty.bursts}
    ) == len(bursty.bursts)


def test_a_burst_longer_than_its_step_covers_the_step(tmp_path, helical_arm):
    bag = write_sweep_bag(
        tmp_path / "b", helical_arm, options=rig(outlier_bursts=0.9, burst_length=50, seed=1)
    )
    assert bag.bursts
    for burst in bag.bursts:
        assert len(burst.stamps) == 5


# ------------------------------------------------------------------- refusals and the command line


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"occlusion": 1.0}, "occlusion must be a probability"),
        ({"occlusion": -0.1}, "occlusion must be a probability"),
        ({"outlier_bursts": 1.5}, "outlier_bursts must be a probability"),
        ({"tag_mount_error": -0.01}, "tag_mount_error must be a finite value >= 0 rad"),
        ({"tag_offset_error": float("nan")}, "tag_offset_error must be a finite value >= 0 m"),
        ({"actuator_angle_error": float("inf")}, "actuator_angle_error must be a finite value >= 0 rad"),
        ({"hysteresis": -0.001}, "hysteresis must be a finite value >= 0 m"),
        ({"trials": 0}, "trials must be an integer >= 1"),
        ({"trials": 1.5}, "trials must be an integer >= 1"),
        ({"burst_length": 0}, "burst_length must be an integer >= 1"),
        ({"base_mount_error": [0.1, 0.0, 0.0]}, "base_mount_error must be None or 6 finite numbers"),
        ({"base_mount_error": [0.1, 0, 0, 0, 0, float("nan")]}, "base_mount_error must be None or 6"),
    ],
)
def test_bad_rig_errors_are_refused(kw, words):
    with pytest.raises(ValueError, match=words):
        rig(**kw)


@pytest.mark.parametrize(
    "kw",
    [{"occlusion": 0.1}, {"outlier_bursts": 0.1}, {"tag_mount_error": 0.01}, {"base_mount_error": [0] * 6}],
)
def test_the_tag_errors_need_layout_tags(kw):
    with pytest.raises(ValueError, match=f"{next(iter(kw))} apply to layout_tags only"):
        SweepBagOptions(**kw)
    SweepBagOptions(actuator_angle_error=0.01, trials=2, hysteresis=0.002)  # these do not


def test_geometry_errors_on_a_multi_section_arm_are_refused(tmp_path, two_section_arm):
    with pytest.raises(ValueError, match="single-section arms only"):
        write_sweep_bag(tmp_path / "b", two_section_arm, options=rig(tag_mount_error=0.01))


def test_the_play_operator_lives_in_the_core_and_the_simulator_gives_the_same():
    from cctm_sim_driver import truth

    assert truth.PlayOperator is PlayOperator
    with pytest.raises(ValueError, match="hysteresis width"):
        PlayOperator(-0.001, 3)


def test_the_command_line_takes_the_rig_errors(tmp_path, helical_arm):
    args = build_parser().parse_args(
        ["arm.yaml", "-o", "x", "--layout-tags", "--base-mount-error", "0.25", "0", "0", "0.003", "0", "0"]
        + ["--tag-mount-error", "0.035", "--tag-offset-error", "0.001", "--actuator-angle-error", "0.03"]
        + ["--trials", "2", "--hysteresis", "0.004", "--occlusion", "0.03", "--outlier-bursts", "0.05"]
        + ["--burst-length", "4"]
    )
    assert args.base_mount_error == [0.25, 0, 0, 0.003, 0, 0] and args.burst_length == 4
    assert (args.tag_mount_error, args.tag_offset_error, args.actuator_angle_error) == (0.035, 0.001, 0.03)
    assert (args.trials, args.hysteresis, args.occlusion, args.outlier_bursts) == (2, 0.004, 0.03, 0.05)
    out = tmp_path / "cli"
    argv = [str(ARMS / "helical_50mm.yaml"), "-o", str(out), "--steps", "1", "--hold", "0.2", "--layout-tags"]
    assert main(argv + ["--trials", "2", "--base-mount-error", "0.25", "0", "0", "0", "0", "0"]) == 0
    assert len(captures(out)) == 2 * 2 * 3 * 2
    # without --layout-tags the rig's flags are ignored, as the others are
    assert main(argv[:-1] + ["-o", str(tmp_path / "plain"), "--occlusion", "0.1", "--trials", "2"]) == 0


# ------------------------------------------------------------------- camera_sim's truth (no ROS)


def test_truth_model_rig_errors_are_the_geometry_of_its_seed(helical_arm):
    from cctm_sim_driver.truth import TruthModel, arm_with_rig_errors, capture_tags

    off = dict(base_mount_error=[0.25, 0, 0, 0.003, -0.002, 0.002], tag_mount_error=0.035)
    off |= dict(tag_offset_error=0.001, actuator_angle_error=0.035)
    truth = TruthModel(helical_arm, bending=1.4e-4, geometry_seed=[5, 1], **off)
    assert truth.rig_errors and not truth.is_nominal
    assert truth.arm.spec.muscle.stiffness.bending == 1.4e-4  # the stiffer truth, mis-mounted
    same = TruthModel(helical_arm, bending=1.4e-4, geometry_seed=[5, 1], **off)
    np.testing.assert_array_equal(same.arm.tag_mounts, truth.arm.tag_mounts)  # one seed, one rig
    np.testing.assert_array_equal(same.arm.twist_map, truth.arm.twist_map)
    other = TruthModel(helical_arm, geometry_seed=[6, 1], **off)
    assert np.abs(other.arm.tag_mounts - truth.arm.tag_mounts).max() > 1e-4
    # the convention of the synthetic bags: the same draws give the same rig
    stiff = helical_arm.with_stiffness(bending=1.4e-4)
    by_hand = arm_with_rig_errors(stiff, np.random.default_rng([5, 1]), **off)
    np.testing.assert_array_equal(by_hand.tag_mounts, truth.arm.tag_mounts)
    # the base tag moved by C in the base frame, seen so by the camera
    C = np.eye(4)
    C[:3, :3] = quaternion_to_matrix([np.sin(0.125), 0.0, 0.0, np.cos(0.125)])
    C[:3, 3] = [0.003, -0.002, 0.002]
    only_base = TruthModel(helical_arm, base_mount_error=off["base_mount_error"])
    pose = np.eye(4)
    pose[:3, 3] = [0.2, 0.0, 0.6]
    shape = only_base.shape(only_base.lengths([0.0, 0.0, 0.0]))
    moved = capture_tags(only_base.arm, shape, pose, np.random.default_rng(0))
    plain = capture_tags(helical_arm, shape, pose, np.random.default_rng(0))
    k = list(moved.ids).index(helical_arm.tags.base)
    np.testing.assert_allclose(moved.poses[k], se3_inverse(pose) @ C @ pose @ plain.poses[k], atol=1e-12)
    np.testing.assert_allclose(np.delete(moved.poses, k, 0), np.delete(plain.poses, k, 0), atol=1e-14)
    # off: the nominal model itself; zeros for the base mount are off too
    assert TruthModel(helical_arm, base_mount_error=[0.0] * 6).arm is helical_arm
    assert TruthModel(helical_arm, base_mount_error=[0.0] * 6).is_nominal


def test_truth_rig_errors_refused(helical_arm, two_section_arm):
    from cctm_sim_driver.truth import TruthModel

    with pytest.raises(ValueError, match="single-section arms only"):
        TruthModel(two_section_arm, tag_mount_error=0.01)
    with pytest.raises(ValueError, match="base mount error must be 6 finite numbers"):
        TruthModel(helical_arm, base_mount_error=[0.1, 0.0])
    with pytest.raises(ValueError, match="actuator angle error must be finite and >= 0"):
        TruthModel(helical_arm, actuator_angle_error=-0.1)
    assert TruthModel(two_section_arm).is_nominal  # none asked: fine on any arm


def capture_of(ids):
    k = len(ids)
    poses = np.tile(np.eye(4), (k, 1, 1))
    poses[:, :3, 3] = np.arange(3 * k).reshape(k, 3)
    from cctm_sim_driver.truth import TagCapture

    return TagCapture(np.array(ids), poses, poses.copy(), np.zeros(k, dtype=bool))


def test_tag_faults_occlusions_last_and_take_their_fraction_of_the_time():
    from cctm_sim_driver.truth import TagFaults

    ids = [6, 7, 8, 9, 30, 31, 32, 33]
    faults = TagFaults(ids, np.random.default_rng(3))
    dt, q, duration = 1 / 30, 0.1, 2.0
    hidden = []
    for j in range(30 * 600):  # 10 min at 30 Hz
        faults.update(j * dt, occlusion_probability=q, occlusion_duration=duration)
        c = faults.apply(capture_of(ids))
        hidden.append([i not in c.ids for i in ids])
        assert set(c.ids.tolist()) == set(ids) - faults.hidden
    hidden = np.array(hidden)
    assert 0.06 < hidden.mean() < 0.14, hidden.mean()  # the fraction of the time
    # stretches of about the duration, not single captures
    lengths = []
    for col in hidden.T:
        edges = np.flatnonzero(np.diff(np.r_[0, col.astype(int), 0]))
        lengths += list((edges[1::2] - edges[::2]) * dt)
    assert 1.3 < np.mean(lengths) < 2.8, np.mean(lengths)
    # (an occlusion shorter than a frame, or one that ends and starts again at a capture, is not seen)
    assert len(lengths) <= faults.occlusions_started <= 1.05 * len(lengths)
    # off: nothing hidden, the capture itself, and no draws
    quiet = TagFaults(ids, np.random.default_rng(3))
    state = quiet.rng.bit_generator.state
    for j in range(100):
        quiet.update(j * dt)
        c0 = capture_of(ids)
        assert quiet.apply(c0) is c0
    assert quiet.rng.bit_generator.state == state
    faults.update(1e4, occlusion_probability=0.0, occlusion_duration=duration)  # turned off: all back
    assert not faults.hidden
    # turned on later (a runtime parameter change): it starts in its stationary state too
    for j in range(100):
        quiet.update(100 + j * dt, occlusion_probability=0.5, occlusion_duration=100.0)
        if j == 0:
            first = quiet.hidden
        assert quiet.hidden == first  # 100 s stretches: the same tags hidden over 3 s
    assert 0 < len(first) < len(ids)


def test_tag_faults_a_burst_is_one_tag_one_vector_for_its_duration():
    from cctm_sim_driver.truth import TagFaults

    ids = [6, 7, 8, 9]
    faults = TagFaults(ids, np.random.default_rng(8))
    dt, seen = 0.1, []
    for j in range(3000):
        faults.update(j * dt, burst_probability=0.02, burst_duration=0.5, distance=0.1)
        plain = capture_of(ids)
        c = faults.apply(plain)
        np.testing.assert_array_equal(c.ids, ids)
        d = c.poses[:, :3, 3] - plain.poses[:, :3, 3]
        moved = np.linalg.norm(d, axis=1) > 0
        np.testing.assert_array_equal(c.outliers, moved)
        np.testing.assert_allclose(np.linalg.norm(d[moved], axis=1), 0.1, rtol=1e-12)
        seen.append({i: tuple(v) for i, v, m in zip(ids, d, moved) if m})
    assert 30 < faults.bursts_started < 90, faults.bursts_started  # 3000 captures at 0.02
    # a burst: the same tag, the same vector, in 5 consecutive captures (0.5 s at 10 Hz)
    runs = {}
    for j, now in enumerate(seen):
        for i, v in now.items():
            if j == 0 or seen[j - 1].get(i) != v:
                runs[(j, i)] = [v]
            else:
                start = max(k for k in runs if k[1] == i and k[0] <= j)
                runs[start].append(v)
    sizes = [len(r) for r in runs.values()]
    assert len(runs) == faults.bursts_started and set(sizes) <= {4, 5, 6} and np.median(sizes) == 5, sizes
    with pytest.raises(ValueError, match="burst_probability must be in"):
        faults.update(1.0, burst_probability=1.5)


def test_both_simulators_build_the_same_rig_from_the_same_draws(tmp_path, helical_arm):
    from cctm_sim_driver.truth import arm_with_rig_errors

    errors = dict(base_mount_error=[0.25, 0, 0, 0.003, -0.002, 0.002], tag_mount_error=0.035)
    errors |= dict(tag_offset_error=0.001, actuator_angle_error=0.035)
    bag = write_sweep_bag(tmp_path / "b", helical_arm, options=rig(seed=9, **errors))
    camera = arm_with_rig_errors(helical_arm, np.random.default_rng([9, 1]), **errors)
    np.testing.assert_array_equal(bag.truth_arm.tag_mounts, camera.tag_mounts)
    np.testing.assert_array_equal(bag.truth_arm.actuator_transforms, camera.actuator_transforms)
