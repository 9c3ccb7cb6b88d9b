"""Lie-group math against scipy's general matrix exponential and group identities."""

import math

import numpy as np
import pytest
from scipy.linalg import expm, logm

from cctm_model.lie import se3 as lie


def random_twists(rng, n, scale=1.0):
    xi = rng.normal(size=(n, 6)) * scale
    return xi


@pytest.mark.parametrize("scale", [1e-9, 1e-5, 1e-3, 0.3, 1.0, 2.5])
def test_exp_matches_expm(rng, scale):
    for xi in random_twists(rng, 50, scale):
        np.testing.assert_allclose(lie.se3_exp(xi), expm(lie.hat(xi)), rtol=0, atol=1e-12)


def test_exp_batched_equals_looped(rng):
    xis = random_twists(rng, 40).reshape(4, 10, 6)
    batched = lie.se3_exp(xis)
    assert batched.shape == (4, 10, 4, 4)
    for idx in np.ndindex(4, 10):
        np.testing.assert_allclose(batched[idx], lie.se3_exp(xis[idx]), atol=1e-15)


@pytest.mark.parametrize("scale", [1e-9, 1e-5, 1e-3, 0.5, 1.0])
def test_log_of_exp_is_identity(rng, scale):
    xi = random_twists(rng, 200, scale)
    # keep rotation angles below pi, where log is the unique inverse
    ang = np.linalg.norm(xi[:, 3:], axis=1)
    xi = xi[ang < 3.0]
    np.testing.assert_allclose(lie.se3_log(lie.se3_exp(xi)), xi, rtol=0, atol=1e-9 * max(scale, 1e-3))


def test_log_near_pi_matches_logm():
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    for theta in [np.pi - 1e-4, np.pi - 1e-7]:
        xi = np.concatenate([[0.1, 0.2, -0.3], axis * theta])
        np.testing.assert_allclose(lie.se3_log(lie.se3_exp(xi)), xi, atol=1e-6)
        np.testing.assert_allclose(
            lie.hat(lie.se3_log(lie.se3_exp(xi))), np.real(logm(expm(lie.hat(xi)))), atol=1e-5
        )


@pytest.mark.parametrize("signs", [(a, b, c) for a in (1, -1) for b in (1, -1) for c in (1, -1)])
def test_so3_log_near_pi_for_axes_of_every_sign_pattern(signs):
    """Near pi the axis comes from the symmetric part, its sign from the small antisymmetric
    part: checked against scipy's Rotation (an independent log) for all eight octants."""
    from scipy.spatial.transform import Rotation

    axis = np.array(signs) * np.array([0.3, 0.5, 0.8])
    axis /= np.linalg.norm(axis)
    for theta in (np.pi - 1e-3 / 2, np.pi - 1e-5, np.pi - 1e-7):
        w = axis * theta
        R = expm(lie.skew(w))
        np.testing.assert_allclose(lie.so3_log(R), w, rtol=0, atol=1e-6)
        np.testing.assert_allclose(lie.so3_log(R), Rotation.from_matrix(R).as_rotvec(), rtol=0, atol=1e-6)


def test_log_near_recovers_twists_beyond_half_a_turn(rng):
    """se3_log_near(exp(xi), ref) is xi itself for rotation angles up to 3 pi (away from the
    multiples of 2 pi) when ref is near xi; checked against scipy's expm, not our exp."""
    checked = 0
    for xi in random_twists(rng, 300, 2.5):
        angle = np.linalg.norm(xi[3:])
        if angle > 3 * np.pi or abs(angle / (2 * np.pi) - round(angle / (2 * np.pi))) < 0.05:
            continue
        g = expm(lie.hat(xi))
        ref = xi + rng.normal(size=6) * 0.1
        np.testing.assert_allclose(
            lie.se3_log_near(g, ref), xi, rtol=0, atol=1e-9 * max(1.0, np.abs(xi).max())
        )
        checked += angle > np.pi
    assert checked > 50  # most of them beyond se3_log's branch


def test_log_near_is_se3_log_on_the_principal_branch_and_at_identity(rng):
    for xi in random_twists(rng, 50, 0.5):
        g = lie.se3_exp(xi)
        np.testing.assert_allclose(lie.se3_log_near(g, xi), lie.se3_log(g), rtol=0, atol=1e-15)
    # Identity rotation near a full turn: the branch of angle 2 pi about the reference's axis.
    axis = np.array([0.0, 0.6, 0.8])
    xi = np.concatenate([[0.2, 0.0, 0.0], axis * 2 * np.pi])
    ref = xi + 0.01
    out = lie.se3_log_near(expm(lie.hat(xi)), ref)
    np.testing.assert_allclose(out[3:], ref[3:] / np.linalg.norm(ref[3:]) * 2 * np.pi, atol=1e-9)
    np.testing.assert_allclose(expm(lie.hat(out)), expm(lie.hat(xi)), atol=1e-9)


