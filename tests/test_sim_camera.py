"""camera_sim: the truth model and tag sampling (truth.py) against the core model, poses
built by hand (scipy expm, scipy Rotation) and noise, dropout and outlier statistics; the
loaded, hysteretic truth (exact reduction to the model, the sign of gravity, the play
operator's memory, SE(3) interpolation against scipy logm/expm and a finer solve); the
node against its contract: a tag layout seen in the camera frame (ids, empty arc positions,
exact zero-noise poses, dropout, outliers, refusals), backbone tags in the base frame for an
arm without a layout (rate, ids, clipping, waiting for pressures), truth parameters."""

from __future__ import annotations

import functools
import math
import time
import warnings

import numpy as np
import pytest
import scipy.linalg
import yaml
from helpers import ARM_FILES, ARMS, CONFIG, hat, linear_muscle, transform
from ros_harness import wait_until
from scipy.spatial.transform import Rotation

from cctm_model import ArmModel, RankDeficiencyWarning
from cctm_model.lie.se3 import pose_from_xyz_rpy as camera_transform
from cctm_model.lie.se3 import so3_log
from cctm_model.statics.loaded import MAX_LOAD_STEPS
from cctm_sim_driver.truth import (
    DEFAULT_TAG_ARC_POSITIONS,
    PlayOperator,
    TruthModel,
    capture_tags,
    interpolate_poses,
    sample_tags,
)

HELICAL = ARMS / "helical_50mm.yaml"
HELICAL_IDS = [6, 7, 8, 9, 30, 31, 32, 33]
S_RIG = [0.0, 0.2693, 0.5738, 0.855]
OFFSET_RIG = [0.0, -0.0117, 0.0425]


def load(path) -> ArmModel:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficiencyWarning)  # planar arms: by design
        return ArmModel.from_yaml(path)


def random_pressures(arm, rng, n=50):
    lo, hi = arm.pressure_limits
    return rng.uniform(lo, hi, size=(n, arm.n_actuators))


def contraction_by_hand(pressures) -> np.ndarray:
    """Free lengths l(p) [m] of config/muscle.yaml's polynomial, evaluated here (increasing
    powers of p / pressure_scale)."""
    c = yaml.safe_load((CONFIG / "muscle.yaml").read_text())["contraction"]
    x = np.asarray(pressures, dtype=float) / c["pressure_scale"]
    return sum(a * x**k for k, a in enumerate(c["coefficients"]))


def balance_by_hand(arm_file, torsion=None):
    """The paper's A = sum_i Ad(g_oi)^-T K Ad(g_oi)^-1 and D[:, i] = Ad(g_oi)^-T K e1 for a
    polar arm file, built here from its radius/angle/helix_angle and the muscle's stiffness
    (K = diag(axial, shear, shear, torsion, bending, bending)); torsion overrides the file's."""
    spec = yaml.safe_load(arm_file.read_text())
    st = yaml.safe_load((CONFIG / "muscle.yaml").read_text())["stiffness"]
    kt = st["torsion"] if torsion is None else torsion
    K = np.diag([st["axial"], st["shear"], st["shear"], kt, st["bending"], st["bending"]])
    A, D = np.zeros((6, 6)), []
    for a in spec["actuators"]:
        radial = np.array([0.0, math.cos(a["angle"]), math.sin(a["angle"])])
        R = Rotation.from_rotvec(a.get("helix_angle", 0.0) * radial).as_matrix()
        p = a["radius"] * radial
        p_hat = hat(np.r_[0.0, 0.0, 0.0, p])[:3, :3]
        ad_inv = np.zeros((6, 6))  # Ad(g)^-1 = Ad(g^-1) for twists [v, w]
        ad_inv[:3, :3], ad_inv[:3, 3:], ad_inv[3:, 3:] = R.T, -R.T @ p_hat, R.T
        A += ad_inv.T @ K @ ad_inv
        D.append(ad_inv.T @ K[:, 0])
    return A, np.array(D).T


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
    assert TruthModel(
        arm, bending=st.bending, torsion=st.torsion, length_scatter=[0.0] * arm.n_actuators
    ).is_nominal


def test_length_scatter_scales_each_muscle_free_length():
    arm = load(HELICAL)
    p = random_pressures(arm, np.random.default_rng(2))
    scatter = np.array([0.03, -0.02, 0.0])
    truth = TruthModel(arm, length_scatter=scatter)
    assert not truth.is_nominal
    lengths = contraction_by_hand(p) * (1 + scatter)
    np.testing.assert_allclose(truth.free_lengths(p), lengths, rtol=1e-12)
    # The truth twist is the paper's equilibrium of the scattered lengths: A xi = D l, with A
    # and D assembled here from the arm file.
    A, D = balance_by_hand(HELICAL)
    xi = truth.twist(p)
    np.testing.assert_allclose(xi @ A.T, lengths @ D.T, rtol=0, atol=1e-12 * np.max(np.abs(lengths @ D.T)))
    assert np.max(np.abs(xi - arm.equilibrium_twist(p))) > 1e-3
    # The model is linear in the lengths: a uniform scatter scales the whole twist.
    uniform = TruthModel(arm, length_scatter=[0.05] * 3)
    np.testing.assert_allclose(uniform.twist(p), 1.05 * arm.equilibrium_twist(p), rtol=1e-12, atol=1e-14)


