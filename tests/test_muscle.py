"""Contraction model l(p): inverse, fit, monotonicity, and the shipped default muscle."""

import numpy as np
import pytest
import yaml
from helpers import CONFIG
from scipy import stats

from cctm_model import ContractionModel, NotMonotonicError, fit_contraction
from cctm_model.cli.fit_muscle import main as fit_muscle_main
from cctm_model.config import load_muscle
from cctm_model.estimation.muscle import read_calibration_csv

CSV = CONFIG / "calibration" / "muscle-free-contraction.csv"


def test_inverse_is_exact_on_the_range():
    m = load_muscle(CONFIG / "muscle.yaml").contraction
    p = np.linspace(*m.pressure_range, 1001)
    np.testing.assert_allclose(m.pressure(m.length(p)), p, rtol=0, atol=1e-6)  # Pa
    lengths = np.linspace(*m.length_range, 777)
    np.testing.assert_allclose(m.length(m.pressure(lengths)), lengths, rtol=0, atol=1e-13)
    assert m.pressure(m.length_range[0]) == pytest.approx(m.pressure_range[1], abs=1e-6)


def test_inverse_refuses_unreachable_lengths():
    m = load_muscle(CONFIG / "muscle.yaml").contraction
    lo, hi = m.length_range
    for bad in (lo - 1e-3, hi + 1e-3, np.nan):
        with pytest.raises(ValueError):
            m.pressure(bad)


def test_fit_recovers_an_exact_polynomial():
    coef = [0.45, -0.05, -0.03, 0.02, -0.004, 0.001]
    truth = ContractionModel(tuple(coef), (0.0, 400e3), 400e3)
    p = np.linspace(0, 400e3, 15)
    fitted = fit_contraction(p, truth.length(p), 5, (0.0, 400e3), 400e3)
    np.testing.assert_allclose(fitted.coefficients, coef, atol=1e-9)


def test_non_monotonic_polynomial_is_refused():
    with pytest.raises(NotMonotonicError, match="changes sign"):
        ContractionModel((0.45, 0.05, -0.2), (0.0, 1.0), 1.0)  # rises, then falls at x = 0.125
    with pytest.raises(NotMonotonicError):
        ContractionModel((0.45,), (0.0, 1.0), 1.0)


def test_monotonic_fit_when_the_unconstrained_one_is_not():
    p = np.linspace(0, 1, 12)
    l = 0.45 - 0.1 * p + 0.006 * np.sin(12 * p)  # wiggly data: the free quintic fit overshoots
    with pytest.raises(NotMonotonicError):
        ContractionModel(fit_contraction(p, l, 5, (0, 1), 1.0, monotonic=False).coefficients, (0, 1), 1.0)
    model = fit_contraction(p, l, 5, (0, 1), 1.0, monotonic=True)
    assert np.all(np.diff(model.length(np.linspace(0, 1, 5000))) < 0)


def test_default_muscle_is_the_fit_to_all_15_points(tmp_path):
    p, l, _ = read_calibration_csv(CSV)
    assert p.size == 15
    assert p[0] == 0 and p[-1] == pytest.approx(80 * 6894.757293168361)
    assert l[0] == pytest.approx(0.443)
    shipped = yaml.safe_load((CONFIG / "muscle.yaml").read_text())["contraction"]
    # independent least-squares fit with numpy's polynomial module
    x = p / shipped["pressure_scale"]
    reference = np.polynomial.polynomial.polyfit(x, l, 5)
    np.testing.assert_allclose(shipped["coefficients"], reference, rtol=1e-9, atol=1e-12)
    assert shipped["pressure_range"] == [0.0, 380e3]
    # and the one-command regeneration reproduces the shipped file
    out = tmp_path / "muscle.yaml"
    fit_muscle_main([str(CSV), "-o", str(out)])
    regenerated = yaml.safe_load(out.read_text())
    assert regenerated["contraction"]["coefficients"] == pytest.approx(shipped["coefficients"], rel=1e-12)
    # the loaded model's scale is written too (the default k_a into a new file)
    assert (
        regenerated["axial_stiffness"]
        == yaml.safe_load((CONFIG / "muscle.yaml").read_text())["axial_stiffness"]
    )
    stiffness = yaml.safe_load((CONFIG / "muscle.yaml").read_text())["stiffness"]
    assert stiffness == {"axial": 1.0, "shear": 10.0, "torsion": 0.0, "bending": stiffness["bending"]}
    assert 0.98e-4 <= stiffness["bending"] <= 1.5e-4


