"""Tag layouts and the tag fit, against derivations that do not use the code under test:
tag poses built by hand with scipy.linalg.expm and scipy Rotation, captures synthesised in a
random camera frame from known twists, residuals recomputed here."""

import math
import warnings

import numpy as np
import pytest
import scipy.linalg
from helpers import hat, linear_muscle, transform
from scipy.spatial.transform import Rotation

from cctm_model import ArmModel
from cctm_model.estimation.tag_fit import FitError, UnknownTagWarning, estimate_base_transform

S_RIG = [0.0, 0.2693, 0.5738, 0.855]
OFFSET_RIG = np.array([0.0, -0.0117, 0.0425])


def polar_mount(radius, angle, helix=0.0):
    """g_oi of the polar form, by hand: position radius (0, cos, sin), tilt about the radial axis."""
    radial = np.array([0.0, math.cos(angle), math.sin(angle)])
    return transform(Rotation.from_rotvec(helix * radial).as_matrix(), radius * radial)


def urdf(xyz, rpy):
    # URDF rpy = fixed-axis rotations about x, then y, then z: scipy's extrinsic "xyz".
    return transform(Rotation.from_euler("xyz", rpy).as_matrix(), xyz)


def by_hand(s, xi, g_oi, g_offset):
    return scipy.linalg.expm(s * hat(np.asarray(xi, dtype=float))) @ g_oi @ g_offset


def helical_truth_poses(xi):
    """The 8 rig tags of helical_50mm, in layout order, by hand (m3 then m2)."""
    mounts = {
        "m3": polar_mount(0.0254, 4.1887902047863905, math.radians(15)),
        "m2": polar_mount(0.0254, 2.0943951023931953, math.radians(15)),
    }
    off = urdf(OFFSET_RIG, [0, 0, 0])
    return np.array([by_hand(s, xi, mounts[m], off) for m in ("m3", "m2") for s in S_RIG])


def random_camera(rng):
    """A camera -> base transform T: somewhere 0.3-1 m away, any orientation."""
    return transform(Rotation.random(random_state=rng.integers(1 << 30)).as_matrix(), rng.uniform(-1, 1, 3))


def in_camera(T, G):
    """Base-frame poses G (K, 4, 4) as the camera sees them: inv(T) G."""
    return np.linalg.inv(T) @ G


def random_twist(rng):
    """Twists the model cannot produce: shear, stretch, bending and torsion all free."""
    return np.concatenate([[rng.uniform(0.3, 0.5)], rng.normal(0, 0.03, 2), rng.uniform(-2.5, 2.5, 3)])


def rms_at(helical_arm, xi, fit, ids, poses):
    """RMS position residual of the tags ``fit.used`` at twist xi, recomputed by hand."""
    G = dict(zip(helical_arm.tags.ids, helical_truth_poses(xi)))
    measured = dict(zip(ids, fit.base_transform @ poses))
    return math.sqrt(np.mean([np.sum((G[i][:3, 3] - measured[i][:3, 3]) ** 2) for i in fit.used]))


# ----------------------------------------------------------------------------- layout


def test_tag_poses_match_the_hand_built_poses(helical_arm):
    rng = np.random.default_rng(1)
    xis = np.array([random_twist(rng) for _ in range(4)])
    for xi in xis:
        np.testing.assert_allclose(helical_arm.tag_poses(xi), helical_truth_poses(xi), rtol=0, atol=1e-13)
    batch = helical_arm.tag_poses(xis)
    assert batch.shape == (4, 8, 4, 4)
    np.testing.assert_allclose(batch[2], helical_truth_poses(xis[2]), atol=1e-13)
    picked = helical_arm.tag_poses(xis[0], ids=[32, 6, 9])
    np.testing.assert_allclose(picked, helical_truth_poses(xis[0])[[6, 0, 3]], atol=1e-13)


def arm_with(tags, actuators=None):
    return ArmModel.from_dict(
        {
            "name": "t",
            "muscle": linear_muscle(),
            "actuators": actuators
            or [
                {"name": "a", "radius": 0.03, "angle": 0.5},
                {"name": "b", "xyz": [0.0, -0.02, 0.01], "rpy": [0.1, -0.2, 0.3]},
            ],
            "tags": tags,
        }
    )


