"""fit_tags' tracking mode and TagTracker: consecutive captures fitted from the previous twist
by one Levenberg-Marquardt run with exact Jacobians, the full multi-start search when the
tracked fit fails a check. Noiseless: the same answers as the search; noisy: never a worse
fit than the search; a jump, an outlier burst and a lost base tag fall back to the search and
say so."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.errors import FitError
from cctm_model.estimation import TagTracker
from cctm_model.estimation.tag_fit import fit_tags, tag_poses
from cctm_model.estimation.twist_problem import TwistProblem

CAMERA = np.array([[0.0, -1.0, 0.0, 0.1], [1.0, 0.0, 0.0, -0.2], [0.0, 0.0, 1.0, 0.6], [0.0, 0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_yaml(ARMS / "helical_50mm.yaml")


def captures(arm, count: int, noise: float, seed: int = 0, step: float = 5e3):
    """(ids, camera-frame poses (K, 4, 4), true twist) of a slow pressure walk, positions
    with ``noise`` [m] per axis."""
    rng = np.random.default_rng(seed)
    lo, hi = arm.pressure_limits
    ids = list(arm.tags.ids)
    p = rng.uniform(lo, 0.6 * hi, arm.n_actuators)
    out = []
    for _ in range(count):
        p = np.clip(p + rng.normal(0.0, step, p.size), lo, hi)
        xi = arm.equilibrium_twist(p)
        Q = np.linalg.inv(CAMERA) @ tag_poses(arm, xi, ids)
        Q[:, :3, 3] += rng.normal(0.0, noise, (len(ids), 3))
        out.append((ids, Q, xi))
    return out


@pytest.mark.parametrize("orientations", [False, True])
def test_the_exact_jacobian_is_the_residuals_derivative(arm, orientations):
    rng = np.random.default_rng(1)
    xi = arm.equilibrium_twist([150e3, 20e3, 60e3])
    Q = tag_poses(arm, xi + rng.normal(0.0, 0.05, 6))
    problem = TwistProblem(arm, list(range(len(arm.tags.ids))), Q, orientations, 0.5)
    mask = np.ones(len(arm.tags.ids), dtype=bool)
    mask[[1, 5]] = False
    J = problem.jacobian(xi, mask)
    h = 1e-6
    fd = np.array(
        [(problem.residual(xi + e, mask) - problem.residual(xi - e, mask)) / (2 * h) for e in h * np.eye(6)]
    ).T
    assert J.shape == fd.shape == ((6 if orientations else 3) * 6, 6)
    np.testing.assert_allclose(J, fd, rtol=0, atol=1e-8 * np.abs(fd).max())


@pytest.mark.parametrize("orientations", [False, True])
def test_tracking_noiseless_captures_gives_the_full_searchs_answers(arm, orientations):
    previous = None
    for k, (ids, Q, xi) in enumerate(captures(arm, 12, 0.0)):
        tracked = fit_tags(arm, ids, Q, xi0=previous, track=True, orientations=orientations)
        full = fit_tags(arm, ids, Q, xi0=previous, orientations=orientations)
        assert tracked.tracked is (k > 0), tracked.note
        np.testing.assert_allclose(tracked.twist, full.twist, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tracked.twist, xi, rtol=0, atol=1e-9)
        assert tracked.used == full.used and tracked.outliers == ()
        previous = tracked.twist
    assert not full.tracked and full.note == ""


def test_tracking_noisy_captures_is_never_a_worse_fit_than_the_search(arm):
    """1 cm tag noise: where both keep the same tags, the tracked fit's RMS is the search's
    (the same optimum) or lower; nearly every capture is answered by tracking."""
    previous, tracked_count, compared = None, 0, 0
    for ids, Q, _ in captures(arm, 30, 0.01, seed=2):
        tracked = fit_tags(arm, ids, Q, xi0=previous, track=True)
        full = fit_tags(arm, ids, Q, xi0=previous)
        if tracked.used == full.used:
            compared += 1
            assert tracked.rms <= full.rms * (1 + 1e-9) + 1e-12
        tracked_count += tracked.tracked
        previous = tracked.twist
    assert compared >= 25 and tracked_count >= 25


def test_a_jump_falls_back_to_the_search(arm):
    ((ids, Q, xi),) = captures(arm, 1, 0.0, seed=3)
    far = arm.equilibrium_twist(np.array(arm.pressure_limits[1]) * np.array([1.0, 0.0, 0.0]))
    fit = fit_tags(arm, ids, Q, xi0=far, track=True)
    assert not fit.tracked and "tracking failed" in fit.note and "full search" in fit.note
    np.testing.assert_allclose(fit.twist, fit_tags(arm, ids, Q, xi0=far).twist, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fit.twist, xi, rtol=0, atol=1e-9)


def test_an_outlier_burst_falls_back_to_the_search(arm):
    """Three tags thrown 20 cm (a reflection, a mislabelled detection): more outliers than
    tracking may reject; the search's answer, with its outliers."""
    (ids, Q0, _), (_, Q, xi) = captures(arm, 2, 0.0, seed=4)
    previous = fit_tags(arm, ids, Q0).twist
    Q = Q.copy()
    for row, d in zip([2, 5, 7], ([0.2, 0, 0], [0, -0.2, 0], [0, 0, 0.2])):
        Q[row, :3, 3] += d
    fit = fit_tags(arm, ids, Q, xi0=previous, track=True)
    full = fit_tags(arm, ids, Q, xi0=previous)
    assert not fit.tracked and "outlier" in fit.note
    assert set(fit.outliers) == {ids[2], ids[5], ids[7]} == set(full.outliers)
    np.testing.assert_allclose(fit.twist, full.twist, rtol=0, atol=1e-12)
    # one outlier is within what tracking takes
    one = captures(arm, 2, 0.0, seed=4)[1][1].copy()
    one[5, :3, 3] += [0, -0.2, 0]
    single = fit_tags(arm, ids, one, xi0=previous, track=True)
    assert single.tracked and single.outliers == (ids[5],)
    np.testing.assert_allclose(single.twist, xi, rtol=0, atol=1e-9)


