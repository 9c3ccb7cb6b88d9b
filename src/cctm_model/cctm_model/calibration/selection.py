"""Which of the requested parameters a calibration fits: the subsets compared by a k-fold
cross-validation over the TRAINING steps (the held-out steps judge the result and never
choose it), the parameters the data cannot see, and the pairs they cannot tell apart.

Why not always fit everything asked for: on a real rig a parameter the data do not determine
wanders to its search bound and takes the error of another (bending and torsion at their
bounds while the bending plane was off), and the held-out figure gets worse. The rule: the
subset with the lowest cross-validated tag RMS, or a smaller one within 2 % of it (fewer
parameters, less to go wrong), the nominal model (no parameter) among the candidates.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

__all__ = [
    "subset_table",
    "SubsetScore",
    "candidate_subsets",
    "choose_subset",
    "fold_masks",
    "confounded_pairs",
    "SLACK",
]

#: A smaller subset is preferred while its cross-validated RMS is within this share of the best.
SLACK = 0.02
#: Up to this many parameters every subset is tried; beyond, the full set and those with one
#: parameter left out.
_ALL_SUBSETS_UP_TO = 4


@dataclass(frozen=True)
class SubsetScore:
    """A candidate subset of the requested parameters and its cross-validated tag RMS [m]."""

    names: tuple[str, ...]
    cv_rms: float


def subset_table(scores: Sequence[SubsetScore]) -> str:
    """'nominal 10.9, bending 10.2, bending+length_scale 7.5' (cross-validated tag RMS, mm)."""
    return ", ".join(f"{'+'.join(sc.names) or 'nominal'} {1e3 * sc.cv_rms:.1f} mm" for sc in scores)


def candidate_subsets(names: Sequence[str]) -> list[tuple[str, ...]]:
    """The subsets compared: the empty one (the nominal model), then every non-empty subset
    in the requested order (4 names or fewer), else the full set and each set with one name
    left out."""
    names = tuple(names)
    if len(names) <= _ALL_SUBSETS_UP_TO:
        out = [c for r in range(1, len(names) + 1) for c in itertools.combinations(names, r)]
    else:
        out = [names] + [tuple(n for n in names if n != left) for left in names]
    return [()] + out


def fold_masks(n: int, folds: int, seed: int) -> list[np.ndarray]:
    """Boolean masks (n,) of ``folds`` disjoint left-out groups of n steps, drawn with ``seed``
    (leave-one-out when n <= folds)."""
    k = max(2, min(folds, n))
    order = np.random.default_rng([seed, 7]).permutation(n)
    masks = []
    for f in range(k):
        m = np.zeros(n, dtype=bool)
        m[order[f::k]] = True
        masks.append(m)
    return masks


def choose_subset(
    subsets: Sequence[tuple[str, ...]], cv_rms: Callable[[tuple[str, ...]], float], size: Callable
) -> tuple[tuple[str, ...], list[SubsetScore]]:
    """The chosen subset (module doc's rule) and every subset's score; ``size`` counts the
    scalars a subset fits (base_mount is six)."""
    scores = [SubsetScore(tuple(s), float(cv_rms(tuple(s)))) for s in subsets]
    finite = [sc for sc in scores if math.isfinite(sc.cv_rms)]
    if not finite:
        return (), scores
    best = min(sc.cv_rms for sc in finite)
    near = [sc for sc in finite if sc.cv_rms <= best * (1.0 + SLACK)]
    chosen = min(near, key=lambda sc: (size(sc.names), sc.cv_rms))
    return chosen.names, scores


def confounded_pairs(
    J: np.ndarray, names: Sequence[str], limit: float = 0.98
) -> list[tuple[str, str, float]]:
    """The pairs of parameters whose estimates correlate beyond ``limit`` (|rho|) under the
    Gauss-Newton covariance (J^T J)^-1 of the residual Jacobian J (m, p): the data move the
    residuals the same way for both, so they cannot be told apart."""
    cov = np.linalg.pinv(J.T @ J)
    d = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    out = []
    for i, j in itertools.combinations(range(len(names)), 2):
        if d[i] > 0 and d[j] > 0:
            rho = cov[i, j] / (d[i] * d[j])
            if abs(rho) > limit:
                out.append((names[i], names[j], float(rho)))
    return out