def test_backbone_tags_override_offsets_and_general_mounts():
    arm = arm_with(
        {
            "offset": {"xyz": [0.01, 0.0, 0.02], "rpy": [0.3, 0.0, -0.1]},
            "markers": [
                {"id": 1, "actuator": "a", "s": 0.3},
                {"id": 2, "s": 1.0},
                {"id": 3, "actuator": "b", "s": 0.6, "offset": {"xyz": [0, 0, 0.05], "rpy": [0.2, 0.4, 0.6]}},
            ],
        }
    )
    xi = np.array([0.4, 0.01, -0.02, 0.5, -1.0, 0.8])
    default = urdf([0.01, 0.0, 0.02], [0.3, 0.0, -0.1])
    want = [
        by_hand(0.3, xi, polar_mount(0.03, 0.5), default),
        by_hand(1.0, xi, np.eye(4), default),  # backbone tag: g_oi = identity
        by_hand(0.6, xi, urdf([0.0, -0.02, 0.01], [0.1, -0.2, 0.3]), urdf([0, 0, 0.05], [0.2, 0.4, 0.6])),
    ]
    np.testing.assert_allclose(arm.tag_poses(xi), want, atol=1e-13)
    assert arm.tags.base is None and arm.tags.ids == [1, 2, 3]
    assert arm.tags.marker(3).actuator_name == "b" and arm.tags.marker(2).actuator is None


def test_unknown_ids_and_arms_without_tags(helical_arm):
    with pytest.raises(ValueError, match="99"):
        helical_arm.tag_poses(np.zeros(6), ids=[6, 99])
    plain = ArmModel.from_dict(
        {
            "name": "p",
            "muscle": linear_muscle(),
            "actuators": [
                {"name": "a", "radius": 0.02, "angle": 0.0},
                {"name": "b", "radius": 0.02, "angle": 3.14},
            ],
        }
    )
    assert plain.tags is None
    with pytest.raises(ValueError, match="no tag layout"):
        plain.tag_poses(np.zeros(6))
    with pytest.raises(FitError, match="no tag layout"):
        plain.fit_tags([1], np.eye(4)[None])


def test_derived_arms_keep_the_layout(helical_arm):
    assert helical_arm.with_stiffness(bending=1.4e-4).tags is helical_arm.tags
    assert helical_arm.with_muscle(helical_arm.spec.muscle).tags is helical_arm.tags


# ---------------------------------------------------------------------- noiseless fits


@pytest.mark.parametrize("kind", ["model", "free"])
def test_noiseless_camera_capture_recovers_twist_and_camera(helical_arm, kind):
    rng = np.random.default_rng(2 if kind == "model" else 3)
    straight = np.array([0.45, 0, 0, 0, 0, 0])
    for _ in range(8):
        xi = helical_arm.equilibrium_twist(rng.uniform(0, 380e3, 3)) if kind == "model" else random_twist(rng)
        T = random_camera(rng)
        poses = in_camera(T, helical_truth_poses(xi))
        model_start = helical_arm.equilibrium_twist(rng.uniform(0, 380e3, 3))
        for xi0 in (model_start, straight):
            fit = helical_arm.fit_tags(helical_arm.tags.ids, poses, xi0=xi0)
            np.testing.assert_allclose(fit.twist, xi, rtol=0, atol=1e-9)
            np.testing.assert_allclose(fit.base_transform, T, rtol=0, atol=1e-9)
            assert fit.rms < 1e-9 and fit.outliers == () and fit.residuals.shape == (8,)
            assert set(fit.used) == set(helical_arm.tags.ids) - {6}


def test_known_base_transform_and_base_frame(helical_arm):
    rng = np.random.default_rng(4)
    for _ in range(5):
        xi, T = random_twist(rng), random_camera(rng)
        G = helical_truth_poses(xi)
        ids = helical_arm.tags.ids[1:]  # no base tag in the capture: the extrinsic is known
        fit = helical_arm.fit_tags(ids, in_camera(T, G)[1:], base_transform=T)
        np.testing.assert_allclose(fit.twist, xi, atol=1e-9)
        assert fit.base_transform is not T and np.allclose(fit.base_transform, T)
        fit = helical_arm.fit_tags(helical_arm.tags.ids, G, frame="base", orientations=True)
        np.testing.assert_allclose(fit.twist, xi, atol=1e-9)
        np.testing.assert_array_equal(fit.base_transform, np.eye(4))


def test_missing_tags(helical_arm):
    rng = np.random.default_rng(5)
    ids = np.array(helical_arm.tags.ids)
    for n in (5, 6, 7, 8):
        for _ in range(3):
            xi, T = helical_arm.equilibrium_twist(rng.uniform(0, 380e3, 3)), random_camera(rng)
            seen = np.concatenate(
                [[0], rng.choice(np.arange(1, 8), n - 1, replace=False)]
            )  # base tag always seen
            rng.shuffle(seen)
            poses = in_camera(T, helical_truth_poses(xi))[seen]
            fit = helical_arm.fit_tags(ids[seen].tolist(), poses)
            np.testing.assert_allclose(fit.twist, xi, atol=1e-9)
            np.testing.assert_allclose(fit.base_transform, T, atol=1e-9)


