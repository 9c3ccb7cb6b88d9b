"""Lie-group math against scipy's general matrix exponential and group identities."""

import math

import numpy as np
import pytest
from scipy.linalg import expm, logm
from scipy.spatial.transform import Rotation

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


# ------------------------------------------------------------------ lie, in depth
# Beyond the identities above: functions no test above calls (vee, pose_from_xyz_rpy), batches
# over leading axes where single elements were checked, the small-angle series branches, and
# accuracy beyond the loose tolerances of the identity checks. References are independent of
# lie/se3.py: hand-derived closed forms (with half-angle forms where the textbook ones cancel),
# scipy's Rotation and scipy.linalg.expm/logm, never the implementation's own formula.
# (docs/mutation.md, section lie, lists the mutants these tests were written for.)


def se3_matrix(xi):
    """The se(3) matrix of a twist [v, w], written out by hand."""
    vx, vy, vz, wx, wy, wz = xi
    return np.array([[0.0, -wz, wy, vx], [wz, 0.0, -wx, vy], [-wy, wx, 0.0, vz], [0.0, 0.0, 0.0, 0.0]])


def se2_matrix(xi):
    vx, vy, w = xi
    return np.array([[0.0, -w, vx], [w, 0.0, vy], [0.0, 0.0, 0.0]])


# --- vee ----------------------------------------------------------------------------------


def test_vee_reads_a_twist_off_its_matrix():
    xi = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])
    out = lie.vee(se3_matrix(xi))
    assert out.shape == (6,)
    np.testing.assert_array_equal(out, xi)
    # integers in, float twist out
    np.testing.assert_array_equal(lie.vee(se3_matrix([1, 2, 3, 4, 5, 6]).astype(int)), [1, 2, 3, 4, 5, 6])


def test_vee_is_batched_over_leading_axes(rng):
    xis = rng.normal(size=(2, 3, 6))
    mats = np.array([[se3_matrix(x) for x in row] for row in xis])
    out = lie.vee(mats)
    assert out.shape == (2, 3, 6)
    np.testing.assert_array_equal(out, xis)


def test_vee_takes_the_antisymmetric_part_of_the_rotation_block(rng):
    """A matrix slightly off se(3) (a symmetric part in the 3x3 block, a last row): the twist
    of its projection, i.e. (M - M^T) / 2 for the rotation, the last column for v."""
    xi = np.array([1.0, 2.0, 3.0, 0.4, -0.5, 0.6])
    m = se3_matrix(xi)
    sym = rng.normal(size=(3, 3))
    m[:3, :3] += sym + sym.T
    m[3] = [7.0, 8.0, 9.0, 10.0]
    np.testing.assert_allclose(lie.vee(m), xi, rtol=0, atol=1e-15)


# --- pose_from_xyz_rpy --------------------------------------------------------------------


