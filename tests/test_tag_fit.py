"""Tag layouts and the tag fit, against derivations that do not use the code under test:
tag poses built by hand with scipy.linalg.expm and scipy Rotation, captures synthesised in a
random camera frame from known twists, residuals recomputed here."""

import dataclasses
import math
import re
import warnings

import numpy as np
import pytest
import scipy.linalg
from helpers import hat, linear_muscle, transform
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from cctm_model import ArmModel
from cctm_model.estimation import (
    FitError,
    UnknownTagWarning,
    estimate_base_transform,
    fit_twist_to_positions,
)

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


# ------------------------------------------------- fit_twist_to_positions, the joint fit
# fit_twist_to_positions and the joint fit of estimate_base_transform, each against an
# independent reference: the backbone built by hand with scipy.linalg.expm, rotation errors by
# scipy's Rotation, and scipy's least_squares run here on the same cost from the truth; and
# every error message, which names the bad input. (docs/mutation.md, section fitting.)


def expm_pose(s, xi):
    return scipy.linalg.expm(s * hat(np.asarray(xi, dtype=float)))


def rotvec(R):
    return Rotation.from_matrix(R).as_rotvec()


def curved_twist(rng):
    """A helix of arm-like size: length ~0.4 m, bending and torsion up to ~2 rad."""
    return np.concatenate([[rng.uniform(0.3, 0.5)], rng.normal(0, 0.02, 2), rng.uniform(-2, 2, 3)])


def noisy_rotation(R, rng, angle):
    return R @ Rotation.from_rotvec(rng.normal(0, angle, 3)).as_matrix()


# ------------------------------------------------------------- fit_twist_to_positions

S = np.array([0.2, 0.4, 0.6, 0.8, 1.0])


def test_fit_to_positions_recovers_noiseless_helices():
    rng = np.random.default_rng(21)
    for _ in range(6):
        xi = curved_twist(rng)
        pts = np.array([expm_pose(s, xi)[:3, 3] for s in S])
        got = fit_twist_to_positions(list(S), pts.tolist(), list(xi + rng.normal(0, 0.1, 6)))
        np.testing.assert_allclose(got, xi, rtol=0, atol=1e-8)
    # numbers written as strings are numbers (numpy reads them so with dtype=float)
    got = fit_twist_to_positions(
        [f"{k:g}" for k in S], [[f"{c:.17g}" for c in row] for row in pts], xi + 0.05
    )
    np.testing.assert_allclose(got, xi, rtol=0, atol=1e-8)
    # s of any shape holding K values is read flat
    np.testing.assert_allclose(
        fit_twist_to_positions(S.reshape(-1, 1), pts, xi + 0.05), xi, rtol=0, atol=1e-8
    )