def test_length_scatter_on_the_planar_arm_is_the_closed_form_of_the_longer_muscles():
    """A muscle x % longer at the same pressure: the planar closed form (muscles at y = +d, -d,
    axial stiffness 1) at lengths l_i(p) (1 + x_i), vx = (l1 + l2) / 2 and
    wz = d (l2 - l1) / (2 Kbar + 2 d^2), and nothing else."""
    arm = load(ARMS / "planar_50mm.yaml")
    spec = yaml.safe_load((ARMS / "planar_50mm.yaml").read_text())
    d = spec["actuators"][0]["radius"]
    kb = yaml.safe_load((CONFIG / "muscle.yaml").read_text())["stiffness"]["bending"]
    p = random_pressures(arm, np.random.default_rng(5))
    for scatter in ([0.04, 0.0], [0.0, -0.03], [0.02, 0.02]):
        xi = TruthModel(arm, length_scatter=scatter).twist(p)
        l1, l2 = (contraction_by_hand(p) * (1 + np.array(scatter))).T
        np.testing.assert_allclose(xi[:, 0], (l1 + l2) / 2, rtol=1e-12)
        np.testing.assert_allclose(xi[:, 5], d * (l2 - l1) / (2 * kb + 2 * d * d), rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(xi[:, 1:5], 0.0, atol=1e-14)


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
    lengths = contraction_by_hand(p)
    previous = np.abs(free[:, 3])
    for kt in (1e-5, 1e-4, 1e-3, 1e-2, 1.0, 1e2, 1e4, 1e6):
        xi = TruthModel(arm, torsion=kt).twist(p)
        # the paper's balance A xi = D l, with the truth's torsion stiffness in K
        A, D = balance_by_hand(HELICAL, torsion=kt)
        np.testing.assert_allclose(
            xi @ A.T, lengths @ D.T, rtol=0, atol=1e-12 * np.max(np.abs(lengths @ D.T))
        )
        assert np.all(np.abs(xi[:, 3]) < previous)  # stiffer in torsion: less torsion
        previous = np.abs(xi[:, 3])
    # and none in the limit of muscles that cannot twist
    assert np.max(previous) < 1e-8 * np.max(np.abs(free[:, 3]))


def test_truth_model_refuses_bad_settings_and_clips():
    arm = load(HELICAL)
    for kwargs in (
        {"length_scatter": [0.1]},
        {"length_scatter": [0.0, -1.0, 0.0]},
        {"length_scatter": [0.0, math.nan, 0.0]},
        {"bending": -1e-4},
        {"torsion": math.inf},
    ):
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
    np.testing.assert_allclose(
        np.einsum("kji,kjl->kil", measured[:, :3, :3], measured[:, :3, :3]),
        np.broadcast_to(np.eye(3), (n, 3, 3)),
        atol=1e-12,
    )
    # Each kind of noise alone leaves the other part exact; the same seed gives the same sample.
    only_p, _ = sample_tags(xi, s, np.random.default_rng(7), sig_p, 0.0)
    np.testing.assert_array_equal(only_p[:, :3, :3], true[:, :3, :3])
    only_r, _ = sample_tags(xi, s, np.random.default_rng(7), 0.0, sig_r)
    np.testing.assert_array_equal(only_r[:, :3, 3], true[:, :3, 3])
    again, _ = sample_tags(xi, s, np.random.default_rng(6), sig_p, sig_r)
    np.testing.assert_array_equal(again, measured)


# --- a tag layout seen by a camera (capture_tags)


def urdf(xyz, rpy):
    # URDF rpy = fixed-axis rotations about x, then y, then z: scipy's extrinsic "xyz".
    return transform(Rotation.from_euler("xyz", rpy).as_matrix(), xyz)


def polar_mount(radius, angle, helix=0.0):
    """g_oi of the polar form, by hand: position radius (0, cos, sin), tilt about the radial axis."""
    radial = np.array([0.0, math.cos(angle), math.sin(angle)])
    return transform(Rotation.from_rotvec(helix * radial).as_matrix(), radius * radial)


def helical_tags_in_camera(xi, camera_pose):
    """The 8 rig tags of helical_50mm by hand, layout order (m3 then m2), in the camera frame
    of a camera at camera_pose = [x, y, z, roll, pitch, yaw] in the base frame."""
    mounts = {
        "m3": polar_mount(0.0254, 4.1887902047863905, math.radians(15)),
        "m2": polar_mount(0.0254, 2.0943951023931953, math.radians(15)),
    }
    base_to_camera = np.linalg.inv(urdf(camera_pose[:3], camera_pose[3:]))
    off = urdf(OFFSET_RIG, [0, 0, 0])
    return np.array(
        [
            base_to_camera @ scipy.linalg.expm(s * hat(np.asarray(xi))) @ mounts[m] @ off
            for m in ("m3", "m2")
            for s in S_RIG
        ]
    )


CAMERA = [0.2, 0.0, 0.6, math.pi, 0.0, 0.0]
OBLIQUE_CAMERA = [0.35, -0.4, 0.45, 2.4, 0.3, -0.7]


def test_camera_transform_is_the_urdf_pose_and_refuses_bad_poses():
    for pose in (CAMERA, OBLIQUE_CAMERA):
        np.testing.assert_allclose(camera_transform(pose), urdf(pose[:3], pose[3:]), atol=1e-15)
    for bad in ([0.0] * 5, [0.0, 0.0, math.nan, 0.0, 0.0, 0.0], [0.0] * 7):
        with pytest.raises(ValueError, match="6 finite"):
            camera_transform(bad)


@pytest.mark.parametrize("camera_pose", [CAMERA, OBLIQUE_CAMERA], ids=["default", "oblique"])
def test_capture_without_noise_is_the_layout_in_the_camera_frame(camera_pose):
    arm = load(HELICAL)
    quiet = np.random.default_rng(5)
    before = quiet.bit_generator.state
    for p in random_pressures(arm, np.random.default_rng(11), 10):
        xi = arm.equilibrium_twist(p)
        c = capture_tags(arm, xi, camera_transform(camera_pose), quiet)
        assert c.ids.tolist() == HELICAL_IDS
        np.testing.assert_allclose(c.poses, helical_tags_in_camera(xi, camera_pose), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(c.true_poses, c.poses)
        assert not c.outliers.any() and c.outliers.shape == (8,)
    assert quiet.bit_generator.state == before  # nothing to draw


def test_capture_on_a_truth_arm_uses_its_twist_and_any_mount():
    """Per-tag offsets with a rotation and a tag on the backbone itself, on an arm built
    here; the camera sees the tags where the twist it is given puts them."""
    arm = ArmModel.from_dict(
        {
            "name": "t",
            "muscle": linear_muscle(),
            "actuators": [
                {"name": "a", "radius": 0.03, "angle": 0.0},
                {"name": "b", "radius": 0.03, "angle": 2.0, "helix_angle": 0.2},
                {"name": "c", "radius": 0.03, "angle": 4.0},
            ],
            "tags": {
                "offset": {"xyz": [0.0, 0.0, 0.04], "rpy": [0.0, 0.0, 0.0]},
                "base": 1,
                "markers": [
                    {"id": 1, "actuator": "a", "s": 0.0},
                    {
                        "id": 2,
                        "actuator": "b",
                        "s": 0.7,
                        "offset": {"xyz": [0.01, -0.02, 0.03], "rpy": [0.3, -0.2, 1.1]},
                    },
                    {"id": 3, "s": 1.0, "offset": {"xyz": [0.0, 0.05, 0.0], "rpy": [0.0, 0.5, 0.0]}},
                ],
            },
        }
    )
    xi = np.array([0.4, 0.01, -0.02, 0.3, -0.6, 0.9])
    c = capture_tags(arm, xi, camera_transform(OBLIQUE_CAMERA), np.random.default_rng(0))
    mounts = [
        polar_mount(0.03, 0.0) @ urdf([0, 0, 0.04], [0, 0, 0]),
        polar_mount(0.03, 2.0, 0.2) @ urdf([0.01, -0.02, 0.03], [0.3, -0.2, 1.1]),
        urdf([0, 0.05, 0], [0, 0.5, 0]),
    ]
    expected = [
        np.linalg.inv(urdf(OBLIQUE_CAMERA[:3], OBLIQUE_CAMERA[3:])) @ scipy.linalg.expm(s * hat(xi)) @ g
        for s, g in zip([0.0, 0.7, 1.0], mounts)
    ]
    assert c.ids.tolist() == [1, 2, 3]
    np.testing.assert_allclose(c.poses, expected, rtol=0, atol=1e-12)


def test_capture_noise_statistics_in_the_camera_frame():
    arm = load(HELICAL)
    xi = arm.equilibrium_twist([250e3, 40e3, 0.0])
    T = camera_transform(OBLIQUE_CAMERA)
    rng = np.random.default_rng(12)
    sig_p, sig_r = 0.01, 0.02
    caps = [capture_tags(arm, xi, T, rng, position_noise=sig_p, orientation_noise=sig_r) for _ in range(500)]
    true = np.concatenate([c.true_poses for c in caps])
    measured = np.concatenate([c.poses for c in caps])
    np.testing.assert_allclose(
        true,
        np.broadcast_to(helical_tags_in_camera(xi, OBLIQUE_CAMERA), (500, 8, 4, 4)).reshape(-1, 4, 4),
        atol=1e-12,
    )
    dp = measured[:, :3, 3] - true[:, :3, 3]  # camera frame
    n = dp.shape[0]
    assert np.all(np.abs(dp.mean(axis=0)) < 4 * sig_p / math.sqrt(n))
    np.testing.assert_allclose(dp.std(axis=0), sig_p, rtol=0.05)
    angle = np.linalg.norm(so3_log(np.einsum("kji,kjl->kil", true[:, :3, :3], measured[:, :3, :3])), axis=1)
    assert math.sqrt(np.mean(angle**2)) == pytest.approx(sig_r, rel=0.05)


def test_dropout_statistics_and_the_base_tag():
    arm = load(HELICAL)
    xi = arm.equilibrium_twist([0.0, 300e3, 0.0])
    T = camera_transform(CAMERA)
    exact = helical_tags_in_camera(xi, CAMERA)
    rng = np.random.default_rng(13)
    p, n = 0.1, 4000
    seen = np.zeros((n, 8), dtype=bool)
    for k in range(n):
        c = capture_tags(arm, xi, T, rng, dropout_probability=p)
        idx = [HELICAL_IDS.index(i) for i in c.ids]
        assert idx == sorted(idx)  # layout order
        np.testing.assert_allclose(c.poses, exact[idx], atol=1e-12)  # missing tags, no others moved
        seen[k, idx] = True
    # Each tag, the base tag (6) included, missing independently with probability p.
    sigma = math.sqrt(p * (1 - p) / n)
    assert np.all(np.abs((~seen).mean(axis=0) - p) < 4 * sigma)
    counts = seen.sum(axis=1)
    assert counts.mean() == pytest.approx(8 * (1 - p), abs=4 * math.sqrt(8 * p * (1 - p) / n))
    # sim_realistic.yaml's claim: 5 to 8 of 8 seen in all but ~0.5 % of captures.
    assert np.mean(counts < 5) < 0.015
    none = capture_tags(arm, xi, T, rng, dropout_probability=1.0)
    assert none.ids.shape == (0,) and none.poses.shape == (0, 4, 4) and none.outliers.shape == (0,)


def test_outliers_are_displaced_by_the_distance_in_random_directions():
    arm = load(HELICAL)
    xi = arm.equilibrium_twist([120e3, 0.0, 250e3])
    T = camera_transform(CAMERA)
    exact = helical_tags_in_camera(xi, CAMERA)
    rng = np.random.default_rng(14)
    p, d, n = 0.2, 0.1, 2000
    flags, shifts = [], []
    for _ in range(n):
        c = capture_tags(arm, xi, T, rng, outlier_probability=p, outlier_distance=d)
        assert c.ids.tolist() == HELICAL_IDS
        np.testing.assert_allclose(c.poses[:, :3, :3], exact[:, :3, :3], atol=1e-12)  # orientations kept
        shift = c.poses[:, :3, 3] - exact[:, :3, 3]
        np.testing.assert_allclose(shift[~c.outliers], 0.0, atol=1e-12)
        flags.append(c.outliers)
        shifts.append(shift[c.outliers])
    flags, shifts = np.array(flags), np.concatenate(shifts)
    assert abs(flags.mean() - p) < 4 * math.sqrt(p * (1 - p) / flags.size)
    np.testing.assert_allclose(np.linalg.norm(shifts, axis=1), d, rtol=1e-9)
    m = len(shifts)
    assert np.all(np.abs(shifts.mean(axis=0)) < 4 * d / math.sqrt(3 * m))  # no preferred direction
    np.testing.assert_allclose(shifts.std(axis=0), d / math.sqrt(3), rtol=0.1)
    # Outliers on top of the noise; the same seed gives the same capture.
    noisy = functools.partial(
        capture_tags,
        arm,
        xi,
        T,
        position_noise=0.01,
        orientation_noise=0.02,
        dropout_probability=0.3,
        outlier_probability=0.3,
        outlier_distance=d,
    )
    a, b = noisy(np.random.default_rng(3)), noisy(np.random.default_rng(3))
    np.testing.assert_array_equal(a.ids, b.ids)
    np.testing.assert_array_equal(a.poses, b.poses)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"dropout_probability": -0.1}, "dropout_probability"),
        ({"dropout_probability": 1.5}, "dropout_probability"),
        ({"dropout_probability": math.nan}, "dropout_probability"),
        ({"outlier_probability": 2.0}, "outlier_probability"),
        ({"outlier_distance": -0.01}, "outlier_distance"),
        ({"outlier_distance": math.inf}, "outlier_distance"),
        ({"position_noise": -0.01}, "position_noise"),
        ({"orientation_noise": math.nan}, "orientation_noise"),
        ({"camera_pose": np.diag([2.0, 1.0, 1.0, 1.0])}, "rigid"),
        ({"camera_pose": np.diag([-1.0, 1.0, 1.0, 1.0])}, "rigid"),
        ({"camera_pose": np.eye(3)}, "rigid"),
    ],
)
def test_capture_refuses_bad_settings(kwargs, word):
    arm = load(HELICAL)
    args = {"camera_pose": np.eye(4), **kwargs}
    camera_pose = args.pop("camera_pose")
    with pytest.raises(ValueError, match=word):
        capture_tags(arm, np.zeros(6), camera_pose, np.random.default_rng(0), **args)