def test_an_unconstrained_fit_refuses_the_inverse_with_a_reason():
    """fit_contraction(monotonic=False) reports the raw least-squares polynomial, which may
    turn back on its range: its q(l) is refused by name, for one length and for a batch."""
    p = np.linspace(0.0, 4e5, 30)
    x = p / 1e5
    l = 0.2 - 0.01 * x + 0.004 * x**2  # turns back at 1.25e5 Pa
    free = fit_contraction(p, l, order=2, monotonic=False)
    assert free.length(2e5) == pytest.approx(0.2 - 0.02 + 0.016)  # the forward map is there
    for lengths in (0.19, np.full(200, 0.19)):
        with pytest.raises(NotMonotonicError) as err:
            free.pressure(lengths)
        assert str(err.value) == (
            "this contraction model was fitted with monotonic=False and is not checked to be "
            "monotonic: it has no inverse q(l); fit it with monotonic=True"
        )


# ------------------------------------------------------------ ContractionModel in depth
# ContractionModel.to_dict and slope, fit_contraction's defaults, input checks and messages,
# the unconstrained fit it reports, and the monotonic fit, against independent references:
# hand-derived polynomials, numpy's polynomial module, scipy's linear regression for the trend
# and margin, and the KKT conditions of the documented constrained least-squares problem (solved
# for the multipliers with numpy, not with the fit's SLSQP). (docs/mutation.md, section
# contraction.)


TRUTH = (0.45, -0.05, -0.03, 0.02, -0.004, 0.001)  # metres, x = p / 400 kPa; decreasing on [0, 400 kPa]
P_MAX = 400e3


def truth_length(p, scale=P_MAX):
    x = np.asarray(p, dtype=float) / scale
    return sum(c * x**k for k, c in enumerate(TRUTH))


def wiggly(increasing=False, convex=False, bump=False, p_min=0.0):
    """12 samples over p_min..380 kPa whose free quintic fit overshoots (not monotonic): a
    wiggle whose fit is held at the start of the range, or a bump in the middle (held near
    x = 0.26, between grid points of coarser or finer grids)."""
    p = np.linspace(p_min, 380e3, 12)
    x = p / 380e3
    if bump:
        l = 0.45 - 0.1 * x + 0.04 * np.exp(-(((x - 0.5) / 0.15) ** 2))
    else:
        l = 0.45 - 0.1 * x + 0.006 * np.sin(12 * x) + (0.04 * x**2 if convex else 0.0)
    return p, (0.9 - l if increasing else l)


# --- ContractionModel ----------------------------------------------------------------


def test_to_dict_is_the_contraction_mapping_of_muscle_yaml():
    shipped = yaml.safe_load((CONFIG / "muscle.yaml").read_text())["contraction"]
    d = load_muscle(CONFIG / "muscle.yaml").contraction.to_dict()
    assert d == shipped
    assert list(d) == ["model", "pressure_scale", "coefficients", "pressure_range", "source"]
    assert isinstance(d["coefficients"], list) and isinstance(d["pressure_range"], list)


def test_to_dict_round_trips_through_the_constructor():
    m = ContractionModel(TRUTH, (0.0, P_MAX), P_MAX, "hand")
    d = m.to_dict()
    assert d["model"] == "polynomial"
    again = ContractionModel(d["coefficients"], d["pressure_range"], d["pressure_scale"], d["source"])
    assert again == m and again.source == "hand"


def test_slope_is_the_hand_derivative_in_metres_per_pascal():
    m = ContractionModel(TRUTH, (0.0, P_MAX), P_MAX)
    p = np.array([0.0, 100e3, 250e3, 400e3])
    expected = sum(k * c * p ** (k - 1) / P_MAX**k for k, c in enumerate(TRUTH) if k > 0)
    np.testing.assert_allclose(m.slope(p), expected, rtol=1e-12, atol=0)
    assert m.slope(0.0) == pytest.approx(-0.05 / P_MAX, rel=1e-12)


# --- fit_contraction: inputs ---------------------------------------------------------


def test_fit_needs_order_plus_one_pairs_of_the_same_length():
    p = np.linspace(0, P_MAX, 6)
    fitted = fit_contraction(p, truth_length(p), 5, (0.0, P_MAX), P_MAX)  # exactly 6 points: interpolation
    np.testing.assert_allclose(fitted.coefficients, TRUTH, atol=1e-9)
    with pytest.raises(ValueError, match=r"^need at least 6 \(pressure, length\) pairs for order 5$"):
        fit_contraction(p[:5], truth_length(p[:5]), 5)
    with pytest.raises(ValueError, match=r"^need at least 4 \(pressure, length\) pairs for order 3$"):
        fit_contraction(np.linspace(0, P_MAX, 8), truth_length(np.linspace(0, P_MAX, 7)), 3)  # 8 against 7