def test_an_outlier_is_flagged_and_the_truth_recovered(helical_arm):
    rng = np.random.default_rng(6)
    for bad in (2, 3, 6, 7):
        xi, T = helical_arm.equilibrium_twist(rng.uniform(0, 380e3, 3)), random_camera(rng)
        G = helical_truth_poses(xi)
        G[bad, :3, 3] += 0.10 * Rotation.random(random_state=bad).apply([1.0, 0.0, 0.0])  # 10 cm off
        fit = helical_arm.fit_tags(helical_arm.tags.ids, in_camera(T, G))
        assert fit.outliers == (helical_arm.tags.ids[bad],)
        assert helical_arm.tags.ids[bad] not in fit.used
        np.testing.assert_allclose(fit.twist, xi, atol=1e-9)
        assert fit.residuals[bad] == pytest.approx(0.10, abs=1e-9)
        assert fit.rms < 1e-9


def test_unknown_ids_are_warned_about_and_ignored(helical_arm):
    xi = helical_arm.equilibrium_twist([100e3, 250e3, 0])
    G = helical_truth_poses(xi)
    ids = helical_arm.tags.ids + [500]
    poses = np.concatenate([G, np.eye(4)[None]])
    with pytest.warns(UnknownTagWarning, match="500"):
        fit = helical_arm.fit_tags(ids, poses, frame="base")
    np.testing.assert_allclose(fit.twist, xi, atol=1e-9)
    assert np.isnan(fit.residuals[-1]) and np.all(np.isfinite(fit.residuals[:-1]))
    assert 500 not in fit.used and 500 not in fit.outliers


def test_too_few_tags_and_a_missing_base_tag(helical_arm):
    xi = helical_arm.equilibrium_twist([100e3, 0, 0])
    G = helical_truth_poses(xi)
    with pytest.raises(FitError, match="at least 2 known tag"):
        helical_arm.fit_tags([6, 30, 9], G[[0, 4, 3]])  # one moving tag besides the base
    helical_arm.fit_tags([6, 30, 9], G[[0, 4, 3]], orientations=True)  # one full pose suffices
    with pytest.raises(FitError, match="at least 1 known tag"):
        helical_arm.fit_tags([6, 30], G[[0, 4]], orientations=True)
    with pytest.raises(FitError, match="base tag 6 is not in the capture"):
        helical_arm.fit_tags([7, 8, 9], G[1:4])
    with pytest.warns(UnknownTagWarning), pytest.raises(FitError, match="at least 2"):
        helical_arm.fit_tags([6, 7, 70, 71], G[:4])  # unknown ids do not count
    with pytest.raises(FitError, match="shape"):
        helical_arm.fit_tags([6, 7, 8], G[:2])
    with pytest.raises(FitError, match="more than once"):
        helical_arm.fit_tags([6, 7, 7], G[:3])
    with pytest.raises(FitError, match="frame"):
        helical_arm.fit_tags(helical_arm.tags.ids, G, frame="world")
    no_base = arm_with(
        {"markers": [{"id": 1, "actuator": "a", "s": 0.5}, {"id": 2, "actuator": "b", "s": 1.0}]}
    )
    with pytest.raises(FitError, match="base_transform"):
        no_base.fit_tags([1, 2], G[:2])


# --------------------------------------------------------------------------- with noise


def noisy(G, rng, sigma=0.01, angle=0.02):
    out = G.copy()
    out[:, :3, 3] += rng.normal(0, sigma, (len(G), 3))
    out[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, angle, (len(G), 3))).as_matrix() @ G[:, :3, :3]
    return out


def test_a_noisy_fit_is_never_worse_than_its_start(helical_arm):
    rng = np.random.default_rng(7)
    for trial in range(40):
        xi = helical_arm.equilibrium_twist(rng.uniform(0, 380e3, 3))
        T = random_camera(rng)
        poses = in_camera(T, noisy(helical_truth_poses(xi), rng))
        xi0 = xi if trial % 2 else helical_arm.equilibrium_twist(rng.uniform(0, 380e3, 3))
        fit = helical_arm.fit_tags(helical_arm.tags.ids, poses, xi0=xi0, orientations=bool(trial % 3 == 0))
        assert fit.rms <= rms_at(helical_arm, xi0, fit, helical_arm.tags.ids, poses) + 1e-12
        assert fit.rms == pytest.approx(
            rms_at(helical_arm, fit.twist, fit, helical_arm.tags.ids, poses), rel=1e-9
        )


def test_covariance_matches_the_scatter_of_noisy_fits(helical_arm):
    rng = np.random.default_rng(8)
    xi = helical_arm.equilibrium_twist([300e3, 0, 100e3])
    G = helical_truth_poses(xi)
    errors, covs = [], []
    for _ in range(60):
        fit = helical_arm.fit_tags(helical_arm.tags.ids, noisy(G, rng), frame="base", xi0=xi, robust=False)
        errors.append(fit.twist - xi)
        covs.append(fit.covariance)
    predicted = np.sqrt(np.diag(np.mean(covs, axis=0)))
    observed = np.sqrt(np.mean(np.square(errors), axis=0))
    np.testing.assert_allclose(observed / predicted, 1.0, atol=0.45)