def reference_fit(s, pts, truth, rotations=None, weight=0.5):
    """scipy's least_squares on the same cost, by hand, from the truth (no bounds needed)."""

    def residual(x):
        g = [expm_pose(k, x) for k in s]
        r = [gk[:3, 3] - p for gk, p in zip(g, pts)]
        if rotations is not None:
            r += [weight * rotvec(Rk.T @ gk[:3, :3]) for gk, Rk in zip(g, rotations)]
        return np.concatenate(r)

    out = least_squares(residual, truth, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return out.x


@pytest.mark.parametrize("use_rotations, weight", [(False, 0.5), (True, 0.5), (True, 2.0)])
def test_fit_to_positions_is_the_least_squares_optimum_of_noisy_points(use_rotations, weight):
    rng = np.random.default_rng(22)
    xi = curved_twist(rng)
    g = np.array([expm_pose(s, xi) for s in S])
    pts = g[:, :3, 3] + rng.normal(0, 0.005, (S.size, 3))
    rotations = np.array([noisy_rotation(R, rng, 0.02) for R in g[:, :3, :3]]) if use_rotations else None
    want = reference_fit(S, pts, xi, rotations, weight)
    kwargs = {} if weight == 0.5 else {"rotation_weight": weight}
    got = fit_twist_to_positions(S, pts, xi + 0.05, rotations=rotations, **kwargs)
    np.testing.assert_allclose(got, want, rtol=0, atol=3e-6)
    if use_rotations:  # the orientations pull the answer: it is not the positions-only optimum
        assert np.max(np.abs(got - reference_fit(S, pts, xi))) > 1e-4


def test_fit_to_positions_options_change_the_answer():
    rng = np.random.default_rng(23)
    xi = curved_twist(rng)
    pts = np.array([expm_pose(s, xi)[:3, 3] for s in S]) + rng.normal(0, 0.005, (S.size, 3))
    xi0 = xi + 0.3
    full = fit_twist_to_positions(S, pts, xi0)
    np.testing.assert_allclose(full, reference_fit(S, pts, xi), rtol=0, atol=3e-6)
    # a budget of 4 evaluations stops far from the optimum (the best point so far is kept)
    early = fit_twist_to_positions(S, pts, xi0, max_evaluations=4)
    assert np.all(np.isfinite(early)) and np.max(np.abs(early - full)) > 1e-3
    # a loose tolerance stops short too
    loose = fit_twist_to_positions(S, pts, xi0, tolerance=1e-2)
    assert np.max(np.abs(loose - full)) > 1e-6


def test_fit_to_positions_resets_only_the_blind_direction_of_a_straight_backbone():
    xi = np.array([0.42, 0.0, 0.0, 0.7, 0.0, 0.0])  # straight: wx leaves no trace in positions
    s = np.array([0.5, 1.0])
    pts = np.array([expm_pose(k, xi)[:3, 3] for k in s])
    xi0 = np.array([0.40, 0.01, 0.0, -0.3, 0.0, 0.0])
    got = fit_twist_to_positions(s, pts, xi0)
    np.testing.assert_allclose(got[[0, 1, 2, 4, 5]], xi[[0, 1, 2, 4, 5]], atol=1e-8)
    assert got[3] == pytest.approx(-0.3, abs=1e-9)
    # with blind_ratio 0 nothing counts as blind, and the solver's own wx stays
    free = fit_twist_to_positions(s, pts, xi0, blind_ratio=0.0)
    np.testing.assert_allclose(free[[0, 1, 2, 4, 5]], xi[[0, 1, 2, 4, 5]], atol=1e-8)


def test_fit_to_positions_keeps_rotation_rates_below_the_sampling_limit():
    """Points at s = 0.5, 0.75 and 1 (largest gap 0.5, from the base): |w_i| stays below
    0.999 pi / 0.5, widened to 1.5 |xi0_w| when that is more."""
    s = np.array([0.5, 0.75, 1.0])
    limit = 0.999 * np.pi / 0.5
    xi = np.array([0.4, 0.0, 0.0, 0.0, 0.0, 7.0])  # faster than the limit
    pts = np.array([expm_pose(k, xi)[:3, 3] for k in s])
    for w0 in (0.5, 3.0):
        bounded = fit_twist_to_positions(s, pts, np.array([0.4, 0, 0, 0, 0, w0]))
        assert bounded[5] == pytest.approx(limit, rel=1e-12)  # held at the bound
        assert np.all(np.abs(bounded[3:]) <= limit * (1 + 1e-12))
    # a start of 6 (below the limit, but 1.5 x 6 = 9 beyond the truth) lets the truth in
    np.testing.assert_allclose(
        fit_twist_to_positions(s, pts, np.array([0.4, 0, 0, 0, 0, 6.0])), xi, atol=1e-8
    )


def test_fit_to_positions_error_messages_name_the_input():
    cases = [
        (
            ([0.5, 1.0], np.zeros((3, 3)), np.zeros(6)),
            {},
            "positions must have shape (2, 3) to match s, got (3, 3)",
        ),
        (([0.5, 1.0], np.zeros(6), np.zeros(6)), {}, "positions must have shape (2, 3) to match s, got (6,)"),
        (
            ([0.5, 1.0], np.zeros((2, 2)), np.zeros(6)),
            {},
            "positions must have shape (2, 3) to match s, got (2, 2)",
        ),
        (([0.5, 1.0], np.zeros((2, 3)), np.zeros(5)), {}, "xi0 must have 6 components, got 5"),
        (([0.5, np.nan], np.zeros((2, 3)), np.zeros(6)), {}, "s, positions and xi0 must be finite"),
        (([0.5, 1.0], np.full((2, 3), np.inf), np.zeros(6)), {}, "s, positions and xi0 must be finite"),
        (([0.5, 1.0], np.zeros((2, 3)), [0, 0, 0, 0, 0, np.nan]), {}, "s, positions and xi0 must be finite"),
        (([0.5, 1.5], np.zeros((2, 3)), np.zeros(6)), {}, "arc positions must lie in [0, 1], got [0.5, 1.5]"),
        (
            ([-0.5, 1.0], np.zeros((2, 3)), np.zeros(6)),
            {},
            "arc positions must lie in [0, 1], got [-0.5, 1.0]",
        ),
        (
            ([0.0, 1.0], np.zeros((2, 3)), np.zeros(6)),
            {},
            "need at least two points with s > 0 to fit a twist, got 1",
        ),
        (
            ([0.5, 1.0], np.zeros((2, 3)), np.zeros(6)),
            {"rotations": np.zeros((1, 3, 3))},
            "rotations must be finite with shape (2, 3, 3), got (1, 3, 3)",
        ),
        (
            ([0.5, 1.0], np.zeros((2, 3)), np.zeros(6)),
            {"rotations": np.full((2, 3, 3), np.nan)},
            "rotations must be finite with shape (2, 3, 3), got (2, 3, 3)",
        ),
    ]
    for args, kwargs, message in cases:
        with pytest.raises(FitError, match="^" + re.escape(message) + "$"):
            fit_twist_to_positions(*args, **kwargs)
    # the limits themselves are arc positions, and two points with s > 0 are enough
    pts = np.array([expm_pose(k, [0.4, 0, 0, 0, 1, 0])[:3, 3] for k in (0.0, 0.5, 1.0)])
    np.testing.assert_allclose(
        fit_twist_to_positions([0.0, 0.5, 1.0], pts, [0.4, 0, 0, 0, 0.9, 0]), [0.4, 0, 0, 0, 1, 0], atol=1e-3
    )


# ------------------------------------------------------------ estimate_base_transform


def helical_without_base_tag(helical_arm):
    spec = helical_arm.spec
    return ArmModel(dataclasses.replace(spec, tags=dataclasses.replace(spec.tags, base=None)))


def tag_pose(arm, j, xi):
    return expm_pose(arm.tags.markers[j].s, xi) @ arm.tag_mounts[j]


def make_captures(arm, T, twists, keep, rng):
    """Noisy captures in the camera frame (1 mm, 10 mrad) of the layout tags ``keep[c]``."""
    out = []
    for xi, rows in zip(twists, keep):
        poses = []
        for j in rows:
            G = tag_pose(arm, j, xi)
            G[:3, :3] = noisy_rotation(G[:3, :3], rng, 0.01)
            G[:3, 3] += rng.normal(0, 0.001, 3)
            poses.append(np.linalg.inv(T) @ G)
        out.append(([arm.tags.markers[j].id for j in rows], np.array(poses)))
    return out


def reference_joint_fit(arm, captures, refined, T0, twists0, orientations, weight=0.5):
    """The joint cost written out: every s = 0 tag of every capture, the other tags of the
    refined captures; positions, plus the orientation of the base tag (all tags with
    ``orientations``) times weight. Solved by scipy from the truth, T = exp(r) R0, t."""
    s_all = np.array([m.s for m in arm.tags.markers])
    base = None if arm.tags.base is None else arm.tags.index(arm.tags.base)
    obs = []
    for c, (ids, poses) in enumerate(captures):
        for tag_id, M in zip(ids, poses):
            j = arm.tags.index(tag_id)
            if s_all[j] == 0 or c in refined:
                obs.append((c, j, M, orientations or j == base))

    def unpack(x):
        T = transform(Rotation.from_rotvec(x[:3]).as_matrix() @ T0[:3, :3], T0[:3, 3] + x[3:6])
        X = {c: x[6 + 6 * k : 12 + 6 * k] for k, c in enumerate(refined)}
        return T, X

    def residual(x):
        T, X = unpack(x)
        pos, rot = [], []
        for c, j, M, with_rotation in obs:
            g = tag_pose(arm, j, X.get(c, np.zeros(6)))
            Q = T @ M
            pos.append(g[:3, 3] - Q[:3, 3])
            if with_rotation:
                rot.append(weight * rotvec(Q[:3, :3].T @ g[:3, :3]))
        return np.concatenate(pos + rot)

    x0 = np.concatenate([np.zeros(6)] + [twists0[c] for c in refined])
    out = least_squares(residual, x0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    T, X = unpack(out.x)
    pos = residual(out.x)[: 3 * len(obs)].reshape(-1, 3)
    return T, X, float(np.sqrt(np.mean(np.sum(pos**2, axis=1))))


ALL = list(range(8))  # layout order: 6 7 8 9 (m3, s = 0 .. 0.855), 30 31 32 33 (m2)


@pytest.mark.parametrize(
    "kind",
    ["base tag", "base tag, orientations", "no base tag"],
)
def test_the_joint_fit_is_the_optimum_of_the_joint_cost(helical_arm, kind):
    rng = np.random.default_rng({"base tag": 31, "base tag, orientations": 32, "no base tag": 33}[kind])
    arm = helical_without_base_tag(helical_arm) if kind == "no base tag" else helical_arm
    orientations = kind == "base tag, orientations"
    T = transform(Rotation.random(random_state=7).as_matrix(), [0.3, -0.2, 0.5])
    twists = helical_arm.equilibrium_twist(rng.uniform(0, 380e3, (5, 3)))
    keep = [
        ALL,
        [0, 1, 2, 4, 6],  # two s = 0 tags and three others
        [0, 2, 7],  # the base tag and exactly two others
        [0, 4, 5],  # the base tag and one other: a twist only with orientations
        [1, 2, 3, 5, 6, 7],  # no base tag
    ]
    captures = make_captures(arm, T, twists, keep, rng)
    initial = (
        None
        if arm.tags.base is not None
        else transform(T[:3, :3] @ Rotation.from_rotvec([0.02, -0.01, 0.03]).as_matrix(), T[:3, 3] + 0.01)
    )
    est = estimate_base_transform(arm, captures, orientations=orientations, initial=initial)
    refined = (0, 1, 2, 3, 4) if orientations else (0, 1, 2, 4)
    assert est.refined == refined
    assert est.twists.shape == (5, 6) and np.all(
        np.isnan(est.twists[[c for c in range(5) if c not in refined]])
    )
    want_T, want_X, want_rms = reference_joint_fit(arm, captures, refined, T, twists, orientations)
    if initial is None:
        np.testing.assert_allclose(est.transform, want_T, rtol=0, atol=1e-7)
        for c in refined:
            if c == 2 and not orientations:
                # two tags besides the base tag: 6 residuals for its 6 unknowns, a nearly flat
                # valley in which only the cost is pinned (the RMS, checked below, to 1e-6)
                continue
            np.testing.assert_allclose(est.twists[c], want_X[c], rtol=0, atol=1e-5, err_msg=f"capture {c}")
    # (without a base tag and orientations the cost has a valley: T and the twists trade off
    # at the same cost, and only the optimal cost is unique)
    assert est.rms == pytest.approx(want_rms, rel=1e-6)
    # the joint fit moved away from where it started
    start = est.average if initial is None else initial
    assert np.max(np.abs(est.transform - start)) > 1e-5


def test_without_refinement_the_estimate_is_the_average(helical_arm):
    rng = np.random.default_rng(34)
    T = transform(Rotation.random(random_state=8).as_matrix(), [0.1, 0.2, 0.3])
    twists = helical_arm.equilibrium_twist(rng.uniform(0, 380e3, (3, 3)))
    captures = make_captures(helical_arm, T, twists, [ALL, ALL, [1, 2, 3]], rng)
    est = estimate_base_transform(helical_arm, captures, refine=False)
    singles = [helical_arm.tag_mounts[0] @ np.linalg.inv(poses[0]) for _, poses in captures[:2]]
    np.testing.assert_allclose(est.average[:3, 3], np.mean([g[:3, 3] for g in singles], axis=0), atol=1e-12)
    np.testing.assert_array_equal(est.transform, est.average)
    assert est.twists.shape == (3, 6) and np.all(np.isnan(est.twists))
    assert np.isnan(est.rms) and est.refined == ()


def test_estimate_base_transform_error_messages(helical_arm):
    plain = ArmModel.from_dict(
        {
            "name": "plain",
            "muscle": linear_muscle(),
            "actuators": [
                {"name": "a", "radius": 0.02, "angle": 0.0},
                {"name": "b", "radius": 0.02, "angle": 3.0},
            ],
        }
    )
    with pytest.raises(
        FitError,
        match=re.escape(f"arm {plain.name!r} has no tag layout (no 'tags:' section in its arm file)"),
    ):
        estimate_base_transform(plain, [])
    with pytest.raises(FitError, match="^estimate_base_transform needs at least one capture$"):
        estimate_base_transform(helical_arm, [])
    good = (helical_arm.tags.ids, np.array([tag_pose(helical_arm, j, np.zeros(6)) for j in ALL]))
    with pytest.raises(
        FitError,
        match=re.escape("captures[1] poses must have shape (2, 4, 4) to match the ids, got (1, 4, 4)"),
    ):
        estimate_base_transform(helical_arm, [good, ([6, 7], np.eye(4)[None])])
    with pytest.raises(FitError, match=re.escape("captures[0] poses must be finite")):
        estimate_base_transform(helical_arm, [([6], np.full((1, 4, 4), np.nan))])
    with pytest.raises(
        FitError, match=re.escape("initial must be a finite (4, 4) transform, got shape (3, 3)")
    ):
        estimate_base_transform(helical_arm, [good], initial=np.eye(3))
    with pytest.raises(
        FitError, match=re.escape("initial must be a rigid transform (its rotation is not orthonormal)")
    ):
        estimate_base_transform(helical_arm, [good], initial=2 * np.eye(4))
    nobase = helical_without_base_tag(helical_arm)
    with pytest.raises(
        FitError,
        match=re.escape(
            f"arm {nobase.name!r} has no base tag in its layout ('tags.base'); pass an initial transform"
        ),
    ):
        estimate_base_transform(nobase, [good])


# ------------------------------------------------------- inputs of fit_twist_to_positions


def test_fit_to_positions_reads_xi0_and_rotations_as_it_reads_the_points():
    """Any shape holding six numbers is xi0, and numbers written as strings are numbers, for
    xi0 and the rotations as for s and the points."""
    rng = np.random.default_rng(24)
    xi = curved_twist(rng)
    g = np.array([expm_pose(s, xi) for s in S])
    pts = g[:, :3, 3] + rng.normal(0, 0.002, (S.size, 3))
    rotations = np.array([noisy_rotation(R, rng, 0.01) for R in g[:, :3, :3]])
    xi0 = xi + 0.05
    want = fit_twist_to_positions(S, pts, xi0, rotations=rotations)
    np.testing.assert_array_equal(
        fit_twist_to_positions(S, pts, xi0.reshape(1, 6), rotations=rotations), want
    )
    text = [f"{c:.17g}" for c in xi0]
    np.testing.assert_array_equal(fit_twist_to_positions(S, pts, text, rotations=rotations), want)
    rotations_text = [[[f"{c:.17g}" for c in row] for row in R] for R in rotations]
    np.testing.assert_array_equal(fit_twist_to_positions(S, pts, xi0, rotations=rotations_text), want)


# ----------------------------------------------------------------------------- fit_tags


def arm_with_tags(s_values):
    """A spatial arm with one tag per arc position on m1 (ids 10, 11, ...), 1 cm above it."""
    actuators = [{"name": f"m{k + 1}", "radius": 0.02, "angle": 2.0943951023931953 * k} for k in range(3)]
    markers = [{"id": 10 + k, "actuator": "m1", "s": s} for k, s in enumerate(s_values)]
    tags = {"offset": {"xyz": [0.0, 0.0, 0.01], "rpy": [0.0, 0.0, 0.0]}, "markers": markers}
    return ArmModel.from_dict(
        {"name": "tagged", "muscle": linear_muscle(), "actuators": actuators, "tags": tags}
    )


def tags_at(arm, xi):
    """Ids and noiseless base-frame poses exp(s xi) g_mount of every tag of the layout."""
    markers = arm.tags.markers
    return [m.id for m in markers], np.array(
        [expm_pose(m.s, xi) @ arm.tag_mounts[j] for j, m in enumerate(markers)]
    )


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_fit_tags_keeps_rotation_rates_below_the_sampling_limit_of_the_tags_used(sign):
    """Tags at s = 0.5, 0.75, 1 (largest gap 0.5, from the base): a bending rate of 7 rad is
    beyond 0.999 pi / 0.5, and the fit is held at that bound; 5 rad is below it and found
    exactly. With a fourth tag at s = 0.25 that is an outlier and dropped, the limit of the
    tags left applies."""
    limit = 0.999 * np.pi / 0.5
    three = arm_with_tags([0.5, 0.75, 1.0])
    fast = np.array([0.4, 0.0, 0.0, 0.0, 0.0, 7.0 * sign])
    held = three.fit_tags(*tags_at(three, fast), frame="base", robust=False)
    assert held.twist[5] == pytest.approx(sign * limit, rel=1e-12)
    assert np.all(np.abs(held.twist[3:]) <= limit * (1 + 1e-12))
    slow = np.array([0.4, 0.0, 0.0, 0.0, 0.0, 5.0 * sign])
    np.testing.assert_allclose(
        three.fit_tags(*tags_at(three, slow), frame="base", robust=False).twist, slow, atol=1e-9
    )

    four = arm_with_tags([0.25, 0.5, 0.75, 1.0])
    ids, poses = tags_at(four, fast)
    poses[0, :3, 3] += 0.1
    dropped = four.fit_tags(ids, poses, frame="base")
    assert dropped.outliers == (10,) and dropped.used == (11, 12, 13)
    assert dropped.twist[5] == pytest.approx(sign * limit, rel=1e-12)


def reference_tag_fit(arm, ids, poses, truth, orientations, weight):
    """scipy's least_squares on the plain (not robust) cost of fit_tags, written out with
    scipy's expm and Rotation, from the truth."""
    rows = [arm.tags.index(i) for i in ids]

    def residual(x):
        g = [expm_pose(arm.tags.markers[j].s, x) @ arm.tag_mounts[j] for j in rows]
        r = [gk[:3, 3] - Q[:3, 3] for gk, Q in zip(g, poses)]
        if orientations:
            r += [weight * rotvec(Q[:3, :3].T @ gk[:3, :3]) for gk, Q in zip(g, poses)]
        return np.concatenate(r)

    return least_squares(residual, truth, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15).x


def noisy_capture(arm, xi, rng, position=0.002, angle=0.02):
    ids, poses = tags_at(arm, xi)
    for Q in poses:
        Q[:3, :3] = noisy_rotation(Q[:3, :3], rng, angle)
        Q[:3, 3] += rng.normal(0, position, 3)
    return ids, poses


def central_jacobian(f, x, h=1e-6):
    """(m, 6) central differences of f at the twist x (the tests' own, built on expm)."""
    return np.stack([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(6)], axis=1)


def capture_with_an_outlier(seed):
    """Five tags (ids 10..14) on a curved arm, 2 mm / 20 mrad noise, tag 11 10 cm off."""
    rng = np.random.default_rng(seed)
    arm = arm_with_tags([0.2, 0.4, 0.6, 0.8, 1.0])
    xi = curved_twist(rng)
    ids, poses = noisy_capture(arm, xi, rng)
    poses[1, :3, 3] += 0.1
    return arm, xi, ids, poses


@pytest.mark.parametrize("orientations, weight", [(False, 0.5), (True, 0.5), (True, 2.0)])
def test_fit_tags_is_the_least_squares_optimum_of_the_capture(orientations, weight):
    rng = np.random.default_rng({(False, 0.5): 41, (True, 0.5): 42, (True, 2.0): 43}[(orientations, weight)])
    arm = arm_with_tags([0.2, 0.4, 0.6, 0.8, 1.0])
    xi = curved_twist(rng)
    ids, poses = noisy_capture(arm, xi, rng)
    fit = arm.fit_tags(
        ids, poses, frame="base", robust=False, orientations=orientations, rotation_weight=weight
    )
    np.testing.assert_allclose(
        fit.twist, reference_tag_fit(arm, ids, poses, xi, orientations, weight), rtol=0, atol=1e-7
    )
    if orientations:  # the orientations pull the answer: it is not the positions-only optimum
        assert np.max(np.abs(fit.twist - reference_tag_fit(arm, ids, poses, xi, False, weight))) > 1e-4


def test_fit_tags_budget_and_tolerance_change_the_answer():
    rng = np.random.default_rng(44)
    arm = arm_with_tags([0.2, 0.4, 0.6, 0.8, 1.0])
    xi = curved_twist(rng)
    ids, poses = noisy_capture(arm, xi, rng, position=0.01)
    kwargs = {"frame": "base", "xi0": xi + 0.3}
    full = arm.fit_tags(ids, poses, **kwargs)
    for options in ({"max_evaluations": 2}, {"tolerance": 1e-1}):
        short = arm.fit_tags(ids, poses, **kwargs, **options)
        assert np.all(np.isfinite(short.twist)) and short.rms > full.rms * (1 + 1e-9), options


def test_the_robust_cost_is_scipys_soft_l1_cost():
    """robust_cost ranks the robust starts: the cost scipy's least_squares reports for loss
    soft_l1 with f_scale, for residuals that do not depend on x."""
    from cctm_model.estimation.levenberg_marquardt import robust_cost

    rng = np.random.default_rng(45)
    for scale in (0.01, 0.3, 2.0):
        r = rng.normal(0, 1, 12) * scale * rng.uniform(0.1, 10)
        out = least_squares(lambda x, r=r: r + 0.0 * x[0], [0.0], loss="soft_l1", f_scale=scale, max_nfev=1)
        assert robust_cost(r, scale) == pytest.approx(out.cost, rel=1e-12)


def test_fit_tags_base_transform_is_read_as_a_rigid_transform(helical_arm):
    """A camera -> base transform given as nested lists of integers is a float transform; one
    whose rotation is orthonormal to 1e-7 (printed with 7 decimals) is rigid; one scaled by
    1.01 is not."""
    arm = helical_arm
    xi = arm.equilibrium_twist([90e3, 150e3, 60e3])
    rows = [1, 2, 3, 5, 6, 7]
    ids = [arm.tags.markers[j].id for j in rows]
    poses = np.array([tag_pose(arm, j, xi) for j in rows])
    T = np.eye(4, dtype=int).tolist()
    fit = arm.fit_tags(ids, poses, base_transform=T)
    assert fit.base_transform.dtype == np.float64
    np.testing.assert_array_equal(fit.base_transform, np.eye(4))
    R = Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix()
    printed = transform(np.round(R, 7), [0.0, 0.0, 0.0])
    assert (
        np.max(np.abs(printed[:3, :3].T @ printed[:3, :3] - np.eye(3))) > 1e-8
    )  # beyond numpy's default atol
    camera = np.linalg.inv(printed) @ poses
    np.testing.assert_allclose(arm.fit_tags(ids, camera, base_transform=printed).twist, xi, atol=1e-5)
    scaled = transform(1.01 * R, [0.0, 0.0, 0.0])
    with pytest.raises(
        FitError,
        match=re.escape("base_transform must be a rigid transform (its rotation is not orthonormal)"),
    ):
        arm.fit_tags(ids, camera, base_transform=scaled)


def test_fit_to_positions_resets_the_directions_below_blind_ratio_of_the_best_seen():
    """blind_ratio is relative to the largest singular value of the residual's Jacobian at
    the optimum: the directions below it go back to xi0, the others keep the optimum. Checked
    against the optimum of scipy's least_squares and that Jacobian, built here with expm, with
    the cut above the second singular value (one direction kept) and between the third and
    the second (two kept)."""
    rng = np.random.default_rng(25)
    xi = curved_twist(rng)
    pts = np.array([expm_pose(s, xi)[:3, 3] for s in S]) + rng.normal(0, 0.002, (S.size, 3))
    optimum = reference_fit(S, pts, xi)

    def residual(x):
        return np.concatenate([expm_pose(s, x)[:3, 3] - p for s, p in zip(S, pts)])

    jac = central_jacobian(residual, optimum)
    _, sv, vt = np.linalg.svd(jac)
    assert sv[0] > 1.2 and sv[1] / sv[0] < 0.9 and sv[2] / sv[1] > 0.98  # the shape the cases below rely on
    xi0 = xi + 0.05
    for kept, ratio in ((1, 1.0), (2, 0.5 * (sv[1] + sv[2]) / sv[0])):
        seen = vt[:kept]
        want = xi0 + seen.T @ (seen @ (optimum - xi0))
        np.testing.assert_allclose(
            fit_twist_to_positions(S, pts, xi0, blind_ratio=ratio),
            want,
            rtol=0,
            atol=1e-7,
            err_msg=f"{kept} kept",
        )


def test_a_fit_without_budget_is_the_farthest_tags_own_twist(helical_arm):
    """One evaluation per start: the answer is the best start, and for a capture of the helical
    arm (1 mm, 10 mrad noise) that is the twist of the farthest tag's own pose, log(Q
    g_mount^-1) / s on the branch nearest the rest twist's (the arm turns more than half a
    turn there: scipy's principal logm would be another twist); for a noiseless capture it is
    the truth."""
    from cctm_model.lie.se3 import se3_log_near

    arm = helical_arm
    rng = np.random.default_rng(46)
    xi = arm.equilibrium_twist([90e3, 150e3, 60e3])
    rest = arm.equilibrium_twist(np.zeros(3))
    rows = [1, 2, 3, 5, 6, 7]  # every tag but the two at s = 0; 3 and 7 (ids 9, 33) are the farthest
    ids = [arm.tags.markers[j].id for j in rows]
    exact = np.array([tag_pose(arm, j, xi) for j in rows])
    fit = arm.fit_tags(ids, exact, frame="base", robust=False, max_evaluations=1)
    np.testing.assert_allclose(fit.twist, xi, rtol=0, atol=1e-9)
    noisy = exact.copy()
    for Q in noisy:
        Q[:3, :3] = noisy_rotation(Q[:3, :3], rng, 0.01)
        Q[:3, 3] += rng.normal(0, 0.001, 3)
    s = arm.tags.markers[3].s
    own = se3_log_near(noisy[2] @ np.linalg.inv(arm.tag_mounts[3]), rest * s) / s
    assert abs(own[3] * s) > np.pi  # beyond the principal branch
    fit = arm.fit_tags(ids, noisy, frame="base", robust=False, max_evaluations=1)
    np.testing.assert_allclose(fit.twist, own, rtol=0, atol=1e-12)


def test_fit_tags_error_messages_name_the_input(helical_arm):
    arm = helical_arm
    xi = arm.equilibrium_twist([90e3, 150e3, 60e3])
    ids = arm.tags.ids
    poses = np.array([tag_pose(arm, j, xi) for j in ALL])
    cases = [
        ((ids, poses[:3]), {}, "poses must have shape (8, 4, 4) to match the ids, got (3, 4, 4)"),
        ((ids, np.full((8, 4, 4), np.nan)), {}, "poses must be finite"),
        ((ids, poses), {"xi0": np.zeros(5)}, "xi0 must be 6 finite numbers, got [0.0, 0.0, 0.0, 0.0, 0.0]"),
        (
            (ids, poses),
            {"xi0": [0, 0, 0, 0, 0, np.inf]},
            "xi0 must be 6 finite numbers, got [0.0, 0.0, 0.0, 0.0, 0.0, inf]",
        ),
        ((ids, poses), {"frame": "world"}, "frame must be 'camera' or 'base', got 'world'"),
        (
            (ids, poses),
            {"base_transform": np.eye(3)},
            "base_transform must be a finite (4, 4) transform, got shape (3, 3)",
        ),
        (
            ([7, 8], poses[[1, 2]]),
            {},
            "the base tag 6 is not in the capture (ids: [7, 8]), so the camera frame cannot be aligned; "
            "pass base_transform",
        ),
        (
            ([6, 7, 30], poses[[0, 1, 4]]),
            {},
            "a twist from tag positions needs at least 2 known tag(s) with s > 0 besides the base tag, "
            "got 1 (ids [6, 7, 30])",
        ),
        (
            ([6, 30], poses[[0, 4]]),
            {"orientations": True},
            "a twist from tag positions and orientations needs at least 1 known tag(s) with s > 0 "
            "besides the base tag, got 0 (ids [6, 30])",
        ),
    ]
    for args, kwargs, message in cases:
        with pytest.raises(FitError, match="^" + re.escape(message) + "$"):
            arm.fit_tags(*args, **kwargs)
    nobase = helical_without_base_tag(helical_arm)
    with pytest.raises(
        FitError,
        match="^"
        + re.escape(
            f"arm {nobase.name!r}: poses in the camera frame need a base_transform, or a base tag in the "
            "layout ('tags.base')"
        )
        + "$",
    ):
        nobase.fit_tags(ids, poses)
    # positions alone need two tags with s > 0; with orientations one is enough
    assert np.all(np.isfinite(arm.fit_tags([6, 7, 30], poses[[0, 1, 4]], orientations=True).twist))


def test_fit_tags_defaults_and_the_forms_of_xi0():
    """Defaults: positions only, robust, 600 evaluations. xi0 of any shape holding six
    numbers, or written as strings, is the same start."""
    arm, xi, ids, poses = capture_with_an_outlier(47)
    default = arm.fit_tags(ids, poses, frame="base")
    explicit = arm.fit_tags(ids, poses, frame="base", orientations=False, robust=True, max_evaluations=600)
    np.testing.assert_array_equal(default.twist, explicit.twist)
    assert default.outliers == (11,)
    np.testing.assert_allclose(
        default.twist,
        reference_tag_fit(arm, [10, 12, 13, 14], poses[[0, 2, 3, 4]], xi, False, 0.5),
        atol=1e-7,
    )
    xi0 = xi + 0.02
    want = arm.fit_tags(ids, poses, frame="base", xi0=xi0, blind_ratio=1.0).twist
    for form in (xi0.reshape(2, 3), [f"{c:.17g}" for c in xi0]):
        np.testing.assert_array_equal(
            arm.fit_tags(ids, poses, frame="base", xi0=form, blind_ratio=1.0).twist, want
        )


def test_the_base_tag_aligns_the_camera_wherever_it_is_listed():
    """A layout whose base tag (s = 0) comes last: the camera frame is aligned by that tag."""
    arm = ArmModel.from_dict(
        {
            "name": "base_last",
            "muscle": linear_muscle(),
            "actuators": [
                {"name": f"m{k + 1}", "radius": 0.02, "angle": 2.0943951023931953 * k} for k in range(3)
            ],
            "tags": {
                "offset": {"xyz": [0.0, 0.0, 0.01], "rpy": [0.0, 0.0, 0.0]},
                "base": 5,
                "markers": [{"id": 10 + k, "actuator": "m1", "s": s} for k, s in enumerate([0.5, 0.75, 1.0])]
                + [{"id": 5, "actuator": "m2", "s": 0.0}],
            },
        }
    )
    xi = np.array([0.41, 0.0, 0.0, 0.3, -0.8, 1.1])
    T = transform(Rotation.from_rotvec([0.2, -0.4, 0.3]).as_matrix(), [0.1, -0.2, 0.6])  # camera -> base
    ids, poses = tags_at(arm, xi)
    fit = arm.fit_tags(ids, np.linalg.inv(T) @ poses)
    np.testing.assert_allclose(fit.base_transform, T, atol=1e-12)
    np.testing.assert_allclose(fit.twist, xi, atol=1e-9)
    assert fit.ids == (10, 11, 12, 5) and fit.used == (10, 11, 12)
    # the base tag's own residual: its aligned pose against its predicted one, 0 by construction
    assert fit.residuals[3] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(fit.residuals[:3], 0.0, atol=1e-9)


def test_the_robust_fit_drops_outliers_only_while_enough_tags_are_left(helical_arm):
    """Base frame, the helical arm (positions: two tags with s > 0 needed). With an outlier
    threshold of 0 every tag is an outlier: the worst is dropped, one at a time, until exactly
    two with s > 0 are left (which the fit then meets to ~1e-12 m, not exactly). A tag with s > 0
    off by 10 cm stays when it is one of the last two; an s = 0 tag off is dropped whatever is
    left."""
    arm = helical_arm
    rng = np.random.default_rng(48)
    xi = arm.equilibrium_twist([90e3, 150e3, 60e3])
    s_of = {m.id: m.s for m in arm.tags.markers}

    def capture(ids, offsets, noise=0.0):
        poses = np.array([tag_pose(arm, arm.tags.index(i), xi) for i in ids])
        moving = [k for k, i in enumerate(ids) if s_of[i] > 0]  # s = 0 tags: exact (residual 0)
        poses[moving, :3, 3] += rng.normal(0, noise, (len(moving), 3))
        for i, off in offsets.items():
            poses[ids.index(i), :3, 3] += [0.0, off, 0.0]
        return poses

    ids = arm.tags.ids
    fit = arm.fit_tags(ids, capture(ids, {}, noise=0.001), frame="base", outlier_threshold=0.0)
    assert sum(s_of[i] > 0 for i in fit.used) == 2 and len(fit.outliers) == 4
    assert {6, 30} <= set(fit.used)  # residual 0: never the worst, and not counted as s > 0
    fit = arm.fit_tags([7, 8], capture([7, 8], {8: 0.1}), frame="base")
    assert fit.outliers == () and fit.used == (7, 8)
    fit = arm.fit_tags([30, 7, 8], capture([30, 7, 8], {30: 0.1}), frame="base")
    assert fit.outliers == (30,) and fit.used == (7, 8)
    np.testing.assert_allclose(fit.twist, xi, atol=1e-9)


def test_each_start_is_what_fit_tags_documents(helical_arm):
    """One evaluation per start, so the answer is the best start (lowest position RMS) as it
    is. Each case makes one start exact and spoils the farthest tags' orientations (0.3 rad;
    positions exact), so the start from their own pose is wrong: the rest twist (all
    pressures at the lower limit), the straight untwisted arm of the rest length, and the
    farthest tag's pose taken on the branch nearest xi0 when xi0 is given."""
    arm = helical_arm
    rows = [1, 2, 3, 5, 6, 7]
    ids = [arm.tags.markers[j].id for j in rows]
    rest = arm.equilibrium_twist(np.full(3, arm.pressure_limits[0]))

    def capture(xi, spoil=True):
        poses = np.array([tag_pose(arm, j, xi) for j in rows])
        if spoil:
            for k in (2, 5):  # tags 9 and 33, s = 0.855
                poses[k, :3, :3] = poses[k, :3, :3] @ Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix()
        return poses

    fit = arm.fit_tags(ids, capture(rest), frame="base", robust=False, max_evaluations=1)
    np.testing.assert_allclose(fit.twist, rest, rtol=0, atol=1e-12)
    straight = np.array([np.linalg.norm(rest[:3]), 0, 0, 0, 0, 0])
    fit = arm.fit_tags(ids, capture(straight), frame="base", robust=False, max_evaluations=1)
    np.testing.assert_allclose(fit.twist, straight, rtol=0, atol=1e-12)
    # a torsion of +2 rad: its farthest tag turns +1.7 rad about the backbone, the rest twist's
    # -3.85 rad; the branch nearest the rest's would be 1.7 - 2 pi
    xi = rest.copy()
    xi[3] = 2.0
    fit = arm.fit_tags(
        ids, capture(xi, spoil=False), frame="base", robust=False, xi0=xi + 0.01, max_evaluations=1
    )
    np.testing.assert_allclose(fit.twist, xi, rtol=0, atol=1e-9)


def test_the_joint_fit_spends_only_its_budget(helical_arm):
    """max_evaluations=1: scipy evaluates the start and stops there, unconverged, so the
    estimate is the average, with each capture's own fit as its twist, and says why."""
    rng = np.random.default_rng(35)
    T = transform(Rotation.random(random_state=9).as_matrix(), [0.2, 0.1, 0.4])
    twists = helical_arm.equilibrium_twist(rng.uniform(0, 380e3, (3, 3)))
    captures = make_captures(helical_arm, T, twists, [ALL, ALL, ALL], rng)
    full = estimate_base_transform(helical_arm, captures)
    assert np.max(np.abs(full.transform - full.average)) > 1e-5
    est = estimate_base_transform(helical_arm, captures, max_evaluations=1)
    np.testing.assert_array_equal(est.transform, est.average)
    assert not est.kept and "did not converge" in est.note and est.iterations <= 3
    for c, (ids, poses) in enumerate(captures):
        # the twists at the average: each capture's own plain least squares there (to the
        # solvers' tolerance: the joint problem's twists are refitted with T fixed)
        own = helical_arm.fit_tags(ids, poses, base_transform=est.average, robust=False)
        np.testing.assert_allclose(est.twists[c], own.twist, rtol=0, atol=1e-8)


def test_the_covariance_is_over_the_tags_used():
    """After an outlier is dropped, the covariance is (r.r / dof) (J^T J)^-1 of the tags used:
    J built here with expm by central differences, dof = residuals - 6."""
    arm, _, ids, poses = capture_with_an_outlier(49)
    fit = arm.fit_tags(ids, poses, frame="base")
    assert fit.outliers == (11,)
    used = [0, 2, 3, 4]

    def residual(x):
        return np.concatenate(
            [(expm_pose(arm.tags.markers[j].s, x) @ arm.tag_mounts[j])[:3, 3] - poses[j, :3, 3] for j in used]
        )

    jac = central_jacobian(residual, fit.twist)
    r = residual(fit.twist)
    want = (r @ r / (r.size - 6)) * np.linalg.inv(jac.T @ jac)
    np.testing.assert_allclose(fit.covariance, want, rtol=1e-5, atol=0)


def test_the_covariance_needs_residuals_beyond_the_rank():
    """dof = residuals - rank(J): two tags with s > 0 give 6 residuals for 6 unknowns, dof 0,
    and a covariance of NaN (6, 6) without dividing by zero; a straight backbone's wx is
    blind (rank 5), so the same two tags leave dof 1 and a finite covariance (0 here: the
    capture is met exactly). (Tags at 0.5 and 1.0 would not do: this capture's fit there lands
    where the positions are blind to one direction, rank 5, which the exact Jacobian shows
    and central differences hid in their 1e-12 noise.)"""
    arm = arm_with_tags([0.6, 1.0])
    bent = np.array([0.4, 0.0, 0.0, 0.2, -0.5, 0.9])
    rng = np.random.default_rng(50)
    ids, poses = noisy_capture(arm, bent, rng, position=0.001)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fit = arm.fit_tags(ids, poses, frame="base", robust=False)
    assert fit.covariance.shape == (6, 6) and np.all(np.isnan(fit.covariance))
    straight = np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0])  # noiseless: the fit stays exactly straight
    fit = arm.fit_tags(*tags_at(arm, straight), frame="base", robust=False)
    assert fit.blind_directions.shape == (1, 6)
    assert fit.covariance.shape == (6, 6) and np.all(np.isfinite(fit.covariance))