@pytest.mark.parametrize("which", ["pressures", "lengths"])
def test_fit_refuses_non_finite_samples_by_name(which):
    p = np.linspace(0, P_MAX, 10)
    l = truth_length(p)
    (p if which == "pressures" else l)[3] = np.nan
    with pytest.raises(ValueError, match="^samples must be finite$"):
        fit_contraction(p, l, 5)


def test_fit_defaults_order_five_monotonic_no_source_and_the_data_range():
    p = np.linspace(0, P_MAX, 15)
    m = fit_contraction(p, truth_length(p))
    assert len(m.coefficients) == 6
    np.testing.assert_allclose(m.coefficients, TRUTH, atol=1e-9)
    assert m.source == ""
    assert m.pressure_range == (0.0, P_MAX) and all(type(v) is float for v in m.pressure_range)
    assert m.pressure_scale == P_MAX
    pw, lw = wiggly()
    assert np.all(
        np.diff(fit_contraction(pw, lw).length(np.linspace(0, 380e3, 5000))) < 0
    )  # monotonic by default


def test_fit_default_range_is_the_data_range_when_it_does_not_start_at_zero():
    p = np.linspace(50e3, 300e3, 10)
    m = fit_contraction(p, truth_length(p), 3)
    assert m.pressure_range == (50e3, 300e3)


def test_fit_scale_is_the_given_one_else_the_larger_of_range_top_and_data_top():
    p = np.linspace(0, 300e3, 12)
    l = truth_length(p)
    assert fit_contraction(p, l, 5, (0.0, P_MAX)).pressure_scale == P_MAX  # range reaches further
    assert fit_contraction(p, l, 5, (0.0, 200e3)).pressure_scale == 300e3  # data reach further
    m = fit_contraction(p, l, 5, (0.0, P_MAX), 100e3)
    assert m.pressure_scale == 100e3
    # the same polynomial in x' = p / 100 kPa: c_k' = c_k (100 / 400)^k
    np.testing.assert_allclose(m.coefficients, [c * 0.25**k for k, c in enumerate(TRUTH)], atol=1e-9)


def test_fit_of_single_precision_samples_is_done_in_double_precision():
    p32 = np.linspace(0, P_MAX, 15).astype(np.float32)
    l32 = truth_length(p32.astype(float)).astype(np.float32)
    reference = np.polynomial.polynomial.polyfit(p32.astype(float) / P_MAX, l32.astype(float), 5)
    m = fit_contraction(p32, l32, 5, (0.0, P_MAX), P_MAX)
    np.testing.assert_allclose(m.coefficients, reference, rtol=0, atol=1e-10)


@pytest.mark.parametrize("monotonic, data", [(True, "exact"), (True, "wiggly"), (False, "wiggly")])
def test_fit_keeps_the_source_on_every_path(monotonic, data):
    if data == "exact":
        p = np.linspace(0, P_MAX, 15)
        l = truth_length(p)
    else:
        p, l = wiggly()
    assert fit_contraction(p, l, 5, monotonic=monotonic, source="bench 3").source == "bench 3"


# --- fit_contraction: the unconstrained fit ---------------------------------------------


def test_the_unconstrained_fit_is_numpys_least_squares_even_when_not_monotonic():
    p, l = wiggly()
    free = fit_contraction(p, l, 5, (0.0, 380e3), 380e3, monotonic=False, source="s")
    reference = np.polynomial.polynomial.polyfit(p / 380e3, l, 5)
    np.testing.assert_allclose(free.coefficients, reference, rtol=0, atol=1e-12)
    assert (free.pressure_range, free.pressure_scale, free.source) == ((0.0, 380e3), 380e3, "s")
    grid = np.linspace(0, 380e3, 7)
    np.testing.assert_allclose(
        free.length(grid), np.polynomial.polynomial.polyval(grid / 380e3, reference), atol=1e-15
    )
    assert np.any(
        np.diff(free.length(np.linspace(0, 380e3, 5000))) > 0
    )  # it overshoots: that is why it is reported


# --- fit_contraction: the monotonic fit -------------------------------------------------