def test_pose_from_xyz_rpy_is_the_urdf_transform():
    """URDF rpy: fixed-axis x, then y, then z (scipy's extrinsic "xyz"), translation last."""
    values = [0.3, -0.2, 0.6, 0.4, -1.1, 2.5]
    T = lie.pose_from_xyz_rpy(values)
    assert T.shape == (4, 4)
    ref = np.eye(4)
    ref[:3, :3] = Rotation.from_euler("xyz", values[3:]).as_matrix()
    ref[:3, 3] = values[:3]
    np.testing.assert_allclose(T, ref, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(T[3], [0.0, 0.0, 0.0, 1.0])


def test_pose_from_xyz_rpy_accepts_any_layout_of_six_numbers():
    flat = lie.pose_from_xyz_rpy([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(lie.pose_from_xyz_rpy(np.array([[1.0, 2.0, 3.0], [0.1, 0.2, 0.3]])), flat)
    np.testing.assert_array_equal(
        lie.pose_from_xyz_rpy((1, 2, 3, 0, 0, 0)), [[1, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]]
    )


@pytest.mark.parametrize(
    "values",
    [
        [0.0] * 5,
        [0.0] * 7,
        [],
        [0.0, 0.0, 0.0, 0.0, 0.0, math.nan],
        [math.inf, 0, 0, 0, 0, 0],
        [0, 0, 0, None, 0, 0],
    ],
)
def test_pose_from_xyz_rpy_refuses_anything_but_six_finite_numbers(values):
    """Wrong count, NaN, inf or a missing value (a YAML null): ValueError that says what a
    pose is and shows what came."""
    with pytest.raises(
        ValueError, match=r"^a pose is 6 finite numbers x y z \[m\] roll pitch yaw \[rad\], got \["
    ) as err:
        lie.pose_from_xyz_rpy(values)
    assert str(err.value).endswith("]")


@pytest.mark.parametrize("index", [3, 4, 5])
@pytest.mark.parametrize("angle", [4 * math.pi + 1e-9, -5 * math.pi, 30.0, 90.0])
def test_pose_from_xyz_rpy_refuses_angles_in_degrees(index, angle):
    values = [0.0, 0.0, 0.0, 0.1, 0.2, 0.3]
    values[index] = angle
    with pytest.raises(
        ValueError, match=r"^angles must be in radians \(\|angle\| <= 4 pi\), got \[(.*)\]: degrees\?$"
    ) as err:
        lie.pose_from_xyz_rpy(values)
    shown = [float(x) for x in str(err.value).split("got [")[1].split("]")[0].split(",")]
    assert shown == values[3:]  # all three angles, the offending one among them


@pytest.mark.parametrize("angle", [4 * math.pi, -4 * math.pi, 1.3, -3.5, 12.0])
def test_pose_from_xyz_rpy_accepts_angles_up_to_four_pi(angle):
    """Up to and including 4 pi (two full turns either way), any axis."""
    for index in (3, 4, 5):
        values = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        values[index] = angle
        T = lie.pose_from_xyz_rpy(values)
        np.testing.assert_allclose(
            T[:3, :3], Rotation.from_euler("xyz", values[3:]).as_matrix(), rtol=0, atol=1e-14
        )


# --- so3_exp_quaternion -------------------------------------------------------------------


@pytest.mark.parametrize("angle", [1e-6, 3e-5, 9.9e-5, 1e-4, 1.01e-4, 2e-4])
def test_so3_exp_quaternion_vector_part_is_accurate_at_small_angles(angle):
    """The vector part is k w with k = sin(t/2)/t ~ 0.5: relative accuracy near double
    precision (scipy's own series), on both sides of the series' switch at 1e-4 rad."""
    axis = np.array([0.36, -0.48, 0.8])
    w = axis * angle
    q = lie.so3_exp_quaternion(w)
    ref = Rotation.from_rotvec(w).as_quat()
    np.testing.assert_allclose(q[:3], ref[:3], rtol=1e-14, atol=0)
    np.testing.assert_allclose(q[:3] / w, math.sin(angle / 2) / angle, rtol=1e-14, atol=0)


# --- SE(2) --------------------------------------------------------------------------------


def se2_exp_reference(xi):
    """exp of a planar twist in closed form, with 1 - cos w = 2 sin^2(w/2) (no cancellation)."""
    vx, vy, w = (float(x) for x in xi)
    if w == 0.0:
        a, b = 1.0, 0.0
    else:
        a, b = math.sin(w) / w, 2.0 * math.sin(w / 2) ** 2 / w
    return np.array(
        [
            [math.cos(w), -math.sin(w), a * vx - b * vy],
            [math.sin(w), math.cos(w), b * vx + a * vy],
            [0.0, 0.0, 1.0],
        ]
    )


@pytest.mark.parametrize("w", [0.0, 1e-9, -3e-6, 5e-5, -9.9e-5, 2e-4, 0.3, -2.0, 3.1, 7.0])
def test_se2_exp_against_expm_and_a_closed_form(w):
    for vx, vy in [(1.0, 0.0), (0.0, 1.0), (0.7, -1.3)]:
        g = lie.se2_exp([vx, vy, w])
        assert g.shape == (3, 3)
        np.testing.assert_allclose(g, expm(se2_matrix([vx, vy, w])), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(g[2], [0.0, 0.0, 1.0])


@pytest.mark.parametrize("w", [1e-9, -3e-6, 5e-5, -9.9e-5, 9.99e-5])
def test_se2_exp_series_branch_is_accurate_to_rounding(w):
    """Below 1e-4 rad the coefficients come from their series: the translation's two terms,
    each on its own (one velocity at a time), to 1e-13 relative of a closed form without
    cancellation (an error in the series' second term is ~1e-11 relative there)."""
    for v, column in [((1.0, 0.0), 0), ((0.0, 1.0), 1)]:
        g = lie.se2_exp([v[0], v[1], w])
        ref = se2_exp_reference([v[0], v[1], w])
        np.testing.assert_allclose(g[:2, 2], ref[:2, 2], rtol=1e-13, atol=0)


def test_se2_functions_are_batched_over_leading_axes(rng):
    xis = rng.normal(size=(2, 4, 3))
    xis[0, 0, 2] = 2e-5  # one in the series branch
    xis[1, 3, 2] = 0.0
    g = lie.se2_exp(xis)
    assert g.shape == (2, 4, 3, 3)
    ad = lie.se2_adjoint(g)
    g3 = lie.se2_to_se3(g)
    assert ad.shape == (2, 4, 3, 3) and g3.shape == (2, 4, 4, 4)
    for idx in np.ndindex(2, 4):
        np.testing.assert_allclose(g[idx], se2_exp_reference(xis[idx]), rtol=0, atol=1e-14)
        # Ad_g by its definition: hat(Ad_g xi) = g hat(xi) g^-1
        for xi in np.eye(3):
            np.testing.assert_allclose(
                se2_matrix(ad[idx] @ xi), g[idx] @ se2_matrix(xi) @ np.linalg.inv(g[idx]), rtol=0, atol=1e-14
            )
        ref3 = np.eye(4)
        ref3[:2, :2] = g[idx][:2, :2]
        ref3[:2, 3] = g[idx][:2, 2]
        np.testing.assert_array_equal(g3[idx], ref3)


# --- quaternions --------------------------------------------------------------------------


def scipy_quaternion(R):
    """scipy's quaternion [x, y, z, w] of R, with the sign that makes w >= 0."""
    q = Rotation.from_matrix(R).as_quat()
    return np.where(q[..., 3:4] < 0, -q, q)


@pytest.mark.parametrize("angle", [1e-8, 1e-5, 1e-3, 0.5, 2.5, 3.1])
@pytest.mark.parametrize(
    "axis", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (-1, 0, 0), (0, -1, 0), (0, 0, -1), (0.36, -0.48, -0.8)]
)
def test_matrix_to_quaternion_against_scipy(axis, angle):
    """Each component to near double precision relative to itself (also the tiny vector part
    of a small rotation, which a badly conditioned one of the four formulas loses), and w >= 0
    also where the formula's own sign gives w < 0 (a large rotation about a negative axis)."""
    w = np.array(axis, dtype=float) * angle
    R = Rotation.from_rotvec(w).as_matrix()
    q = lie.matrix_to_quaternion(R)
    assert q.shape == (4,) and q[3] >= 0
    np.testing.assert_allclose(q, scipy_quaternion(R), rtol=1e-9, atol=1e-15)
    # the vector part is sin(angle / 2) times the axis, to rounding
    np.testing.assert_allclose(q[:3], np.array(axis) * math.sin(angle / 2), rtol=1e-9, atol=1e-15)


def test_matrix_to_quaternion_is_batched_over_leading_axes(rng):
    w = rng.normal(size=(3, 5, 3)) * 1.5
    R = Rotation.from_rotvec(w.reshape(-1, 3)).as_matrix().reshape(3, 5, 3, 3)
    q = lie.matrix_to_quaternion(R)
    assert q.shape == (3, 5, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(q, scipy_quaternion(R.reshape(-1, 3, 3)).reshape(3, 5, 4), rtol=0, atol=1e-14)


def test_matrix_to_quaternion_of_one_matrix_is_the_batched_one_bit_for_bit(rng):
    """One (3, 3) matrix takes a scalar path (a tip per set at 1 kHz): the same operations as
    the batched map, so the same bits, also at half turns and where two components tie."""
    w = rng.normal(size=(400, 3)) * 2.0
    half_turns = np.pi * w[:50] / np.linalg.norm(w[:50], axis=1)[:, None]
    R = np.concatenate(
        [
            Rotation.from_rotvec(np.vstack([w, half_turns])).as_matrix(),
            np.stack(
                [
                    np.eye(3),
                    np.diag([1.0, -1.0, -1.0]),
                    np.diag([-1.0, 1.0, -1.0]),
                    np.diag([-1.0, -1.0, 1.0]),
                ]
            ),
        ]
    )
    batched = lie.matrix_to_quaternion(R)
    one_by_one = np.array([lie.matrix_to_quaternion(x) for x in R])
    assert one_by_one.shape == batched.shape
    assert np.array_equal(one_by_one.view(np.int64), batched.view(np.int64))


@pytest.mark.parametrize("scale", [0.0, 1e-9, 1e-4, 0.1, 1.0, 3.0, 6.0])
def test_right_jacobians_along_a_twist_are_the_right_jacobians_of_its_multiples(rng, scale):
    """Jr(s xi) for many s at one xi (a polynomial in ad_xi: closed form, and its series below
    s |w| = 0.5) against se3_right_jacobian of each s xi, also at and across the switch."""
    xi = rng.normal(size=6) * scale
    t = np.linalg.norm(xi[3:])
    s = np.concatenate([[0.0, 1e-9, 0.3, 1.0], rng.uniform(0.0, 1.2, 6)])
    if t > 0:
        s = np.concatenate([s, [0.4999999 / t, 0.5 / t, 0.5000001 / t]])
    s = s[s < 10.0]
    got = lie.se3_right_jacobians_along(xi, s)
    want = lie.se3_right_jacobian(s[:, None] * xi)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * max(1.0, np.abs(want).max()))


def test_a_zero_quaternion_gives_nan_quietly():
    """NaN, as documented, and without a division-by-zero warning (the norm is replaced by
    NaN before the division)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = lie.quaternion_to_matrix(np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 2.0]]))
    assert np.all(np.isnan(out[0]))
    np.testing.assert_array_equal(out[1], np.eye(3))


# --- zero angles: the placeholders of the series branches ---------------------------------


def test_zero_angles_raise_no_floating_point_warnings():
    """The closed forms divide by the angle; at angle 0 the series branch is taken and the
    placeholder angle keeps the discarded branch free of 0/0 (no RuntimeWarning), batched
    and single."""
    import warnings

    zero6 = np.zeros((2, 6))
    zero6[1, :3] = [0.1, 0.2, 0.3]  # a pure translation
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(all="raise"):
            outs = [
                lie.se3_exp(zero6),
                lie.so3_exp(zero6[:, 3:]),
                lie.se3_log(np.broadcast_to(np.eye(4), (2, 4, 4))),
                lie.so3_log(np.broadcast_to(np.eye(3), (2, 3, 3))),
                lie.so3_right_jacobian(zero6[:, 3:]),
                lie.so3_right_jacobian_inverse(zero6[:, 3:]),
                lie.se3_right_jacobian(zero6),
                lie.se3_right_jacobian(zero6[1]),
                lie.so3_right_jacobian_inverse(np.zeros(3)),
                lie.se2_exp(np.zeros((2, 3))),
                lie.se2_exp([0.4, 0.5, 0.0]),
                lie.so3_exp_quaternion(np.zeros(3)),
            ]
    assert all(np.all(np.isfinite(o)) for o in outs)
    np.testing.assert_array_equal(outs[0][1][:3, 3], [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(outs[6][0], np.eye(6))


# --- right Jacobians ----------------------------------------------------------------------


def right_jacobian_series(w, terms=40):
    """Jr(w) = sum_k (-W)^k / (k + 1)! (the definition, summed far past convergence)."""
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    out, term = np.zeros((3, 3)), np.eye(3)
    for k in range(terms):
        out += term / math.factorial(k + 1)
        term = term @ -W
    return out


def test_so3_right_jacobian_is_batched_over_leading_axes(rng):
    w = rng.normal(size=(2, 3, 3))
    w[0, 0] *= 1e-6  # one in the series branch
    J = lie.so3_right_jacobian(w)
    assert J.shape == (2, 3, 3, 3)
    for idx in np.ndindex(2, 3):
        np.testing.assert_allclose(J[idx], right_jacobian_series(w[idx]), rtol=0, atol=1e-14)


def inverse_jacobian_coefficient(t):
    """f of Jr^-1 = I + W/2 + f W^2: f = 1/t^2 - cot(t/2) / (2 t), by cot's Laurent series
    1/x - x/3 - x^3/45 - 2 x^5/945: f = 1/12 + t^2/720 + t^4/30240 + t^6/1209600 + ..."""
    t2 = t * t
    return 1 / 12 + t2 / 720 + t2 * t2 / 30240 + t2**3 / 1209600


@pytest.mark.parametrize("t", [0.0, 1e-7, 3e-5, 9.99e-5])
@pytest.mark.parametrize("batched", [False, True])
def test_so3_right_jacobian_inverse_series_coefficient_to_rounding(t, batched):
    """With w = (a, b, 0) the (0, 1) entry of Jr^-1 is f a b alone (W's (0, 1) entry is
    -wz = 0): below 1e-4 rad its series coefficient, to rounding."""
    a, b = 0.6 * t, 0.8 * t
    w = np.array([a, b, 0.0])
    J = (
        lie.so3_right_jacobian_inverse(np.stack([w, 2 * w]))[0]
        if batched
        else lie.so3_right_jacobian_inverse(w)
    )
    if t == 0.0:
        np.testing.assert_array_equal(J, np.eye(3))
        return
    np.testing.assert_allclose(J[0, 1] / (a * b), inverse_jacobian_coefficient(t), rtol=1e-14, atol=0)
    np.testing.assert_allclose(J[1, 0] / (a * b), inverse_jacobian_coefficient(t), rtol=1e-14, atol=0)


def test_so3_right_jacobian_inverse_is_batched_over_leading_axes(rng):
    """Each element the matrix inverse of the series Jr (the definition), up to |w| = 3 rad,
    one element in the series branch, one at 0."""
    w = rng.normal(size=(2, 4, 3))
    w *= np.minimum(1.0, 3.0 / np.linalg.norm(w, axis=-1, keepdims=True))
    w[0, 1] *= 1e-6
    w[1, 2] = 0.0
    Jinv = lie.so3_right_jacobian_inverse(w)
    assert Jinv.shape == (2, 4, 3, 3)
    for idx in np.ndindex(2, 4):
        np.testing.assert_allclose(
            Jinv[idx], np.linalg.inv(right_jacobian_series(w[idx])), rtol=0, atol=1e-12
        )
        np.testing.assert_allclose(
            lie.so3_right_jacobian_inverse(w[idx]),
            np.linalg.inv(right_jacobian_series(w[idx])),
            rtol=0,
            atol=1e-12,
        )


def test_hat_is_batched_over_leading_axes(rng):
    xis = rng.normal(size=(2, 3, 6))
    out = lie.hat(xis)
    assert out.shape == (2, 3, 4, 4)
    for idx in np.ndindex(2, 3):
        np.testing.assert_array_equal(out[idx], se3_matrix(xis[idx]))


def test_axis_angle_to_matrix_normalises_the_axis():
    """Any length of axis: the rotation by angle about its direction (scipy's rotvec)."""
    for axis in ([3.0, 0.0, 0.0], [0.0, 0.0, 0.25], [1.0, -2.0, 2.0]):
        R = lie.axis_angle_to_matrix(axis, 0.7)
        ref = Rotation.from_rotvec(np.array(axis) / np.linalg.norm(axis) * 0.7).as_matrix()
        np.testing.assert_allclose(R, ref, rtol=0, atol=1e-15)


def se3_right_jacobian_series(xi, terms=40):
    """Jr(xi) = sum_k (-ad_xi)^k / (k + 1)!, ad_xi = [[W, V], [0, W]] (the definition)."""
    v, w = xi[:3], xi[3:]
    ad = np.zeros((6, 6))
    ad[:3, :3] = ad[3:, 3:] = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    ad[:3, 3:] = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    out, term = np.zeros((6, 6)), np.eye(6)
    for k in range(terms):
        out += term / math.factorial(k + 1)
        term = term @ -ad
    return out


@pytest.mark.parametrize("angle", [0.02, 0.07, 0.0999])
def test_se3_right_jacobian_series_branch_to_rounding(angle):
    """Below 0.1 rad b, c, d, e come from their Taylor series: Jr to 2e-15, single and
    batched (a wrong top coefficient of a series shows as ~1e-14 at 0.0999 rad)."""
    axis = np.array([0.36, -0.48, 0.8])
    xi = np.concatenate([[0.3, -0.2, 0.5], axis * angle])
    ref = se3_right_jacobian_series(xi)
    np.testing.assert_allclose(lie.se3_right_jacobian(xi), ref, rtol=0, atol=2e-15)
    np.testing.assert_allclose(lie.se3_right_jacobian(np.stack([xi, xi]))[1], ref, rtol=0, atol=2e-15)


@pytest.mark.parametrize("angle", [2e-5, 9e-5, 9.99e-5])
def test_se3_log_series_branch_to_rounding(angle):
    """Below 1e-4 rad V^-1's coefficient comes from its series: the translation to 1e-15
    of |v| against scipy's expm (the series' own error is ~1e-24 here)."""
    w = np.array([0.36, -0.48, 0.8]) * angle
    xi = np.concatenate([[0.6, 0.8, 0.0], w])  # v not along w, so W^2 v is not 0
    out = lie.se3_log(expm(lie.hat(xi)))
    np.testing.assert_allclose(out, xi, rtol=0, atol=1e-15)
    np.testing.assert_allclose(lie.se3_log(np.stack([expm(lie.hat(xi))] * 2))[1], xi, rtol=0, atol=1e-15)


# --- from the complete run of lie (lead's review) ------------------------------------------

from fractions import Fraction  # noqa: E402


def _series(t: float, first: int, sign_start: int = 1, terms: int = 12) -> float:
    """sum_{n>=0} (-1)^n t^(2n+first) / (2n+first)! in exact rationals (t a float)."""
    x = Fraction(t)
    total = Fraction(0)
    for n in range(terms):
        k = 2 * n + first
        total += sign_start * (-1) ** n * x**k / math.factorial(k)
    return float(total)


@pytest.mark.parametrize("t", [1e-5, 3e-5, 6e-5, 9.9e-5])
def test_se3_exp_below_the_series_switch_is_exact_to_two_ulps(t):
    """Rotation about z by t < 1e-4 (the series branch of a, b, c), translation (1, 0, 0):
    R[1, 0] = sin t and p = (sin t / t, (1 - cos t) / t, 0), each against its own series
    summed in exact rationals."""
    g = lie.se3_exp(np.array([1.0, 0.0, 0.0, 0.0, 0.0, t]))
    sin_t = _series(t, 1)
    one_minus_cos = _series(t, 2)  # t^2/2! - t^4/4! + ...
    for got, want in [
        (g[1, 0], sin_t),
        (g[0, 1], -sin_t),
        (g[0, 3], sin_t / t),
        (g[1, 3], one_minus_cos / t),
    ]:
        assert abs(got - want) <= 2 * np.spacing(abs(want)), (got, want)


def _rotations_by_pi(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return axes, Rotation.from_rotvec(np.pi * axes).as_matrix()


def test_so3_log_at_pi_survives_a_trace_that_rounds_below_minus_one():
    axes, Rs = _rotations_by_pi(400, 3)
    cos_t = (np.trace(Rs, axis1=1, axis2=2) - 1.0) / 2.0
    below = cos_t < -1.0
    assert below.any()  # the case exists: (trace - 1) / 2 rounds to below -1
    for R in Rs[below]:  # one at a time: the scalar path
        w = lie.so3_log(R)
        assert abs(np.linalg.norm(w) - np.pi) < 1e-12
        np.testing.assert_allclose(Rotation.from_rotvec(w).as_matrix(), R, atol=1e-12)
    W = lie.so3_log(Rs[below])  # as a batch: the vectorised path
    assert np.all(np.isfinite(W))
    np.testing.assert_allclose(np.linalg.norm(W, axis=1), np.pi, atol=1e-12)


def test_so3_log_of_a_batch_near_pi_gives_each_its_own_axis():
    """Angles in the near-pi branch (pi - 1e-3 < t < pi) with axes of every sign pattern, in
    one batch: each log is its own axis times its angle (not normalised or signed by the batch)."""
    signs = np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], dtype=float)
    axes = signs * np.array([0.3, 0.5, 0.8])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.pi - np.linspace(1e-5, 9e-4, len(axes))
    Rs = Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
    W = lie.so3_log(Rs)
    np.testing.assert_allclose(W, axes * angles[:, None], atol=1e-9)


def test_so3_log_of_a_batch_of_exact_half_turns_about_the_axes():
    """R = diag with two -1: the antisymmetric part is exactly zero, so the axis sign comes from
    the fallback; the log must still be pi times a unit axis whose exp is R."""
    Rs = np.array([np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])])
    W = lie.so3_log(Rs)
    np.testing.assert_allclose(np.linalg.norm(W, axis=1), np.pi, atol=1e-12)
    np.testing.assert_allclose(np.abs(W), np.pi * np.eye(3), atol=1e-12)
    np.testing.assert_allclose(Rotation.from_rotvec(W).as_matrix(), Rs, atol=1e-12)


@pytest.mark.parametrize("turns", [2, -2, 3])
def test_se3_log_near_picks_the_branch_whole_turns_away(turns):
    """The reference lies `turns` whole turns beyond the principal log: that branch is returned,
    w = u (theta + 2 pi turns), and it is still a log of g."""
    u = np.array([0.0, 0.6, 0.8])
    theta = 1.0
    xi = np.array([0.2, -0.1, 0.3, *(u * theta)])
    g = lie.se3_exp(xi)
    reference = np.concatenate([xi[:3], u * (theta + 2.0 * np.pi * turns + 0.3)])
    out = lie.se3_log_near(g, reference)
    np.testing.assert_allclose(out[3:], u * (theta + 2.0 * np.pi * turns), atol=1e-12)
    np.testing.assert_allclose(lie.se3_exp(out), g, atol=1e-9)


def test_se3_log_near_of_a_half_turn_reads_only_the_rotation_block():
    """Near pi so3_log's symmetric part is used: the rotation handed to it must be exactly the
    3x3 block (a 4x3 or 3x4 slice cannot be symmetrised)."""
    u = np.array([0.3, -0.5, -0.8]) / np.linalg.norm([0.3, -0.5, -0.8])
    xi = np.array([0.1, 0.2, -0.3, *(u * (np.pi - 5e-4))])
    g = lie.se3_exp(xi)
    np.testing.assert_allclose(lie.se3_log_near(g, xi), xi, atol=1e-9)