# ------------------------------------------------------------------ camera extrinsic


def captures_of(helical_arm, T, twists, rng=None, drop=()):
    out = []
    for c, xi in enumerate(twists):
        G = helical_truth_poses(xi)
        if rng is not None:
            G = noisy(G, rng)
        keep = [k for k in range(8) if (c, k) not in drop]
        out.append(([helical_arm.tags.ids[k] for k in keep], in_camera(T, G)[keep]))
    return out


def rotation_error(T, truth):
    return np.linalg.norm(Rotation.from_matrix(T[:3, :3] @ truth[:3, :3].T).as_rotvec())


def test_estimate_base_transform_noiseless(helical_arm):
    rng = np.random.default_rng(9)
    T = random_camera(rng)
    twists = helical_arm.equilibrium_twist(rng.uniform(0, 380e3, (6, 3)))
    caps = captures_of(
        helical_arm, T, twists, drop={(1, 0), (2, 3), (2, 2), (2, 1), (2, 5), (2, 6)}
    )  # no base tag in 1, too few in 2
    est = estimate_base_transform(helical_arm, caps)
    np.testing.assert_allclose(est.transform, T, atol=1e-9)
    np.testing.assert_allclose(est.average, T, atol=1e-9)
    assert est.refined == (0, 1, 3, 4, 5) and np.all(np.isnan(est.twists[2]))
    np.testing.assert_allclose(est.twists[[0, 1, 3, 4, 5]], twists[[0, 1, 3, 4, 5]], atol=1e-9)
    assert helical_arm.estimate_base_transform(caps, refine=False).refined == ()


def test_estimate_base_transform_beats_a_single_base_tag(helical_arm):
    rng = np.random.default_rng(10)
    single_t, single_r, joint_t, joint_r = [], [], [], []
    for _ in range(4):
        T = random_camera(rng)
        twists = helical_arm.equilibrium_twist(rng.uniform(0, 380e3, (10, 3)))
        caps = captures_of(helical_arm, T, twists, rng)
        est = estimate_base_transform(helical_arm, caps)
        joint_t.append(np.linalg.norm(est.transform[:3, 3] - T[:3, 3]))
        joint_r.append(rotation_error(est.transform, T))
        for ids, poses in caps:
            one = helical_arm.fit_tags(ids, poses).base_transform  # the base tag of one capture
            single_t.append(np.linalg.norm(one[:3, 3] - T[:3, 3]))
            single_r.append(rotation_error(one, T))
    assert np.mean(joint_t) < 0.6 * np.mean(single_t)
    assert np.mean(joint_r) < 0.6 * np.mean(single_r)


def test_joint_refinement_with_orientations_beats_the_base_tag_average(helical_arm):
    # The base tag in one capture only: the average is that one noisy tag; the joint fit
    # also reads the other tags' orientations, which pin T once the twists are fitted.
    rng = np.random.default_rng(12)
    average, joint = [], []
    for _ in range(4):
        T = random_camera(rng)
        caps = captures_of(
            helical_arm,
            T,
            helical_arm.equilibrium_twist(rng.uniform(0, 380e3, (10, 3))),
            rng,
            drop={(c, 0) for c in range(1, 10)},
        )
        est = estimate_base_transform(helical_arm, caps, orientations=True)
        average.append(rotation_error(est.average, T) + np.linalg.norm(est.average[:3, 3] - T[:3, 3]))
        joint.append(rotation_error(est.transform, T) + np.linalg.norm(est.transform[:3, 3] - T[:3, 3]))
    assert np.mean(joint) < 0.5 * np.mean(average)


def test_estimate_base_transform_needs_a_base_tag(helical_arm):
    T = np.eye(4)
    caps = captures_of(helical_arm, T, [helical_arm.equilibrium_twist([0, 0, 0])], drop={(0, 0)})
    with pytest.raises(FitError, match="no capture holds the base tag 6"):
        estimate_base_transform(helical_arm, caps)
    est = estimate_base_transform(helical_arm, caps, initial=transform(p=[0.001, 0, 0]))
    assert np.all(np.isfinite(est.transform))
    with pytest.raises(FitError, match="pair"):
        estimate_base_transform(helical_arm, [np.eye(4)])


def test_no_warnings_on_clean_input(helical_arm):
    xi = helical_arm.equilibrium_twist([0, 200e3, 0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        helical_arm.fit_tags(helical_arm.tags.ids, helical_truth_poses(xi), frame="base")