def kkt_violation(p, l, model, order=5):
    """How far ``model`` is from the optimum of the documented problem: least squares in
    x = p / scale subject to trend * dl/dx >= 1 % of |mean slope| on 401 points of the range,
    trend and mean slope from a linear regression. Returns (feasibility, relative stationarity
    residual, smallest multiplier, number of active constraints)."""
    scale = model.pressure_scale
    x = p / scale
    V = np.vander(x, order + 1, increasing=True)
    xg = np.linspace(model.pressure_range[0] / scale, model.pressure_range[1] / scale, 401)
    dV = np.array([[k * xi ** (k - 1) if k else 0.0 for k in range(order + 1)] for xi in xg])
    reg = stats.linregress(x, l)
    trend, margin = np.sign(reg.slope), 0.01 * abs(reg.slope)
    c = np.array(model.coefficients)
    slack = trend * (dV @ c) - margin
    gradient = V.T @ (V @ c - l)
    active = slack <= 1e-9 * abs(reg.slope)
    A = trend * dV[active]
    lam = np.linalg.lstsq(A.T, gradient, rcond=None)[0]
    residual = np.linalg.norm(A.T @ lam - gradient) / np.linalg.norm(V.T @ l)
    return slack.min() / margin, residual, lam.min() if lam.size else 0.0, int(active.sum())


@pytest.mark.parametrize(
    "increasing, convex, bump, p_min",
    [
        (False, False, False, 0.0),
        (True, False, False, 0.0),
        (False, True, False, 0.0),
        (False, False, True, 0.0),
        (False, False, True, 20e3),
    ],
)
def test_the_monotonic_fit_is_the_optimum_of_the_documented_constrained_problem(
    increasing, convex, bump, p_min
):
    p, l = wiggly(increasing, convex, bump, p_min)
    m = fit_contraction(p, l, 5, (p_min, 380e3))
    assert m.pressure_scale == 380e3
    feasibility, residual, lam_min, n_active = kkt_violation(p, l, m)
    assert n_active >= 1  # the constraint is what shapes it (the free fit is not monotonic)
    assert feasibility > -1e-9  # every grid slope at least the margin ...
    assert feasibility < 1e-6  # ... and the active ones exactly at it
    assert lam_min >= 0
    assert residual < 1e-8
    grid = np.linspace(p_min, 380e3, 5000)
    assert np.all(np.diff(m.length(grid)) > 0) if increasing else np.all(np.diff(m.length(grid)) < 0)


# --- the inverse's rounding slack and its messages ----------------------------------------


def long_muscle():
    """Free lengths 1.8 .. 2.0 m: the slack is relative to the longest length, 2 m."""
    return ContractionModel((2.0, -0.2), (0.0, P_MAX), P_MAX)


@pytest.mark.parametrize("n", [1, 20])  # the scalar path and the vectorised one
def test_the_inverse_accepts_rounding_slack_of_1e_12_relative_outside_the_length_range(n):
    short = load_muscle(CONFIG / "muscle.yaml").contraction  # lengths below 1 m: slack 1e-12 m
    lo, hi = short.length_range
    p_min, p_max = short.pressure_range
    np.testing.assert_array_equal(short.pressure(np.full(n, hi + 0.8e-12)), np.full(n, p_min))
    np.testing.assert_array_equal(short.pressure(np.full(n, lo - 1e-12)), np.full(n, p_max))  # the end itself
    for bad in (hi + 1.5e-12, lo - 1.5e-12):
        with pytest.raises(
            ValueError, match=r"^length outside the reachable range \[0\.35\d+, 0\.44\d+\] m$"
        ):
            short.pressure(np.full(n, bad))
    m = long_muscle()
    assert m.length_range == (1.8, 2.0)
    np.testing.assert_array_equal(m.pressure(np.full(n, 2.0 + 1.9e-12)), np.zeros(n))  # slack 2e-12 m
    np.testing.assert_array_equal(m.pressure(np.full(n, 1.8 - 1.9e-12)), np.full(n, P_MAX))
    with pytest.raises(ValueError, match=r"^length outside the reachable range \[1\.8, 2\] m$"):
        m.pressure(np.full(n, 2.0 + 3e-12))


@pytest.mark.parametrize("n", [1, 20])
def test_the_inverse_refuses_non_finite_lengths_by_name(n):
    m = ContractionModel(TRUTH, (0.0, P_MAX), P_MAX)
    for bad in (np.nan, np.inf):
        lengths = np.full(n, m.length(1e5))
        lengths[-1] = bad
        with pytest.raises(ValueError, match="^lengths must be finite$"):
            m.pressure(lengths)