def test_adjoint_definition_and_identities(rng):
    g = lie.se3_exp(random_twists(rng, 30))
    h = lie.se3_exp(random_twists(rng, 30))
    for gi, hi, xi in zip(g, h, random_twists(rng, 30)):
        # definition: hat(Ad_g xi) = g hat(xi) g^-1
        np.testing.assert_allclose(
            lie.hat(lie.adjoint(gi) @ xi), gi @ lie.hat(xi) @ np.linalg.inv(gi), atol=1e-12
        )
        np.testing.assert_allclose(lie.adjoint(gi @ hi), lie.adjoint(gi) @ lie.adjoint(hi), atol=1e-12)
        np.testing.assert_allclose(lie.adjoint(np.linalg.inv(gi)), np.linalg.inv(lie.adjoint(gi)), atol=1e-12)
        np.testing.assert_allclose(lie.adjoint_inverse(gi), np.linalg.inv(lie.adjoint(gi)), atol=1e-12)
        np.testing.assert_allclose(lie.se3_inverse(gi), np.linalg.inv(gi), atol=1e-13)


def test_exp_of_adjoint_is_conjugation(rng):
    for gi, xi in zip(lie.se3_exp(random_twists(rng, 10)), random_twists(rng, 10)):
        np.testing.assert_allclose(
            lie.se3_exp(lie.adjoint(gi) @ xi), gi @ lie.se3_exp(xi) @ np.linalg.inv(gi), atol=1e-12
        )


def test_rpy_is_urdf_convention():
    r, p, y = 0.3, -0.7, 1.9
    Rx = expm(lie.skew([r, 0, 0]))
    Ry = expm(lie.skew([0, p, 0]))
    Rz = expm(lie.skew([0, 0, y]))
    np.testing.assert_allclose(lie.rpy_to_matrix([r, p, y]), Rz @ Ry @ Rx, atol=1e-14)


def test_quaternion_of_matrix(rng):
    for w in rng.normal(size=(50, 3)) * 2:
        R = lie.so3_exp(w)
        x, y, z, qw = lie.matrix_to_quaternion(R)
        # rebuild R from the quaternion with the textbook formula
        Rq = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * qw), 2 * (x * z + y * qw)],
                [2 * (x * y + z * qw), 1 - 2 * (x * x + z * z), 2 * (y * z - x * qw)],
                [2 * (x * z - y * qw), 2 * (y * z + x * qw), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(Rq, R, atol=1e-12)


def test_se2_matches_se3_in_plane(rng):
    for vx, vy, w in rng.normal(size=(30, 3)):
        g2 = lie.se2_exp([vx, vy, w])
        g3 = lie.se3_exp([vx, vy, 0, 0, 0, w])
        np.testing.assert_allclose(lie.se2_to_se3(g2), g3, atol=1e-13)
        # SE(2) adjoint against the SE(3) one restricted to (vx, vy, wz)
        sel = [0, 1, 5]
        np.testing.assert_allclose(lie.se2_adjoint(g2), lie.adjoint(g3)[np.ix_(sel, sel)], atol=1e-13)


def test_quaternion_to_matrix_inverts_matrix_to_quaternion(rng):
    R = lie.so3_exp(rng.normal(size=(50, 3)) * 2)
    np.testing.assert_allclose(lie.quaternion_to_matrix(lie.matrix_to_quaternion(R)), R, atol=1e-12)
    np.testing.assert_allclose(
        lie.quaternion_to_matrix(3.0 * lie.matrix_to_quaternion(R[0])), R[0], atol=1e-12
    )
    assert np.all(np.isnan(lie.quaternion_to_matrix(np.zeros(4))))


@pytest.mark.parametrize(
    "angle", [0.0, 1e-12, 1e-8, 9.9e-5, 1e-4, 1.1e-4, 1e-2, 0.5, 3.0, math.pi, 3.5, 6.0, 12.0]
)
def test_so3_exp_quaternion_is_the_rotation_of_exp(angle):
    """Against scipy's rotation-vector conversion, an independent implementation."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(int(angle * 1e3) % 1000)
    axis = rng.normal(size=3)
    w = axis / np.linalg.norm(axis) * angle
    q = lie.so3_exp_quaternion(w)
    assert q[3] >= 0 and abs(np.linalg.norm(q) - 1.0) < 1e-15
    ref = Rotation.from_rotvec(w).as_quat()
    ref = -ref if ref[3] < 0 else ref
    np.testing.assert_allclose(q, ref, rtol=0, atol=2e-16 * (1 + angle))
    np.testing.assert_allclose(lie.quaternion_to_matrix(q), lie.so3_exp(w), rtol=0, atol=1e-15 * (1 + angle))


@pytest.mark.parametrize("scale", [3e-4, 1e-3, 1e-2])
def test_log_of_exp_stays_accurate_at_small_rotation_angles(scale):
    """Angles of 1e-4 to 1e-1 rad, just above the series branch: V^-1's coefficient from
    1 - cos t lost about 1e-16 / t^2 of the translation (1e-8 relative at 1 mrad; the
    order-dependent samples of test_log_of_exp_is_identity sometimes caught it)."""
    xi = np.random.default_rng(12).normal(size=(5000, 6)) * scale
    np.testing.assert_allclose(lie.se3_log(lie.se3_exp(xi)), xi, rtol=0, atol=1e-11 * scale)
