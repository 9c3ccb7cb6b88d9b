"""The least squares of a calibration: a chosen set of parameters fitted to chosen steps
(robust, in reference units, within the search bounds), their 1 sigma, and the notes on what
the fit could not determine."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..errors import CalibrationError
from .geometry import BASE_MOUNT_COMPONENTS, GEOMETRY_SCALARS, scalars_of
from .model_tags import TagModel
from .parameters import BOUNDS
from .selection import confounded_pairs

__all__ = ["Outcome", "Fitter", "progress_bar"]

#: A tag of a step whose loaded solve gave no finite shape sits this far off [m]: a large
#: residual the fit backs away from (it happens only far from any sensible parameters).
_FAILED_RESIDUAL = 1.0


def progress_bar(total, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, leave=False, disable=not enabled)


@dataclass
class Outcome:
    """One fit: every value, the fitted scalars' 1 sigma, those at a search bound and the
    scalars' residual Jacobian (in SI units) at the optimum."""

    values: dict[str, float]
    errors: dict[str, float]
    at_bound: tuple[str, ...]
    jacobian: np.ndarray
    scalars: tuple[str, ...]


class Fitter:
    """Robust least squares of a chosen set of parameters on chosen steps, in units of a
    reference per scalar (torsion's nominal 0 shares bending's, a massless arm's mass is
    0.1 kg, the geometry 0.1 rad or 1 cm); counts the residual evaluations."""

    _FALLBACK = {"torsion": None, "mass": 0.1, "tag_mounts": 0.1, "actuator_phase": 0.1}

    def __init__(self, model: TagModel, nominal: dict, loss_scale: float):
        self.model, self.nominal, self.scale = model, nominal, loss_scale
        self.evaluations = 0

    def ref(self, n: str) -> float:
        if self.nominal.get(n, 0.0) > 0:
            return self.nominal[n]
        if n == "torsion":
            return self.nominal["bending"]
        if n in BASE_MOUNT_COMPONENTS:
            return 0.1 if n in BASE_MOUNT_COMPONENTS[:3] else 0.01
        return self._FALLBACK[n]

    def residual_of(self, scalars, select):
        """x (in reference units) -> the residuals of the sightings of steps ``select``."""
        rows = select[self.model.rows]
        ref = np.array([self.ref(n) for n in scalars])

        def residual(x):
            self.evaluations += 1
            values = self.nominal | {n: float(v) for n, v in zip(scalars, x * ref)}
            r = self.model.tag_errors(self.model.tags(values, select), rows, values)
            return np.where(np.isfinite(r), r, _FAILED_RESIDUAL).ravel()

        return residual, ref

    def jacobian(self, names, select, x=None) -> np.ndarray:
        """(m, p) residual Jacobian per SI unit of each scalar, central differences."""
        scalars = scalars_of(names)
        residual, ref = self.residual_of(scalars, select)
        x = np.array([self.nominal[n] / self.ref(n) for n in scalars]) if x is None else x
        h = 1e-6 * np.maximum(np.abs(x), 1.0)
        cols = [(residual(x + e) - residual(x - e)) / (2 * e[j]) for j, e in enumerate(np.diag(h))]
        return np.stack(cols, axis=1) / ref if cols else np.zeros((residual(x).size, 0))

    def fit(self, names, select, progress: bool) -> Outcome:
        scalars = scalars_of(names)
        if not scalars:
            return Outcome(dict(self.nominal), {}, (), np.zeros((0, 0)), ())
        residual, ref = self.residual_of(scalars, select)
        lower = np.array([BOUNDS[n][0] for n in scalars]) / ref
        upper = np.array([BOUNDS[n][1] for n in scalars]) / ref
        loaded = self.model.loaded
        with progress_bar(None, "calibrating" + (" (loaded model)" if loaded else ""), progress) as bar:

            def counted(x):
                bar.update(1)
                return residual(x)

            x0 = np.clip(np.array([self.nominal[n] / self.ref(n) for n in scalars]), lower, upper)
            result = least_squares(
                counted, x0, bounds=(lower, upper), method="trf", x_scale="jac",
                loss="soft_l1", f_scale=self.scale, xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200,
                # loaded: differences well above the solver's tolerance (1e-10 L)
                diff_step=None if loaded is None else 1e-6,
            )  # fmt: skip
        if result.status < 0 or not np.all(np.isfinite(result.x)):
            raise CalibrationError(f"the calibration fit failed: {result.message}")
        values = self.nominal | {n: float(v) for n, v in zip(scalars, result.x * ref)}
        span = upper - lower
        at = tuple(
            n
            for n, x, lo, hi, w in zip(scalars, result.x, lower, upper, span)
            if abs(x - lo) <= 1e-6 * w or abs(x - hi) <= 1e-6 * w
        )
        J = self.jacobian(names, select, result.x)
        return Outcome(values, _standard_errors(residual(result.x), J, scalars), at, J, scalars)


def _standard_errors(r: np.ndarray, J: np.ndarray, scalars) -> dict[str, float]:
    """1 sigma [SI] of each fitted scalar from the Gauss-Newton covariance of the plain least
    squares (J per SI unit; least_squares' own is the robust loss's). NaN without degrees of
    freedom."""
    dof = r.size - len(scalars)
    cov = (r @ r / dof) * np.linalg.pinv(J.T @ J) if dof > 0 else np.full((len(scalars),) * 2, np.nan)
    return {n: float(math.sqrt(max(cov[j, j], 0.0))) for j, n in enumerate(scalars)}


def note_fit(outcome: Outcome, notes: list[str]) -> None:
    """Notes on the fitted scalars: those poorly determined (1 sigma above 25 % of the value,
    or of the reference scale for a value near 0), and the pairs the data cannot tell apart."""
    vague = []
    for n in outcome.scalars:
        v, e = outcome.values[n], outcome.errors[n]
        scale = (
            abs(v) if n not in GEOMETRY_SCALARS and abs(v) > 0 else (0.05 if n in GEOMETRY_SCALARS else 1.0)
        )
        if n == "torsion" and abs(v) < 1e-7:
            scale = 1e-5
        if not e < 0.25 * scale:
            vague.append(n)
    if vague:
        # e.g. shear with bending on one-muscle sweeps: both mainly set how far the arm bends
        notes.append(
            f"poorly determined by these data (1 sigma above 25 %): {', '.join(vague)}; "
            "fit fewer parameters or record more varied steps"
        )
    for a, b, rho in confounded_pairs(outcome.jacobian, outcome.scalars):
        notes.append(
            f"warning: the data cannot tell {a} and {b} apart (correlation {rho:+.3f}): their sum or "
            "difference is fitted, not each; fit one of them"
        )