def test_capture_needs_a_tag_layout():
    arm = ArmModel.from_dict(no_layout(HELICAL))
    with pytest.raises(ValueError, match="no tag layout"):
        capture_tags(arm, np.zeros(6), np.eye(4), np.random.default_rng(0))


# --- the loaded, hysteretic truth


def sweep(truth, pressures):
    """truth.lengths at each row of pressures (k, n), in order: (k, n) [m]."""
    return np.array([truth.lengths(p) for p in pressures])


@pytest.mark.parametrize("path", ARM_FILES, ids=lambda p: p.stem)
def test_unloaded_frictionless_truth_settings_are_the_nominal_model_exactly(path):
    arm = load(path)
    st = arm.spec.muscle.stiffness
    truth = TruthModel(
        arm,
        bending=st.bending,
        torsion=st.torsion,
        length_scatter=[0.0] * arm.n_actuators,
        gravity=[0.0, 0.0, 0.0],
        hysteresis=0.0,
    )
    assert truth.is_nominal and not truth.is_loaded
    s = np.linspace(0.0, 1.0, 13)
    for p in random_pressures(arm, np.random.default_rng(21), 20):
        shape = truth.shape(truth.lengths(p))
        assert shape.converged
        xi = arm.equilibrium_twist(p)
        np.testing.assert_array_equal(shape.lengths, arm.free_lengths(p))
        np.testing.assert_array_equal(shape.poses(s), arm.backbone_poses(xi, s=s))
        if arm.tags is not None:
            rng = np.random.default_rng(0)
            np.testing.assert_array_equal(capture_tags(arm, shape, np.eye(4), rng).poses, arm.tag_poses(xi))


def test_gravity_on_a_massless_arm_leaves_it_unloaded():
    arm = ArmModel.from_dict({**no_layout(HELICAL), "mass": 0.0, "tip_mass": 0.0})
    truth = TruthModel(arm, gravity=[0.0, 0.0, -9.81])
    assert not truth.is_loaded and truth.is_nominal
    p = np.array([200e3, 0.0, 50e3])
    np.testing.assert_array_equal(truth.shape(truth.lengths(p)).twist, arm.equilibrium_twist(p))