def test_track_without_a_previous_twist_searches_and_says_so(arm):
    ((ids, Q, _),) = captures(arm, 1, 0.0, seed=5)
    fit = fit_tags(arm, ids, Q, track=True)
    assert not fit.tracked and "no previous twist" in fit.note


def test_the_tracker_keeps_the_camera_frame_when_the_base_tag_is_lost(arm):
    tracker = TagTracker(arm)
    caps = captures(arm, 6, 0.0, seed=6)
    for ids, Q, xi in caps[:3]:
        fit = tracker.fit(ids, Q)
    assert fit.tracked and tracker.last is fit
    np.testing.assert_allclose(fit.base_transform, CAMERA, rtol=0, atol=1e-9)
    ids, Q, xi = caps[3]
    keep = [r for r, i in enumerate(ids) if i != arm.tags.base]
    lost = tracker.fit([ids[r] for r in keep], Q[keep])
    assert not lost.tracked and "base tag" in lost.note and "full search" in lost.note
    np.testing.assert_allclose(lost.twist, xi, rtol=0, atol=1e-9)
    ids, Q, xi = caps[4]
    back = tracker.fit(ids, Q)  # the base tag is back: tracking again
    assert back.tracked
    np.testing.assert_allclose(back.twist, xi, rtol=0, atol=1e-9)
    tracker.reset()
    with pytest.raises(FitError, match="base tag"):  # nothing to keep the frame from
        tracker.fit([ids[r] for r in keep], Q[keep])


def test_the_tracker_with_a_calibrated_extrinsic_and_in_the_base_frame(arm):
    caps = captures(arm, 4, 0.0, seed=7)
    in_camera = TagTracker(arm, base_transform=CAMERA)
    in_base = TagTracker(arm)
    for ids, Q, xi in caps:
        a = in_camera.fit(ids, Q)
        b = in_base.fit(ids, CAMERA @ Q, frame="base")
        np.testing.assert_allclose(a.twist, xi, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.twist, xi, rtol=0, atol=1e-9)
    assert a.tracked and b.tracked
