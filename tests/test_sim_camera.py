"""camera_sim: the truth model and tag sampling (truth.py) against the core model and noise
statistics, and the node against its contract (rate, ids, exact zero-noise poses, clipping,
truth parameters, waiting for pressures)."""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import pytest
from helpers import ARM_FILES, ARMS
from ros_harness import ros, wait_until  # noqa: F401

from cctm_model import ArmModel, RankDeficiencyWarning
from cctm_model.lie import so3_log
from cctm_sim_driver.truth import DEFAULT_TAG_ARC_POSITIONS, TruthModel, sample_tags

HELICAL = ARMS / "helical_50mm.yaml"


def load(path) -> ArmModel:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficiencyWarning)  # planar arms: by design
        return ArmModel.from_yaml(path)


def random_pressures(arm, rng, n=50):
    lo, hi = arm.pressure_limits
    return rng.uniform(lo, hi, size=(n, arm.n_actuators))


# ------------------------------------------------------------------------------- unit tests


@pytest.mark.parametrize("path", ARM_FILES, ids=lambda p: p.stem)
def test_default_truth_is_exactly_the_nominal_model(path):
    arm = load(path)
    truth = TruthModel(arm)
    assert truth.arm is arm and truth.is_nominal
    p = random_pressures(arm, np.random.default_rng(1))
    np.testing.assert_array_equal(truth.twist(p), arm.equilibrium_twist(p))
    np.testing.assert_array_equal(truth.twist(p[0]), arm.equilibrium_twist(p[0]))
    # Giving the nominal values explicitly is the same as giving none.
    st = arm.spec.muscle.stiffness
    assert TruthModel(arm, bending=st.bending, torsion=st.torsion, length_scatter=[0.0] * arm.n_actuators).is_nominal


def test_length_scatter_scales_each_muscle_free_length():
    arm = load(HELICAL)
    p = random_pressures(arm, np.random.default_rng(2))
    scatter = np.array([0.03, -0.02, 0.0])
    truth = TruthModel(arm, length_scatter=scatter)
    assert not truth.is_nominal
    np.testing.assert_allclose(truth.free_lengths(p), arm.free_lengths(p) * (1 + scatter), rtol=1e-15)
    np.testing.assert_allclose(truth.twist(p), arm.twist_from_lengths(arm.free_lengths(p) * (1 + scatter)), rtol=1e-12, atol=1e-15)
    assert np.max(np.abs(truth.twist(p) - arm.equilibrium_twist(p))) > 1e-3
    # The model is linear in the lengths: a uniform scatter scales the whole twist.
    uniform = TruthModel(arm, length_scatter=[0.05] * 3)
    np.testing.assert_allclose(uniform.twist(p), 1.05 * arm.equilibrium_twist(p), rtol=1e-12, atol=1e-14)


def test_truth_bending_stiffness_follows_the_planar_closed_form():
    arm = load(ARMS / "planar_50mm.yaml")
    d = abs(arm.actuator_transforms[0, 1, 3])
    nominal_kb = arm.spec.muscle.stiffness.bending
    p = random_pressures(arm, np.random.default_rng(3))
    for kb in (0.5 * nominal_kb, 2 * nominal_kb, 1.5e-4):
        xi = TruthModel(arm, bending=kb).twist(p)
        l1, l2 = arm.free_lengths(p).T
        np.testing.assert_allclose(xi[:, 0], (l1 + l2) / 2, rtol=1e-12)
        np.testing.assert_allclose(xi[:, 5], d * (l2 - l1) / (2 * kb + 2 * d * d), rtol=1e-9, atol=1e-14)
    # Stiffer in bending: the same pressures bend the arm less.
    stiff, nominal = TruthModel(arm, bending=2 * nominal_kb).twist(p), arm.equilibrium_twist(p)
    assert np.all(np.abs(stiff[:, 5]) <= np.abs(nominal[:, 5]) + 1e-15)


def test_truth_torsion_stiffness_resists_the_helical_twist():
    arm = load(HELICAL)
    p = random_pressures(arm, np.random.default_rng(4))
    free = TruthModel(arm).twist(p)
    for kt in (1e-5, 1e-4, 1e-3):
        truth = TruthModel(arm, torsion=kt)
        np.testing.assert_array_equal(truth.twist(p), arm.with_stiffness(torsion=kt).equilibrium_twist(p))
        assert np.all(np.abs(truth.twist(p)[:, 3]) < np.abs(free[:, 3]))


