"""The product of exponentials of sections in series, and its body-frame Jacobian (pure
numpy, batched). The one implementation of the chain: multi-section arms, their tag
predictions and the tip Jacobians all go through :func:`chain_bases` / :func:`chain_pose`.

A tip pose built from sections in series,

    T = link_1 exp(xi_1^) link_2 exp(xi_2^) ... link_S exp(xi_S^),

with each section's twist xi_i a function of its own actuators' pressures p_i, changes to
first order as T(p + dp) = T(p) exp((J dp)^) with the body-frame Jacobian

    J = [ Ad(rest_1)^-1 Jr(xi_1) dxi_1/dp_1 | ... | Ad(rest_S)^-1 Jr(xi_S) dxi_S/dp_S ],

where rest_i = link_{i+1} exp(xi_{i+1}^) ... link_S exp(xi_S^) is the chain after section i
(the identity for the last) and Jr the right Jacobian of the SE(3) exponential
(:func:`cctm_model.lie.se3_right_jacobian`): perturbing xi_i gives
exp(xi_i + dxi_i) = exp(xi_i) exp(Jr dxi_i), and a body twist delta at the end of section i
is the body twist Ad(rest_i)^-1 delta at the tip. A single-section arm is the case of one
identity link, J = Jr(xi) dxi/dp.

The signatures of :func:`chain_jacobian`, :func:`chain_pose` and :func:`chain_bases` are
stable: code outside this module (multi-section arms, planners) calls them.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .se3 import adjoint_inverse, se3_exp, se3_right_jacobian

__all__ = ["chain_bases", "chain_pose", "chain_jacobian"]


def _check(links, twists, twist_jacobians=None):
    if len(links) != len(twists) or (twist_jacobians is not None and len(twist_jacobians) != len(twists)):
        raise ValueError("links, twists (and twist_jacobians) need one entry per section")
    if not twists:
        raise ValueError("a chain needs at least one section")
    links = [np.asarray(L, dtype=float) for L in links]
    twists = [np.asarray(x, dtype=float) for x in twists]
    for i, (L, x) in enumerate(zip(links, twists)):
        if L.shape[-2:] != (4, 4):
            raise ValueError(f"links[{i}] must be (..., 4, 4), got {L.shape}")
        if x.shape[-1:] != (6,):
            raise ValueError(f"twists[{i}] must be (..., 6), got {x.shape}")
    return links, twists


def _steps(links, twists):
    """Yield (B_i, exp(xi_i^)) along the chain: B_0 = link_1, B_i = B_{i-1} exp(xi_{i-1}^) link_i."""
    B = E = None
    for L, x in zip(links, twists):
        B = L if E is None else B @ E @ L
        E = se3_exp(x)
        yield B, E


def chain_bases(links: Sequence, twists: Sequence) -> np.ndarray:
    """The base frame of every section: B_1 = link_1, B_i = B_{i-1} exp(xi_{i-1}^) link_i.
    links: S entries (4, 4) or (..., 4, 4) (or an (S, 4, 4) array); twists: S entries (6,)
    or (..., 6) [m, rad], all broadcast together -> (..., S, 4, 4)."""
    links, twists = _check(links, twists)
    bases = [B for B, _ in _steps(links, twists)]
    shape = np.broadcast_shapes(*(B.shape for B in bases))
    return np.stack([np.broadcast_to(B, shape) for B in bases], axis=-3)


def chain_pose(links: Sequence, twists: Sequence) -> np.ndarray:
    """T = link_1 exp(xi_1^) ... link_S exp(xi_S^): links (4, 4) or (..., 4, 4), twists
    (6,) or (..., 6) [m, rad], all broadcast together -> (..., 4, 4)."""
    links, twists = _check(links, twists)
    for B, E in _steps(links, twists):
        pass
    return B @ E


def chain_jacobian(links: Sequence, twists: Sequence, twist_jacobians: Sequence) -> np.ndarray:
    """Body-frame tip Jacobian of T = link_1 exp(xi_1^) link_2 exp(xi_2^) ... (see the
    module docstring): T(p + dp) ~ T(p) exp((J dp)^).

    links[i]: (4, 4) or (..., 4, 4), the fixed transform before section i.
    twists[i]: (6,) or (..., 6), section i's twist [v (m), w (rad)].
    twist_jacobians[i]: (6, n_i) or (..., 6, n_i), d xi_i / d p_i (e.g. per Pa).
    Returns (..., 6, sum n_i), the columns section by section; leading axes broadcast.
    """
    links, twists = _check(links, twists, twist_jacobians)
    tjs = [np.asarray(j, dtype=float) for j in twist_jacobians]
    for i, j in enumerate(tjs):
        if j.ndim < 2 or j.shape[-2] != 6:
            raise ValueError(f"twist_jacobians[{i}] must be (..., 6, n_i), got {j.shape}")
    blocks = [None] * len(twists)
    rest = None  # the chain after section i: link_{i+1} exp(xi_{i+1}) ...
    for i in range(len(twists) - 1, -1, -1):
        block = se3_right_jacobian(twists[i]) @ tjs[i]
        if rest is not None:
            block = adjoint_inverse(rest) @ block
        blocks[i] = block
        if i > 0:  # the first section's own pose is never needed
            step = links[i] @ se3_exp(twists[i])
            rest = step if rest is None else step @ rest
    if len(blocks) == 1:
        return blocks[0]
    shape = np.broadcast_shapes(*(b.shape[:-2] for b in blocks))
    return np.concatenate([np.broadcast_to(b, shape + b.shape[-2:]) for b in blocks], axis=-1)