def test_loaded_truth_is_the_core_loaded_solution_of_the_truth_arm():
    """The length-driven adapter gives the loaded solver exactly what pressures would."""
    arm = load(HELICAL)
    kb, g = 1.4e-4, np.array([3.0, -2.0, -8.0])
    truth = TruthModel(arm, bending=kb, gravity=g)
    assert truth.is_loaded and not truth.is_nominal
    for p in random_pressures(arm, np.random.default_rng(22), 4):
        shape = truth.shape(truth.lengths(p))
        sol = arm.with_stiffness(bending=kb).solve_loaded(p, gravity=g)
        assert shape.converged and sol.converged, (shape.message, sol.message)
        np.testing.assert_allclose(shape.nodes, sol.poses, rtol=0, atol=1e-12)
        np.testing.assert_allclose(shape.base_wrench, sol.wrenches[0], rtol=0, atol=1e-12)
        # Warm-started from its own base wrench, the solve is the same equilibrium (to the
        # solver's tolerance: the warm path shoots step by step from the base wrench).
        warm = truth.shape(shape.lengths, initial_wrench=shape.base_wrench)
        assert warm.converged and warm.message == "converged in 0 iterations"
        np.testing.assert_allclose(warm.nodes, shape.nodes, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "direction", [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [0.0, -0.6, 0.8]], ids=["-z", "+y", "oblique"]
)
def test_gravity_across_the_arm_moves_its_tip_along_gravity(direction):
    arm = load(HELICAL)
    g = 9.81 * np.asarray(direction)
    p = np.zeros(3)  # every muscle at rest: the unloaded arm is straight along base x
    unloaded = TruthModel(arm).shape(arm.free_lengths(p)).poses([1.0])[0, :3, 3]
    loaded = TruthModel(arm, gravity=g).shape(arm.free_lengths(p)).poses([1.0])[0, :3, 3]
    shift = loaded - unloaded
    along = shift @ direction
    assert along > 0.02  # a cantilever of 0.3 kg sags by centimetres
    across = shift - along * np.asarray(direction)
    assert abs(across[1:] @ np.cross([1.0, 0.0, 0.0], direction)[1:]) < 0.2 * along  # no sideways swing


def test_a_hanging_arm_is_stretched_and_pulled_towards_the_vertical():
    arm = load(HELICAL)
    hanging = TruthModel(arm, gravity=[9.81, 0.0, 0.0])  # base x down
    rest = arm.free_lengths(np.zeros(3))
    assert hanging.shape(rest).poses([1.0])[0, 0, 3] > TruthModel(arm).shape(rest).poses([1.0])[0, 0, 3]
    bent = arm.free_lengths(np.array([380e3, 0.0, 0.0]))
    off_axis = lambda truth: np.linalg.norm(truth.shape(bent).poses([1.0])[0, 1:3, 3])  # noqa: E731
    assert off_axis(hanging) < 0.9 * off_axis(TruthModel(arm))


def test_play_operator_width_memory_and_identity():
    play = PlayOperator(0.004, 2)
    np.testing.assert_array_equal(play([0.40, 0.40]), [0.40, 0.40])  # the first input as is
    np.testing.assert_array_equal(play([0.399, 0.401]), [0.40, 0.40])  # inside the play: stays
    np.testing.assert_allclose(play([0.39, 0.41]), [0.392, 0.408], rtol=0, atol=1e-15)  # dragged at the edge
    np.testing.assert_allclose(
        play([0.393, 0.409]), [0.392, 0.408], rtol=0, atol=1e-15
    )  # small reversal: memory
    np.testing.assert_allclose(play([0.40, 0.40]), [0.398, 0.402], rtol=0, atol=1e-15)
    free = PlayOperator(0.0, 3)
    for x in np.random.default_rng(3).uniform(0.3, 0.5, size=(10, 3)):
        np.testing.assert_array_equal(free(x), x)
    with pytest.raises(ValueError):
        PlayOperator(-1e-3, 2)
    with pytest.raises(ValueError):
        play([0.4])


def test_hysteresis_rising_and_falling_pressure_differ_by_its_width_with_memory():
    arm = load(HELICAL)
    h = 0.004
    truth = TruthModel(arm, hysteresis=h, length_scatter=[0.01, -0.008, 0.005])
    assert truth.hysteresis == h and not truth.is_nominal
    mid = np.array([150e3, 190e3, 120e3])
    up = np.linspace(0.0, 1.0, 40)[:, None] * mid  # inflate from rest to mid
    rising = sweep(truth, up)[-1]
    sweep(truth, np.linspace(1.0, 2.0, 20)[:, None] * mid)  # on to nearly the top of the range
    falling = sweep(truth, np.linspace(2.0, 1.0, 20)[:, None] * mid)[-1]  # back down to mid
    frictionless = truth.free_lengths(mid)
    # Contracting, friction holds each muscle h/2 long; extending, h/2 short.
    np.testing.assert_allclose(rising, frictionless + h / 2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(falling, frictionless - h / 2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rising - falling, h, rtol=0, atol=1e-12)
    # Memory: a reversal whose lengths move less than h changes nothing (up 2 % and back),
    # going on in the same direction drags the lengths along at once.
    for p in (mid * 1.02, mid * 1.01, mid):
        np.testing.assert_array_equal(truth.lengths(p), falling)
    np.testing.assert_allclose(
        truth.lengths(0.99 * mid), truth.free_lengths(0.99 * mid) - h / 2, rtol=0, atol=1e-12
    )
    # The shape follows the lengths: two shapes at the same pressure.
    assert np.max(np.abs(truth.shape(rising).twist - truth.shape(falling).twist)) > 1e-3


def test_interpolation_of_a_constant_twist_is_its_exponential():
    xi = np.array([0.42, 0.01, -0.02, 0.9, -1.1, 0.7])
    nodes = np.array([scipy.linalg.expm(s * hat(xi)) for s in np.linspace(0.0, 1.0, 7)])
    s = np.concatenate([[0.0, 1.0], np.random.default_rng(4).uniform(0.0, 1.0, 20)])
    expected = np.array([scipy.linalg.expm(x * hat(xi)) for x in s])
    np.testing.assert_allclose(interpolate_poses(nodes, s), expected, rtol=0, atol=1e-12)
    for bad in ([-0.1], [1.01], [math.nan]):
        with pytest.raises(ValueError):
            interpolate_poses(nodes, bad)


def test_loaded_tags_by_hand_and_between_the_nodes_of_a_finer_solve():
    arm = load(HELICAL)
    g = [0.0, 0.0, -9.81]
    p = np.array([220e3, 60e3, 0.0])
    truth = TruthModel(arm, gravity=g)
    shape = truth.shape(truth.lengths(p))
    nodes = shape.nodes
    assert nodes.shape == (50, 4, 4)

    def by_hand(s):
        """g_j expm(t logm(g_j^-1 g_j+1)) with scipy's matrix log and exp."""
        j = min(int(s * 49), 48)
        t = s * 49 - j
        return nodes[j] @ scipy.linalg.expm(
            t * np.real(scipy.linalg.logm(np.linalg.inv(nodes[j]) @ nodes[j + 1]))
        )

    mounts = {
        "m3": polar_mount(0.0254, 4.1887902047863905, math.radians(15)),
        "m2": polar_mount(0.0254, 2.0943951023931953, math.radians(15)),
    }
    off = urdf(OFFSET_RIG, [0, 0, 0])
    expected = np.array(
        [
            np.linalg.inv(camera_transform(CAMERA)) @ by_hand(s) @ mounts[m] @ off
            for m in ("m3", "m2")
            for s in S_RIG
        ]
    )
    c = capture_tags(arm, shape, camera_transform(CAMERA), np.random.default_rng(0))
    np.testing.assert_allclose(c.poses, expected, rtol=0, atol=1e-10)
    unloaded = helical_tags_in_camera(arm.equilibrium_twist(p), CAMERA)
    assert np.max(np.linalg.norm(c.poses[:, :3, 3] - unloaded[:, :3, 3], axis=1)) > 0.03  # the load shows

    # A fine solve is the curve; every 4th of its nodes, interpolated, gives the others back
    # to the error of a geodesic between nodes h apart on a curve whose strain changes at
    # the rate xi': h^2 / 8 |xi'| (the second-order Magnus term), rotation and position.
    sol = arm.solve_loaded(p, gravity=g, num=197)
    fine, s_fine = sol.poses, sol.s
    np.testing.assert_allclose(
        TruthModel(arm, gravity=g, num=197).shape(shape.lengths).nodes, fine, rtol=0, atol=1e-12
    )
    between = interpolate_poses(fine[::4], s_fine)
    h = 4 / 196
    rate = np.gradient(sol.strains, s_fine, axis=0)
    angle = np.linalg.norm(so3_log(np.swapaxes(between[:, :3, :3], -1, -2) @ fine[:, :3, :3]), axis=1)
    assert angle.max() < 1.1 * h**2 / 8 * np.linalg.norm(rate[:, 3:], axis=1).max()
    position = np.linalg.norm(between[:, :3, 3] - fine[:, :3, 3], axis=1)
    assert position.max() < 1.1 * h**2 / 8 * np.linalg.norm(rate[:, :3], axis=1).max()
    np.testing.assert_allclose(between[::4], fine[::4], rtol=0, atol=1e-14)  # at the nodes: the nodes
    # And sample_tags reads the same curve.
    measured, true = sample_tags(shape, s_fine[::7], np.random.default_rng(0))
    np.testing.assert_array_equal(measured, true)
    np.testing.assert_allclose(true, interpolate_poses(nodes, s_fine[::7]), rtol=0, atol=0)


def test_a_failed_loaded_solve_is_reported_and_has_no_poses():
    arm = load(HELICAL)
    # 100 g, no load stepping: beyond Newton's reach from its start (with stepping it converges)
    truth = TruthModel(arm, gravity=[0.0, 0.0, -1000.0], load_steps=0)
    shape = truth.shape(truth.lengths(np.array([220e3, 60e3, 0.0])))
    assert not shape.converged and shape.message
    with pytest.raises(ValueError, match="unknown"):
        shape.poses([0.5])
    with pytest.raises(ValueError, match="unknown"):
        capture_tags(arm, shape, np.eye(4), np.random.default_rng(0))


def test_loaded_truth_refuses_bad_settings():
    arm = load(HELICAL)
    for kwargs in (
        {"gravity": [0.0, 9.81]},
        {"gravity": [0.0, math.nan, 0.0]},
        {"hysteresis": -0.001},
        {"hysteresis": math.inf},
        {"num": 1},
    ):
        with pytest.raises(ValueError):
            TruthModel(arm, **kwargs)


def no_layout(path) -> dict:
    """The arm file at path without its tags: section (muscle path made absolute)."""
    d = yaml.safe_load(path.read_text())
    del d["tags"]
    d["muscle"] = str(CONFIG / "muscle.yaml")
    return d


# ------------------------------------------------------------------------ integration tests


def start_camera(procs, arm_config=HELICAL, **params):
    return procs.start("cctm_sim_driver", "camera_sim", {"arm_config": str(arm_config), **params})


def backbone_arm(tmp_path):
    """helical_50mm without its tag layout, as a file: the backbone-tag camera."""
    path = tmp_path / "helical_no_tags.yaml"
    path.write_text(yaml.safe_dump(no_layout(HELICAL)))
    return path


def fluid(pressure: float):
    from sensor_msgs.msg import FluidPressure

    return FluidPressure(fluid_pressure=float(pressure))


def stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def matrices(msg) -> np.ndarray:
    from cctm_model.ros.convert import matrix_from_pose

    return np.stack([matrix_from_pose(p) for p in msg.poses]) if len(msg.poses) else np.zeros((0, 4, 4))


def latest_status(diags, name):
    found = [s for msg in list(diags) for s in msg.status if s.name == name]
    return found[-1] if found else None


def wait_status(diags, level: bytes, contains: str = "", timeout: float = 10.0):
    def ok():
        s = latest_status(diags, "camera_sim: tags")
        return s is not None and s.level == level and contains in s.message and s

    return wait_until(ok, timeout, f"camera_sim diagnostics level {level!r} with {contains!r}")


def status_values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


class PressureFeed:
    """Publishes measured pressures (absolute) for the arm's actuators, as regulator_sim does."""

    def __init__(self, probe, names, atm=101325.0):
        from sensor_msgs.msg import FluidPressure

        self.atm = atm
        self.pubs = {a: probe.publisher(FluidPressure, f"regulators/{a}/pressure") for a in names}

    def wait_subscribed(self, timeout=15.0):
        wait_until(
            lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values()),
            timeout,
            "camera_sim subscribed to the pressures",
        )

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