def test_truth_model_refuses_bad_settings_and_clips():
    arm = load(HELICAL)
    for kwargs in ({"length_scatter": [0.1]}, {"length_scatter": [0.0, -1.0, 0.0]}, {"length_scatter": [0.0, math.nan, 0.0]}, {"bending": -1e-4}, {"torsion": math.inf}):
        with pytest.raises(ValueError):
            TruthModel(arm, **kwargs)
    truth = TruthModel(arm)
    lo, hi = arm.pressure_limits
    with pytest.raises(ValueError):
        truth.twist([hi + 1.0, 0.0, 0.0])
    np.testing.assert_array_equal(truth.clip_pressures([hi + 5e3, lo - 3e3, 1e5]), [hi, lo, 1e5])


def test_sample_tags_without_noise_are_the_backbone_poses():
    arm = load(HELICAL)
    for p in random_pressures(arm, np.random.default_rng(5), 10):
        xi = arm.equilibrium_twist(p)
        for s in (DEFAULT_TAG_ARC_POSITIONS, [0.0, 0.3, 1.0], [1.0]):
            measured, true = sample_tags(xi, s, np.random.default_rng(0), 0.0, 0.0)
            np.testing.assert_array_equal(measured, arm.backbone_poses(xi, s=s))
            np.testing.assert_array_equal(true, measured)
            assert measured.shape == (len(s), 4, 4)
    quiet = np.random.default_rng(9)
    before = quiet.bit_generator.state
    sample_tags(xi, [0.5], quiet, 0.0, 0.0)
    assert quiet.bit_generator.state == before  # zero noise draws nothing
    with pytest.raises(ValueError):
        sample_tags(xi, [0.5, 1.2], quiet, 0.0, 0.0)
    with pytest.raises(ValueError):
        sample_tags(xi, [0.5], quiet, -0.01, 0.0)


def test_sample_tags_noise_statistics():
    arm = load(HELICAL)
    xi = arm.equilibrium_twist([250e3, 40e3, 0.0])
    s = np.linspace(0.0, 1.0, 4000)
    sig_p, sig_r = 0.01, 0.02
    measured, true = sample_tags(xi, s, np.random.default_rng(6), sig_p, sig_r)
    np.testing.assert_array_equal(true, arm.backbone_poses(xi, s=s))
    dp = measured[:, :3, 3] - true[:, :3, 3]
    n = s.size
    assert np.all(np.abs(dp.mean(axis=0)) < 4 * sig_p / math.sqrt(n))
    np.testing.assert_allclose(dp.std(axis=0), sig_p, rtol=0.05)
    rel = np.einsum("kji,kjl->kil", true[:, :3, :3], measured[:, :3, :3])  # R_true^T R_measured
    rotvec = so3_log(rel)
    angle = np.linalg.norm(rotvec, axis=1)
    assert math.sqrt(np.mean(angle**2)) == pytest.approx(sig_r, rel=0.05)  # 1-sigma angle
    assert np.all(np.abs(rotvec.mean(axis=0)) < 4 * sig_r / math.sqrt(3 * n))
    np.testing.assert_allclose(rotvec.std(axis=0), sig_r / math.sqrt(3), rtol=0.1)  # random axis: isotropic
    # Rotations stay rotations.
    np.testing.assert_allclose(np.einsum("kji,kjl->kil", measured[:, :3, :3], measured[:, :3, :3]), np.broadcast_to(np.eye(3), (n, 3, 3)), atol=1e-12)
    # Each kind of noise alone leaves the other part exact; the same seed gives the same sample.
    only_p, _ = sample_tags(xi, s, np.random.default_rng(7), sig_p, 0.0)
    np.testing.assert_array_equal(only_p[:, :3, :3], true[:, :3, :3])
    only_r, _ = sample_tags(xi, s, np.random.default_rng(7), 0.0, sig_r)
    np.testing.assert_array_equal(only_r[:, :3, 3], true[:, :3, 3])
    again, _ = sample_tags(xi, s, np.random.default_rng(6), sig_p, sig_r)
    np.testing.assert_array_equal(again, measured)


# ------------------------------------------------------------------------ integration tests


def start_camera(procs, **params):
    return procs.start("cctm_sim_driver", "camera_sim", {"arm_config": str(HELICAL), **params})


def fluid(pressure: float):
    from sensor_msgs.msg import FluidPressure

    return FluidPressure(fluid_pressure=float(pressure))


def stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def matrices(msg) -> np.ndarray:
    from cctm_model.ros.convert import matrix_from_pose

    return np.stack([matrix_from_pose(p) for p in msg.poses])


def latest_status(diags, name):
    found = [s for msg in list(diags) for s in msg.status if s.name == name]
    return found[-1] if found else None


