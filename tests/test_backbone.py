"""Backbone geometry (cctm_model.kinematics.backbone): the shape of hand-derived twists in
every input form ((6,), (N, 6), (N, M, 6)), the poses against the closed form of a circle and
against expm of the hand-built se(3) matrix, and the arc coefficients against their series
summed in 50-digit decimals. No expected value is computed with the implementation's own
formula. (docs/mutation.md, section geometry, lists the mutants these tests were written for.)"""

from __future__ import annotations

import math
import warnings
from decimal import Decimal, getcontext

import numpy as np
import pytest
from helpers import hat
from scipy.linalg import expm

from cctm_model.kinematics import backbone as geometry
from cctm_model.kinematics.backbone import backbone_poses, backbone_shape

FIELDS = ("arc_length", "curvature", "bending_plane_angle", "torsion", "helix_radius", "helix_pitch")

# (twist [v, w], hand-derived arc length, curvature, bending-plane angle, torsion, radius, pitch)
NAN = math.nan
SHAPES = [
    # v = (2, 3, 6), |v| = 7; w = (6, -2, 3), |w| = 7; w . v = 24; w x v = (-21, -30, 22),
    # |w x v|^2 = 49 * 49 - 24^2 = 1825 (Lagrange); w x t = (w x v) / 7 -> angle atan2(22, -30)
    (
        [2.0, 3.0, 6.0, 6.0, -2.0, 3.0],
        7.0,
        math.sqrt(1825) / 7,
        math.atan2(22, -30),
        24 / 7,
        math.sqrt(1825) / 49,
        2 * math.pi * 24 / 49,
    ),
    # a planar arc: length 0.4 along x, bending about z at 2 rad per arm length, towards +y
    ([0.4, 0.0, 0.0, 0.0, 0.0, 2.0], 0.4, 2.0, 0.0, 0.0, 0.2, 0.0),
    # bending about -y: the tip turns towards +z
    ([0.4, 0.0, 0.0, 0.0, -2.0, 0.0], 0.4, 2.0, math.pi / 2, 0.0, 0.2, 0.0),
    # twisting about its own axis only: no curvature, torsion w . v / |v| = 1.5, a helix of radius 0
    ([0.5, 0.0, 0.0, 1.5, 0.0, 0.0], 0.5, 0.0, 0.0, 1.5, 0.0, 2 * math.pi * 0.75 / 2.25),
    # straight: no helix axis
    ([0.3, 0.0, 0.0, 0.0, 0.0, 0.0], 0.3, 0.0, 0.0, 0.0, NAN, NAN),
    # no length, only rotation: a point turning in place
    ([0.0, 0.0, 0.0, 0.0, 0.0, 3.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    # nothing at all
    ([0.0] * 6, 0.0, 0.0, 0.0, 0.0, NAN, NAN),
]


def check_shape(shape, expected, index=()):
    for name, want in zip(FIELDS, expected):
        got = np.asarray(getattr(shape, name))[index]
        assert got.dtype == np.float64, name
        if math.isnan(want):
            assert np.isnan(got), (name, got)
        else:
            assert got == pytest.approx(want, rel=1e-14, abs=1e-15), (name, got, want)


@pytest.mark.parametrize("case", SHAPES, ids=[str(c[0]) for c in SHAPES])
def test_shape_of_one_twist_against_the_hand_derivation(case):
    xi, *expected = case
    shape = backbone_shape(np.array(xi))
    for name in FIELDS:
        assert isinstance(getattr(shape, name), float), name
    check_shape(shape, expected)


def test_shape_of_a_batch_and_of_a_nested_batch_against_the_hand_derivation():
    xis = np.array([c[0] for c in SHAPES] + [SHAPES[0][0]])  # 8 twists
    expected = [c[1:] for c in SHAPES] + [SHAPES[0][1:]]
    flat = backbone_shape(xis)
    for k, want in enumerate(expected):
        check_shape(flat, want, (k,))
    nested = backbone_shape(xis.reshape(2, 4, 6))
    for name in FIELDS:
        assert np.asarray(getattr(nested, name)).shape == (2, 4), name
    for k, want in enumerate(expected):
        check_shape(nested, want, (k // 4, k % 4))
    tall = backbone_shape(xis.reshape(4, 2, 6))  # N, M with M != 6 - 4
    for k, want in enumerate(expected):
        check_shape(tall, want, (k // 2, k % 2))


def test_a_batch_of_lists_is_a_batch_of_twists():
    shape = backbone_shape([SHAPES[1][0], SHAPES[2][0]])
    np.testing.assert_allclose(shape.bending_plane_angle, [0.0, math.pi / 2], rtol=0, atol=1e-15)


# ------------------------------------------------------------------ poses


def circle(L, k, s):
    """The poses of a planar arc of length L bending about z at k rad per unit s, closed form."""
    s = np.asarray(s, dtype=float)
    out = np.zeros(s.shape + (4, 4))
    th = s * k
    out[..., 0, 0] = out[..., 1, 1] = np.cos(th)
    out[..., 1, 0] = np.sin(th)
    out[..., 0, 1] = -np.sin(th)
    out[..., 2, 2] = out[..., 3, 3] = 1.0
    out[..., 0, 3] = L * np.sin(th) / k
    out[..., 1, 3] = L * 2.0 * np.sin(th / 2) ** 2 / k  # L (1 - cos th) / k without cancellation
    return out


@pytest.mark.parametrize(
    "k, s",
    [
        (2.0, np.linspace(0.0, 1.0, 5)),  # closed form
        (9.9e-5, np.linspace(0.0, 1.0, 5)),  # series (s k < 1e-4)
        (9.9e-5, np.array([0.0, 0.5e4, 1.0e4])),  # small rate, long arc: closed form again
        (9.9e-5, np.array([-1.0e4, 0.0])),  # the same backwards
    ],
)
def test_poses_of_a_circle_against_its_closed_form(k, s):
    L = 0.4
    xi = np.array([L, 0.0, 0.0, 0.0, 0.0, k])
    want = circle(L, k, s)
    for got in (
        backbone_poses(xi, s),
        backbone_poses(xi[None], s)[0],
        backbone_poses(np.stack([xi, xi]).reshape(1, 2, 6), s)[0, 1],
    ):
        assert got.shape == (len(s), 4, 4)
        np.testing.assert_array_equal(got[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (len(s), 4)))
        np.testing.assert_allclose(got[..., :3, :3], want[..., :3, :3], rtol=0, atol=2e-16)
        # the entries only the coefficients a (rotation) and b (position) make, relative
        np.testing.assert_allclose(got[..., 1, 0], want[..., 1, 0], rtol=1e-15, atol=0)
        np.testing.assert_allclose(got[..., 1, 3], want[..., 1, 3], rtol=1e-15, atol=0)
        np.testing.assert_allclose(got[..., 0, 3], want[..., 0, 3], rtol=1e-15, atol=1e-300)


GENERAL = [
    np.array([0.21, -0.13, 0.05, 0.7, -1.9, 2.3]),
    np.array([-0.3, 0.17, 0.44, -2.1, 0.8, -0.6]),
    np.array([0.25, 0.02, -0.03, 3e-5, -2e-5, 4e-5]),  # slow rotation: the series
]


@pytest.mark.parametrize("xi", GENERAL, ids=["a", "b", "slow"])
def test_poses_of_a_general_twist_are_the_exponential_of_its_hat_matrix(xi):
    s = np.array([0.0, 0.3, 1.0, -0.7])
    want = np.array([expm(hat(t * xi)) for t in s])
    np.testing.assert_allclose(backbone_poses(xi, s), want, rtol=0, atol=2e-15)


def test_a_batch_mixing_slow_and_fast_twists_is_each_twists_poses():
    s = np.array([0.0, 0.3, 1.0])
    xis = np.stack(GENERAL + [GENERAL[2] * 0.5, GENERAL[0] * 2.0, np.zeros(6)])
    want = np.array([[expm(hat(t * xi)) for t in s] for xi in xis])
    np.testing.assert_allclose(backbone_poses(xis, s), want, rtol=0, atol=4e-15)
    np.testing.assert_allclose(
        backbone_poses(xis.reshape(2, 3, 6), s), want.reshape(2, 3, 3, 4, 4), rtol=0, atol=4e-15
    )


def test_a_batch_with_still_twists_computes_no_division_by_zero():
    """The series rows of a batch (here |w| = 0 and |w| = 1e-9) get a placeholder rate in the
    closed form, which is computed for every row: numpy warns of nothing."""
    xis = np.stack(
        [np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]), np.array([0.3, 0.0, 0.0, 0.0, 0.0, 1e-9]), GENERAL[0]]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        poses = backbone_poses(xis, np.array([0.0, 0.5, 1.0]))
    np.testing.assert_array_equal(poses[0, :, 0, 3], [0.0, 0.15, 0.3])


def test_no_arc_positions_give_no_poses():
    slow = GENERAL[2]
    assert backbone_poses(slow, np.array([])).shape == (0, 4, 4)
    assert backbone_poses(np.stack([slow, GENERAL[0]]), np.array([])).shape == (2, 0, 4, 4)


# ------------------------------------------------------------------ the arc coefficients

getcontext().prec = 60


def series(theta: Decimal, first: int) -> Decimal:
    """sum over n >= 0 of (-1)^n theta^(first + 2n) / (first + 2n)!, to 60 digits."""
    total, n = Decimal(0), first
    term = theta**first / math.factorial(first)
    while abs(term) > Decimal(10) ** -80:
        total += term
        term = -term * theta * theta / ((n + 1) * (n + 2))
        n += 2
    return total


def reference(t: float, s: float) -> tuple[float, float, float]:
    """a = sin(s t) / t, b = (1 - cos(s t)) / t^2, c = (s t - sin(s t)) / t^3, in decimals."""
    T, S = Decimal(t), Decimal(s)
    th = T * S
    a = series(th, 1) / T
    b = series(th, 2) / T**2  # 1 - cos = th^2/2! - th^4/4! + ...
    c = series(th, 3) / T**3  # th - sin = th^3/3! - th^5/5! + ...
    return float(a), float(b), float(c)


@pytest.mark.parametrize("t", [9.9e-5, 3e-5, 1e-7])
def test_the_series_coefficients_are_exact_to_double_precision(t):
    s = np.array([0.0, 0.25, 0.5, 1.0, -1.0])
    for coef in (geometry._arc_coefficients(t, s), geometry._arc_coefficients(np.array([t, 1.0]), s)[0]):
        np.testing.assert_array_equal(coef[0], 1.0)
        np.testing.assert_array_equal(coef[1], s)
        for j, sj in enumerate(s):
            a, b, c = reference(t, sj)
            assert coef[2, j] == pytest.approx(a, rel=3e-16, abs=0), ("a", sj)
            assert coef[3, j] == pytest.approx(b, rel=3e-16, abs=0), ("b", sj)
            assert coef[4, j] == pytest.approx(c, rel=3e-16, abs=0), ("c", sj)


@pytest.mark.parametrize("t", [0.5, 2.0])
def test_the_closed_form_coefficients_match_their_series(t):
    s = np.array([0.0, 0.5, 1.0, -1.0])
    for coef in (geometry._arc_coefficients(t, s), geometry._arc_coefficients(np.array([1e-6, t]), s)[1]):
        for j, sj in enumerate(s):
            a, b, c = reference(t, sj)
            assert coef[2, j] == pytest.approx(a, rel=1e-15, abs=1e-300), ("a", sj)
            assert coef[3, j] == pytest.approx(b, rel=1e-15, abs=1e-300), ("b", sj)
            assert coef[4, j] == pytest.approx(c, rel=1e-12, abs=1e-300), ("c", sj)