def refuse_all(probe, refused):
    for change, word in refused:
        result = probe.set_parameters("camera_sim", change)[0]
        assert not result.successful, f"{change} was accepted"
        assert word in result.reason, f"{change}: {result.reason!r}"


# --- an arm with a tag layout: the rig's detector


def test_layout_tags_in_the_camera_frame_exact_without_noise(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    arm = load(HELICAL)
    lo, hi = arm.pressure_limits
    proc = start_camera(
        procs,
        rate=20.0,
        position_noise=0.0,
        orientation_noise=0.0,
        camera_pose=OBLIQUE_CAMERA,
        camera_frame_id="cam_test",
    )
    tags = probe.collect(TagObservations, "camera/tags")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    feed = PressureFeed(probe, arm.actuator_names)
    feed.wait_subscribed()
    # m2 above the range and m3 below (sensor noise): the physical arm is at the limits.
    measured = {"m1": 150e3, "m2": hi + 20e3, "m3": lo - 3e3}
    feed.keep_publishing(measured, lambda: len(tags) >= 5, 15, "tags")
    xi = arm.equilibrium_twist([150e3, hi, lo])
    expected = helical_tags_in_camera(xi, OBLIQUE_CAMERA)
    assert (
        np.max(
            np.abs(
                expected - helical_tags_in_camera(arm.equilibrium_twist([150e3, 0.0, 0.0]), OBLIQUE_CAMERA)
            )
        )
        > 1e-2
    )  # tells poses apart
    for msg in list(tags):
        assert msg.header.frame_id == "cam_test"
        assert list(msg.tag_ids) == HELICAL_IDS
        assert len(msg.arc_positions) == 0  # a detector knows none: from the layout
        assert list(msg.position_stddev) == [0.0] * 8 and list(msg.orientation_stddev) == [0.0] * 8
        np.testing.assert_allclose(matrices(msg), expected, rtol=0, atol=1e-9)
    s = wait_status(diags, DiagnosticStatus.OK, "8 of 8 seen")
    values = status_values(s)
    assert (
        values["base_tag"] == "6"
        and values["tags_seen_min"] == "8"
        and values["captures_without_base_tag"] == "0"
    )

    # The camera moves at runtime: the same tags, seen from the default pose.
    assert probe.set_parameters("camera_sim", {"camera_pose": CAMERA})[0].successful
    n = len(tags)
    feed.keep_publishing(measured, lambda: len(tags) >= n + 3, 10, "tags from the new camera pose")
    np.testing.assert_allclose(matrices(tags[-1]), helical_tags_in_camera(xi, CAMERA), rtol=0, atol=1e-9)
    stop_cleanly(procs, proc)


def test_layout_dropout_outliers_and_refusals(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    arm = load(HELICAL)
    d = 0.2
    proc = start_camera(
        procs,
        rate=50.0,
        position_noise=0.0,
        orientation_noise=0.0,
        dropout_probability=0.3,
        outlier_probability=0.2,
        outlier_distance=d,
        seed=5,
    )
    tags = probe.collect(TagObservations, "camera/tags")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    feed = PressureFeed(probe, arm.actuator_names)
    feed.wait_subscribed()
    gauge = {"m1": 0.0, "m2": 200e3, "m3": 100e3}
    feed.keep_publishing(gauge, lambda: len(tags) >= 60, 20, "60 captures")
    exact = helical_tags_in_camera(arm.equilibrium_twist([0.0, 200e3, 100e3]), CAMERA)  # default camera_pose
    counts, outliers, without_base = [], 0, 0
    for msg in list(tags)[5:]:  # after the first pressures of every muscle have arrived
        ids = list(msg.tag_ids)
        idx = [HELICAL_IDS.index(i) for i in ids]
        assert idx == sorted(idx) and len(msg.arc_positions) == 0
        assert len(msg.poses) == len(msg.position_stddev) == len(msg.orientation_stddev) == len(ids)
        g = matrices(msg)
        np.testing.assert_allclose(g[:, :3, :3], exact[idx, :3, :3], atol=1e-9)
        shift = np.linalg.norm(g[:, :3, 3] - exact[idx, :3, 3], axis=1)
        is_outlier = shift > d / 2
        np.testing.assert_allclose(shift[is_outlier], d, rtol=1e-6)
        np.testing.assert_allclose(shift[~is_outlier], 0.0, atol=1e-9)
        counts.append(len(ids))
        outliers += int(is_outlier.sum())
        without_base += 6 not in ids
    # 55 captures x 8 tags, each seen with p = 0.7 and then an outlier with p = 0.2.
    assert min(counts) < 8 and 0.55 < np.mean(counts) / 8 < 0.85
    assert 0.1 < outliers / sum(counts) < 0.3
    assert without_base > 0
    values = status_values(wait_status(diags, DiagnosticStatus.OK, "seen in the last capture"))
    assert (
        int(values["tags_seen_min"]) < 8
        and int(values["captures_without_base_tag"]) > 0
        and int(values["outliers"]) > 0
    )

    refuse_all(
        probe,
        [
            ({"tag_ids": [1, 2, 3, 4, 5, 6, 7, 8]}, "tag layout"),
            ({"tag_arc_positions": [0.5, 1.0]}, "read-only"),
            ({"camera_pose": [0.0, 0.0, 0.6]}, "6 finite"),
            ({"camera_pose": [0.0, 0.0, math.inf, 0.0, 0.0, 0.0]}, "6 finite"),
            ({"camera_frame_id": ""}, "empty"),
            ({"dropout_probability": 1.5}, "dropout_probability"),
            ({"outlier_probability": -0.1}, "outlier_probability"),
            ({"outlier_distance": -0.05}, "outlier_distance"),
        ],
    )
    # Every tag missing: the capture is still published, empty (as a detector does).
    assert probe.set_parameters("camera_sim", {"dropout_probability": 1.0})[0].successful
    wait_status(diags, DiagnosticStatus.OK, "0 of 8 seen")
    n = len(tags)
    feed.keep_publishing(gauge, lambda: len(tags) >= n + 3, 10, "empty captures")
    msg = tags[-1]
    assert (
        len(msg.tag_ids) == len(msg.poses) == len(msg.position_stddev) == 0
        and msg.header.frame_id == "camera"
    )
    # No dropout, no outliers: every tag, exactly.
    assert probe.set_parameters("camera_sim", {"dropout_probability": 0.0, "outlier_probability": 0.0})[
        0
    ].successful
    n = len(tags)
    feed.keep_publishing(gauge, lambda: len(tags) >= n + 5, 10, "captures without dropout")
    for msg in list(tags)[n + 1 :]:
        assert list(msg.tag_ids) == HELICAL_IDS
        np.testing.assert_allclose(matrices(msg), exact, atol=1e-9)
    stop_cleanly(procs, proc)


def test_tags_ride_on_the_truth_arm_and_truth_refusals(ros):
    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    arm = load(HELICAL)
    scatter, kb = [0.02, -0.01, 0.0], 2.5e-4
    proc = start_camera(
        procs,
        rate=20.0,
        position_noise=0.0,
        orientation_noise=0.0,
        truth_bending_stiffness=kb,
        truth_length_scatter=scatter,
        seed=3,
    )
    tags = probe.collect(TagObservations, "camera/tags")
    feed = PressureFeed(probe, arm.actuator_names)
    feed.wait_subscribed()
    gauge = {"m1": 220e3, "m2": 60e3, "m3": 0.0}
    p = [gauge[a] for a in arm.actuator_names]
    feed.keep_publishing(gauge, lambda: len(tags) >= 3, 15, "tags")
    truth = helical_tags_in_camera(TruthModel(arm, bending=kb, length_scatter=scatter).twist(p), CAMERA)
    nominal = helical_tags_in_camera(arm.equilibrium_twist(p), CAMERA)
    assert np.max(np.abs(truth - nominal)) > 1e-3  # the test can tell them apart
    np.testing.assert_allclose(matrices(tags[-1]), truth, rtol=0, atol=1e-9)

    refuse_all(
        probe,
        [
            ({"truth_length_scatter": [0.1]}, "3"),
            ({"truth_length_scatter": [0.0, -1.5, 0.0]}, "-1"),
            ({"truth_bending_stiffness": -0.5}, "-1"),
            ({"truth_torsion_stiffness": -1e-4}, "truth_torsion_stiffness"),
            ({"position_noise": -0.01}, "position_noise"),
        ],
    )
    # Back to the nominal truth at runtime, then noise.
    for change in ({"truth_bending_stiffness": -1.0}, {"truth_length_scatter": [0.0, 0.0, 0.0]}):
        result = probe.set_parameters("camera_sim", change)[0]
        assert result.successful, f"{change}: {result.reason}"
    n = len(tags)
    feed.keep_publishing(gauge, lambda: len(tags) >= n + 3, 10, "tags after the change")
    np.testing.assert_allclose(matrices(tags[-1]), nominal, rtol=0, atol=1e-9)
    assert probe.set_parameters("camera_sim", {"position_noise": 0.01})[0].successful
    n = len(tags)
    feed.keep_publishing(gauge, lambda: len(tags) >= n + 3, 10, "noisy tags")
    msg = tags[-1]
    assert list(msg.position_stddev) == [0.01] * 8
    err = np.linalg.norm(matrices(msg)[:, :3, 3] - nominal[:, :3, 3], axis=1)
    assert np.all(err > 0) and np.all(err < 0.1)
    stop_cleanly(procs, proc)


def test_tags_ride_on_the_loaded_truth_and_a_failed_solve_is_an_error(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    arm = load(HELICAL)
    g = [0.0, 0.0, -9.81]
    proc = start_camera(
        procs,
        rate=20.0,
        position_noise=0.0,
        orientation_noise=0.0,
        truth_gravity=g,
        truth_hysteresis=0.003,
        seed=3,
    )
    tags = probe.collect(TagObservations, "camera/tags")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    feed = PressureFeed(probe, arm.actuator_names)
    feed.wait_subscribed()
    gauge = {"m1": 220e3, "m2": 60e3, "m3": 0.0}
    p = np.array([gauge[a] for a in arm.actuator_names])
    feed.keep_publishing(gauge, lambda: len(tags) >= 3, 15, "tags")
    # Constant pressures from the start: the play holds the first lengths, l(p) exactly.
    truth = TruthModel(arm, gravity=g)
    expected = capture_tags(
        arm, truth.shape(truth.lengths(p)), camera_transform(CAMERA), np.random.default_rng(0)
    ).poses
    unloaded = helical_tags_in_camera(arm.equilibrium_twist(p), CAMERA)
    assert np.max(np.abs(expected - unloaded)) > 0.03  # the test can tell them apart
    np.testing.assert_allclose(matrices(tags[-1]), expected, rtol=0, atol=1e-9)
    values = status_values(wait_status(diags, DiagnosticStatus.OK, "seen in the last capture"))
    assert values["truth_gravity"] == str(g) and values["truth_hysteresis"] == "0.003"
    assert values["truth_load_steps"] == str(MAX_LOAD_STEPS)
    assert (
        values["truth_loaded_solves"] == "1" and values["truth_solve_failures"] == "0"
    )  # steady pressures: one solve

    refuse_all(
        probe,
        [
            ({"truth_gravity": [0.0, 9.81]}, "3 finite"),
            ({"truth_gravity": [0.0, 0.0, math.inf]}, "3 finite"),
            ({"truth_gravity": [0.0, 0.0, 2000.0]}, "exceeds"),
            ({"truth_hysteresis": -0.001}, "truth_hysteresis"),
            ({"truth_hysteresis": 0.5}, "truth_hysteresis"),
            ({"truth_load_steps": -1}, "truth_load_steps"),
        ],
    )
    # 100 g without load stepping: the solver fails; no shape, no tags, an ERROR naming the reason.
    assert probe.set_parameters("camera_sim", {"truth_load_steps": 0})[0].successful
    assert probe.set_parameters("camera_sim", {"truth_gravity": [0.0, 0.0, -1000.0]})[0].successful
    failed = (
        time.time_ns()
    )  # every capture stamped after this (the camera's clock is the probe's) has no shape
    s = wait_status(
        diags, DiagnosticStatus.ERROR, "loaded truth solve failed"
    )  # the last pressures stay known
    assert s.message.split("no tags published: ", 1)[1].strip(), s.message  # the solver's reason follows
    values = status_values(s)
    assert int(values["truth_solve_failures"]) >= 1
    feed.keep_publishing(
        gauge,
        lambda: int(status_values(latest_status(diags, "camera_sim: tags"))["captures_skipped"]) >= 10,
        60,
        "skipped captures",
    )
    assert int(status_values(latest_status(diags, "camera_sim: tags"))["truth_solve_failures"]) == int(
        values["truth_solve_failures"]
    )  # not retried
    # Back to 1 g: tags of the loaded shape again, diagnostics OK.
    restored = time.time_ns()
    assert probe.set_parameters("camera_sim", {"truth_gravity": g})[0].successful

    def ns(m) -> int:
        return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec

    feed.keep_publishing(
        gauge, lambda: sum(ns(m) > restored for m in list(tags)) >= 3, 60, "tags after the failure"
    )
    np.testing.assert_allclose(matrices(tags[-1]), expected, rtol=0, atol=1e-9)
    # The topic is in order: every tag published before these has come. None is from the
    # captures (10 or more) made while the shape was unknown.
    during = [ns(m) for m in list(tags) if failed < ns(m) <= restored]
    assert not during, f"{len(during)} tags published while the shape was unknown"
    wait_status(diags, DiagnosticStatus.OK, "seen in the last capture")
    assert "loaded truth solve failed" in procs.log_of(proc)
    stop_cleanly(procs, proc)


@pytest.mark.parametrize(
    "params, words",
    [
        ({"tag_arc_positions": [0.5, 1.0]}, ["tag_arc_positions", "tag layout"]),
        ({"tag_ids": [0, 1, 2, 3, 4, 5, 6, 7]}, ["tag_ids", "tag layout"]),
        ({"camera_pose": [0.0, 0.0, 0.6]}, ["camera_pose", "6 finite"]),
        ({"camera_frame_id": ""}, ["camera_frame_id", "empty"]),
    ],
    ids=["arc_positions", "tag_ids", "camera_pose", "frame_id"],
)
def test_layout_camera_bad_config_exits_2(ros, params, words):
    procs, _ = ros
    proc = start_camera(procs, **params)
    assert proc.wait(20) == 2
    log = procs.log_of(proc)
    assert all(w in log for w in words) and "Traceback" not in log, log


# --- an arm without a tag layout: backbone tags in the base frame


def test_backbone_tags_at_rate_with_ids_and_exact_zero_noise_poses(ros, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    arm = load(HELICAL)
    lo, hi = arm.pressure_limits
    atm, rate, arc, ids = 100000.0, 10.0, [0.2, 0.6, 1.0], [7, 8, 9]
    proc = start_camera(
        procs,
        backbone_arm(tmp_path),
        rate=rate,
        position_noise=0.0,
        orientation_noise=0.0,
        tag_arc_positions=arc,
        tag_ids=ids,
        frame_id="base_test",
        atmospheric_pressure=atm,
        dropout_probability=0.5,
    )
    tags = probe.collect(TagObservations, "camera/tags")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    feed = PressureFeed(probe, arm.actuator_names, atm)
    feed.wait_subscribed()
    measured = {"m1": 150e3, "m2": hi + 20e3, "m3": lo - 3e3}
    feed.keep_publishing(measured, lambda: len(tags) >= 1, 15, "first tags")
    feed.keep_publishing(measured, lambda: len(tags) >= 31, 60, "30 more tags")
    msgs = list(tags)
    expected = arm.backbone_poses(arm.equilibrium_twist([150e3, hi, lo]), s=arc)
    for msg in msgs:
        assert msg.header.frame_id == "base_test"
        assert list(msg.tag_ids) == ids and list(msg.arc_positions) == arc  # dropout is for layouts only
        assert list(msg.position_stddev) == [0.0] * 3 and list(msg.orientation_stddev) == [0.0] * 3
        np.testing.assert_allclose(matrices(msg), expected, rtol=0, atol=1e-9)
    stamps = np.array([stamp(m) for m in msgs[1:]])
    assert np.all(np.diff(stamps) > 0)
    # The rate reaches the timer (the default is 30 Hz): the median spacing of the stamps, which
    # a loaded machine's late or skipped frames move little (no mean rate over a window), is
    # within a factor 2 of 1 / rate.
    spacing = float(np.median(np.diff(stamps)))
    assert 0.5 / rate < spacing < 2.0 / rate, f"median spacing {spacing * 1e3:.1f} ms at rate {rate:g} Hz"
    wait_status(diags, DiagnosticStatus.OK, "publishing 3 tags")
    refuse_all(
        probe,
        [
            ({"tag_ids": [1, 2]}, "3"),
            ({"tag_ids": [1, 1, 2]}, "unique"),
            ({"tag_arc_positions": [0.5, 1.0]}, "read-only"),
        ],
    )
    assert probe.set_parameters("camera_sim", {"tag_ids": [10, 11, 12]})[0].successful
    n = len(tags)
    feed.keep_publishing(measured, lambda: len(tags) >= n + 3, 10, "tags with the new ids")
    assert list(tags[-1].tag_ids) == [10, 11, 12]
    stop_cleanly(procs, proc)
    assert "dropout_probability not used" in procs.log_of(proc)


def test_no_tags_and_a_warning_until_every_pressure_is_known(ros, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    arm = load(HELICAL)
    proc = start_camera(procs, backbone_arm(tmp_path), rate=30.0)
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

    # The node took both (m3 known, m2 still missing) and says so at once or at its next report.
    def m2_missing():
        s = latest_status(diags, "camera_sim: tags")
        return (
            s is not None and s.level == DiagnosticStatus.WARN and s.message == "waiting for pressures of m2"
        )

    wait_until(m2_missing, 60, "the WARN naming m2 alone")
    # Positive control: m2 supplied, tags come, and every tag is stamped (the camera's clock
    # is the probe's) after m2 was known; none came in the second or more before.
    known = time.time_ns()
    feed.keep_publishing(
        {"m1": 1e5, "m2": 0.0, "m3": 2e5}, lambda: len(tags) >= 3, 60, "tags once every pressure is known"
    )
    early = [m for m in list(tags) if m.header.stamp.sec * 10**9 + m.header.stamp.nanosec <= known]
    assert not early, f"{len(early)} tags published without every pressure"
    wait_status(diags, DiagnosticStatus.OK, "publishing 4 tags")
    msg = tags[-1]
    assert list(msg.tag_ids) == [0, 1, 2, 3] and list(msg.arc_positions) == list(DEFAULT_TAG_ARC_POSITIONS)
    assert list(msg.position_stddev) == [0.01] * 4 and list(msg.orientation_stddev) == [0.02] * 4
    assert msg.header.frame_id == "arm_base"
    # Default noise: near the nominal backbone (10 sigma), not on it.
    expected = arm.backbone_poses(arm.equilibrium_twist([1e5, 0.0, 2e5]), s=DEFAULT_TAG_ARC_POSITIONS)
    err = np.linalg.norm(
        np.concatenate([matrices(m)[:, :3, 3] - expected[:, :3, 3] for m in list(tags)]), axis=1
    )
    assert np.all(err < 10 * 0.01 * math.sqrt(3)) and np.any(err > 1e-4)
    stop_cleanly(procs, proc)


def test_a_capture_uses_the_newest_pressures_and_a_non_finite_newest_one_is_no_reading(ros, tmp_path):
    """camera_sim reads each regulator's newest reading when it captures (it keeps what it
    hears serialised and deserialises the newest only): after a burst of readings the tags are
    the shape at the burst's last ones, and later captures stay there; a non-finite newest
    reading is ignored (counted in ignored_pressures), the last finite one stays."""
    from diagnostic_msgs.msg import DiagnosticArray

    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    arm = load(HELICAL)
    lo, hi = arm.pressure_limits
    arc = [0.5, 1.0]
    proc = start_camera(
        procs,
        backbone_arm(tmp_path),
        rate=10.0,
        position_noise=0.0,
        orientation_noise=0.0,
        tag_arc_positions=arc,
        tag_ids=[1, 2],
    )
    tags = probe.collect(TagObservations, "camera/tags")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    feed = PressureFeed(probe, arm.actuator_names)
    feed.wait_subscribed()

    def shows(p):
        expected = arm.backbone_poses(arm.equilibrium_twist(p), s=arc)
        return lambda: len(tags) and np.allclose(matrices(tags[-1]), expected, rtol=0, atol=1e-9)

    first = {"m1": 0.2 * hi, "m2": lo, "m3": lo}
    feed.keep_publishing(first, shows([0.2 * hi, lo, lo]), 60, "tags of the first pressures")
    rng = np.random.default_rng(4)
    for p in rng.uniform(lo, hi, size=(30, 3)):  # a burst, faster than the captures
        feed.publish(dict(zip(arm.actuator_names, p)))
    last = [0.7 * hi, 0.1 * hi, 0.4 * hi]
    feed.publish(dict(zip(arm.actuator_names, last)))
    wait_until(shows(last), 60, "tags of the burst's last pressures")
    n = len(tags)
    wait_until(lambda: len(tags) >= n + 3, 60, "three more captures")
    assert shows(last)(), "a later capture went back to an older reading"
    feed.publish({"m2": math.nan})

    def ignored():
        s = latest_status(diags, "camera_sim: tags")
        return s is not None and status_values(s)["ignored_pressures"]

    wait_until(lambda: ignored() == "1", 60, "the non-finite reading counted")
    n = len(tags)
    wait_until(lambda: len(tags) >= n + 2, 60, "two more captures")
    assert shows(last)(), "the non-finite reading changed the shape"
    stop_cleanly(procs, proc)
    assert "not finite" in procs.log_of(proc)


def test_backbone_camera_bad_config_exits_2(ros, tmp_path):
    procs, _ = ros
    proc = start_camera(procs, backbone_arm(tmp_path), tag_arc_positions=[0.5, 1.5])
    assert proc.wait(20) == 2
    log = procs.log_of(proc)
    assert "tag_arc_positions" in log and "[0, 1]" in log and "Traceback" not in log


def test_a_mis_mounted_rig_and_lasting_occlusions(ros):
    """truth_base_mount_error moves the base tag only (by C in the base frame), the seed fixes
    the random mounting errors, and an occlusion hides a tag across captures; bad values refused."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from cctm_msgs.msg import TagObservations
    from cctm_sim_driver.truth import TruthModel

    procs, probe = ros
    arm = load(HELICAL)
    error = [0.25, 0.0, 0.0, 0.003, -0.002, 0.002]
    proc = start_camera(
        procs,
        rate=20.0,
        seed=7,
        position_noise=0.0,
        orientation_noise=0.0,
        camera_pose=OBLIQUE_CAMERA,
        truth_base_mount_error=error,
    )
    tags = probe.collect(TagObservations, "camera/tags")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    feed = PressureFeed(probe, arm.actuator_names)
    feed.wait_subscribed()
    measured = {"m1": 150e3, "m2": 0.0, "m3": 0.0}
    feed.keep_publishing(measured, lambda: len(tags) >= 3, 15, "tags")
    xi = arm.equilibrium_twist([150e3, 0.0, 0.0])
    expected = helical_tags_in_camera(xi, OBLIQUE_CAMERA)
    T = urdf(OBLIQUE_CAMERA[:3], OBLIQUE_CAMERA[3:])
    C = urdf(error[3:], [0.25, 0.0, 0.0])  # a rotation about x alone: its rpy is the rotation vector
    expected[0] = np.linalg.inv(T) @ C @ T @ expected[0]  # tag 6, the base tag
    np.testing.assert_allclose(matrices(tags[-1]), expected, rtol=0, atol=1e-9)
    # random mounting errors, drawn from the seed's own stream: the truth the node describes
    changes = {
        "truth_tag_mount_error": 0.035,
        "truth_tag_offset_error": 0.001,
        "truth_actuator_angle_error": 0.035,
    }
    assert probe.set_parameters("camera_sim", changes)[0].successful
    truth = TruthModel(
        arm, geometry_seed=[7, 1], base_mount_error=error, **{k[6:]: v for k, v in changes.items()}
    )
    T_cam = np.linalg.inv(T)
    want = T_cam @ truth.arm.tag_poses(truth.arm.equilibrium_twist([150e3, 0.0, 0.0]))
    n = len(tags)
    feed.keep_publishing(measured, lambda: len(tags) >= n + 3, 10, "tags of the mis-mounted truth")
    np.testing.assert_allclose(matrices(tags[-1]), want, rtol=0, atol=1e-9)
    assert np.abs(want - expected).max() > 1e-3
    # occlusions that last: with half the time hidden for 100 s stretches, the same tags stay hidden
    assert probe.set_parameters("camera_sim", {"occlusion_probability": 0.5, "occlusion_duration": 100.0})[
        0
    ].successful
    n = len(tags)
    feed.keep_publishing(measured, lambda: len(tags) >= n + 10, 10, "tags with occlusions")
    seen = [tuple(m.tag_ids) for m in list(tags)[n + 2 :]]
    assert len(set(seen)) == 1 and 0 < len(seen[0]) < 8, seen
    wait_until(
        lambda: (
            status_values(wait_status(diags, DiagnosticStatus.OK, "seen"))["tags_occluded_now"]
            == str(8 - len(seen[0]))
        ),
        10,
        "the occluded tags in the diagnostics",
    )
    refuse_all(
        probe,
        [
            ({"truth_base_mount_error": [0.1, 0.0]}, "6 finite numbers"),
            ({"truth_tag_mount_error": 1.0}, ""),
            ({"occlusion_probability": 1.0}, ""),
        ],
    )
    stop_cleanly(procs, proc)
