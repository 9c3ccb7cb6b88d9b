"""Contraction model l(p): inverse, fit, monotonicity, and the shipped default muscle."""

import numpy as np
import pytest
import yaml
from helpers import CONFIG

from cctm_model import ContractionModel, NotMonotonicError, fit_contraction
from cctm_model.cli.fit_muscle import main as fit_muscle_main
from cctm_model.config.spec import load_muscle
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