def test_tag_ids_are_whole_numbers_of_any_type_and_poses_any_real_numbers(helical_arm):
    arm = helical_arm
    xi = arm.equilibrium_twist([90e3, 150e3, 60e3])
    poses = np.array([tag_pose(arm, j, xi) for j in ALL])
    want = arm.fit_tags(arm.tags.ids, poses).twist
    as_floats = [float(i) for i in arm.tags.ids]  # 6.0 is tag 6
    np.testing.assert_array_equal(arm.fit_tags(as_floats, poses).twist, want)
    text = [[[f"{c:.17g}" for c in row] for row in Q] for Q in poses]  # numbers written as strings
    np.testing.assert_array_equal(arm.fit_tags(arm.tags.ids, text).twist, want)
    for bad in ([6.5] + as_floats[1:], np.array(arm.tags.ids).reshape(2, 4), [f"{i}" for i in arm.tags.ids]):
        with pytest.raises(
            FitError,
            match="^"
            + re.escape(f"tag ids must be a 1-d sequence of integers, got {np.asarray(bad)!r}")
            + "$",
        ):
            arm.fit_tags(bad, poses)


def test_fit_tags_resets_a_blind_direction_to_xi0():
    """Two tags on a straight arm leave one twist direction v unseen (rank 5; v built here
    from the tag positions' Jacobian with expm): the answer is the optimum (the truth, the
    positions are exact) moved along v to xi0's component, truth + v v.(xi0 - truth). No
    start is near the truth (xi0 is 2 cm off in a seen direction, the far tag's orientation is
    spoiled), so the move along v (second order in the positions) is not undone by the
    fall-back to a better start."""
    arm = arm_with_tags([0.5, 1.0])
    straight = np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0])

    def positions(x):
        return np.concatenate(
            [(expm_pose(m.s, x) @ arm.tag_mounts[j])[:3, 3] for j, m in enumerate(arm.tags.markers)]
        )

    jac = central_jacobian(positions, straight)
    _, sv, vt = np.linalg.svd(jac)
    assert sv[-1] < 1e-9 * sv[0] < sv[-2]  # exactly one blind direction
    v = vt[-1]
    xi0 = straight + 0.05 * v + 0.02 * vt[0]
    ids, poses = tags_at(arm, straight)
    poses[1, :3, :3] = poses[1, :3, :3] @ Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix()
    fit = arm.fit_tags(ids, poses, frame="base", xi0=xi0, robust=False)
    np.testing.assert_allclose(fit.twist, straight + 0.05 * v, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.abs(fit.blind_directions @ v), [1.0], atol=1e-6)