def wait_status(diags, level: bytes, contains: str = "", timeout: float = 10.0):
    def ok():
        s = latest_status(diags, "camera_sim: tags")
        return s is not None and s.level == level and contains in s.message and s

    return wait_until(ok, timeout, f"camera_sim diagnostics level {level!r} with {contains!r}")


class PressureFeed:
    """Publishes measured pressures (absolute) for the arm's actuators, as regulator_sim does."""

    def __init__(self, probe, names, atm=101325.0):
        from sensor_msgs.msg import FluidPressure

        self.atm = atm
        self.pubs = {a: probe.publisher(FluidPressure, f"regulators/{a}/pressure") for a in names}

    def wait_subscribed(self, timeout=15.0):
        wait_until(lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values()), timeout, "camera_sim subscribed to the pressures")

    def publish(self, gauge: dict):
        for a, p in gauge.items():
            self.pubs[a].publish(fluid(self.atm + p))

    def keep_publishing(self, gauge: dict, until, timeout: float, what: str):
        def step():
            self.publish(gauge)
            return until()

        return wait_until(step, timeout, what, interval=0.1)


def stop_cleanly(procs, proc):
    assert procs.stop(proc) == 0, procs.log_of(proc)
    assert "Traceback" not in procs.log_of(proc)


def test_tags_at_rate_with_ids_and_exact_zero_noise_poses(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    arm = load(HELICAL)
    lo, hi = arm.pressure_limits
    atm, rate, arc, ids = 100000.0, 10.0, [0.2, 0.6, 1.0], [7, 8, 9]
    proc = start_camera(procs, rate=rate, position_noise=0.0, orientation_noise=0.0, tag_arc_positions=arc, tag_ids=ids, frame_id="cam_test", atmospheric_pressure=atm)
    tags = probe.collect(TagObservations, "camera/tags")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    feed = PressureFeed(probe, arm.actuator_names, atm)
    feed.wait_subscribed()
    # m2 above the range and m3 below (sensor noise): the physical arm is at the limits.
    measured = {"m1": 150e3, "m2": hi + 20e3, "m3": lo - 3e3}
    feed.keep_publishing(measured, lambda: len(tags) >= 1, 15, "first tags")
    t0 = time.monotonic()
    feed.keep_publishing(measured, lambda: len(tags) >= 31 or time.monotonic() - t0 > 20, 25, "30 more tags")
    msgs = list(tags)
    assert len(msgs) >= 31
    expected = arm.backbone_poses(arm.equilibrium_twist([150e3, hi, lo]), s=arc)
    for msg in msgs:
        assert msg.header.frame_id == "cam_test"
        assert list(msg.tag_ids) == ids and list(msg.arc_positions) == arc
        assert list(msg.position_stddev) == [0.0] * 3 and list(msg.orientation_stddev) == [0.0] * 3
        np.testing.assert_allclose(matrices(msg), expected, rtol=0, atol=1e-9)
    stamps = np.array([stamp(m) for m in msgs[1:]])
    measured_rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert 0.6 * rate < measured_rate < 1.4 * rate, f"{measured_rate:.2f} Hz"
    assert np.all(np.diff(stamps) > 0)
    wait_status(diags, DiagnosticStatus.OK, "publishing")
    stop_cleanly(procs, proc)


def test_no_tags_and_a_warning_until_every_pressure_is_known(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    arm = load(HELICAL)
    proc = start_camera(procs, rate=30.0)
    tags = probe.collect(TagObservations, "camera/tags")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    s = wait_status(diags, DiagnosticStatus.WARN, "waiting for pressures of m1, m2, m3", timeout=20)
    assert s.hardware_id == arm.name
    feed = PressureFeed(probe, arm.actuator_names)
    feed.wait_subscribed()
    n = len(diags)
    feed.keep_publishing({"m1": 1e5}, lambda: len(diags) >= n + 2, 10, "two more diagnostics")
    s = wait_status(diags, DiagnosticStatus.WARN, "waiting for pressures of m2, m3")
    assert "m1" not in s.message
    feed.publish({"m2": math.nan - 101325.0, "m3": 2e5})  # a non-finite reading is no reading
    time.sleep(1.5)
    assert len(tags) == 0, "tags published without every pressure"
    s = wait_status(diags, DiagnosticStatus.WARN, "waiting for pressures of m2")
    assert s.message == "waiting for pressures of m2"
    feed.keep_publishing({"m1": 1e5, "m2": 0.0, "m3": 2e5}, lambda: len(tags) >= 3, 10, "tags once every pressure is known")
    wait_status(diags, DiagnosticStatus.OK, "publishing 4 tags")
    msg = tags[-1]
    assert list(msg.tag_ids) == [0, 1, 2, 3] and list(msg.arc_positions) == list(DEFAULT_TAG_ARC_POSITIONS)
    assert list(msg.position_stddev) == [0.01] * 4 and list(msg.orientation_stddev) == [0.02] * 4
    assert msg.header.frame_id == "arm_base"
    # Default noise: near the nominal backbone (10 sigma), not on it.
    expected = arm.backbone_poses(arm.equilibrium_twist([1e5, 0.0, 2e5]), s=DEFAULT_TAG_ARC_POSITIONS)
    err = np.linalg.norm(np.concatenate([matrices(m)[:, :3, 3] - expected[:, :3, 3] for m in list(tags)]), axis=1)
    assert np.all(err < 10 * 0.01 * math.sqrt(3)) and np.any(err > 1e-4)
    stop_cleanly(procs, proc)


def test_truth_parameters_and_refusals(ros):
    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    arm = load(HELICAL)
    scatter, kb = [0.02, -0.01, 0.0], 2.5e-4
    proc = start_camera(procs, rate=20.0, position_noise=0.0, orientation_noise=0.0, truth_bending_stiffness=kb, truth_length_scatter=scatter, seed=3)
    tags = probe.collect(TagObservations, "camera/tags")
    feed = PressureFeed(probe, arm.actuator_names)
    feed.wait_subscribed()
    gauge = {"m1": 220e3, "m2": 60e3, "m3": 0.0}
    p = [gauge[a] for a in arm.actuator_names]
    feed.keep_publishing(gauge, lambda: len(tags) >= 3, 15, "tags")
    s = list(DEFAULT_TAG_ARC_POSITIONS)
    truth = arm.backbone_poses(TruthModel(arm, bending=kb, length_scatter=scatter).twist(p), s=s)
    nominal = arm.backbone_poses(arm.equilibrium_twist(p), s=s)
    assert np.max(np.abs(truth - nominal)) > 1e-3  # the test can tell them apart
    np.testing.assert_allclose(matrices(tags[-1]), truth, rtol=0, atol=1e-9)

    refused = [
        ({"truth_length_scatter": [0.1]}, "3"),
        ({"truth_length_scatter": [0.0, -1.5, 0.0]}, "-1"),
        ({"truth_bending_stiffness": -0.5}, "-1"),
        ({"truth_torsion_stiffness": -1e-4}, "truth_torsion_stiffness"),
        ({"tag_ids": [1, 2]}, "4"),
        ({"tag_ids": [1, 1, 2, 3]}, "unique"),
        ({"tag_arc_positions": [0.5, 1.0]}, "read-only"),
        ({"position_noise": -0.01}, "position_noise"),
    ]
    for change, word in refused:
        result = probe.set_parameters("camera_sim", change)[0]
        assert not result.successful, f"{change} was accepted"
        assert word in result.reason, f"{change}: {result.reason!r}"

    # Back to the nominal truth at runtime, with new ids and noise.
    for change in ({"truth_bending_stiffness": -1.0}, {"truth_length_scatter": [0.0, 0.0, 0.0]}, {"tag_ids": [10, 11, 12, 13]}):
        result = probe.set_parameters("camera_sim", change)[0]
        assert result.successful, f"{change}: {result.reason}"
    n = len(tags)
    feed.keep_publishing(gauge, lambda: len(tags) >= n + 3, 10, "tags after the change")
    msg = tags[-1]
    assert list(msg.tag_ids) == [10, 11, 12, 13]
    np.testing.assert_allclose(matrices(msg), nominal, rtol=0, atol=1e-9)
    assert probe.set_parameters("camera_sim", {"position_noise": 0.01})[0].successful
    n = len(tags)
    feed.keep_publishing(gauge, lambda: len(tags) >= n + 3, 10, "noisy tags")
    msg = tags[-1]
    assert list(msg.position_stddev) == [0.01] * 4
    err = np.linalg.norm(matrices(msg)[:, :3, 3] - nominal[:, :3, 3], axis=1)
    assert np.all(err > 0) and np.all(err < 0.1)
    stop_cleanly(procs, proc)


def test_camera_bad_config_exits_2(ros):
    procs, _ = ros
    proc = start_camera(procs, tag_arc_positions=[0.5, 1.5])
    assert proc.wait(20) == 2
    log = procs.log_of(proc)
    assert "tag_arc_positions" in log and "Traceback" not in log
