"""Hysteresis of the muscles' free lengths: a play (backlash) operator with memory.

Static friction in a pneumatic muscle's braid makes its free length depend on the way the
pressure reached its value: a contracting muscle (pressure rising) stops a little longer
than its frictionless length l(p), an extending one (pressure falling) a little shorter.
:class:`PlayOperator` models it on the lengths; the simulators (the synthetic bags and
cctm_sim_driver's camera) put their truth's lengths through it.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import CctmError

__all__ = ["PlayOperator"]


class PlayOperator:
    """Backlash (play) operator of width ``width`` [m] on each of n signals, with memory.

    The output y stays where it is while the input x moves within x - width/2 <= y <=
    x + width/2, and is dragged along at the edge of that band otherwise:
    y <- clip(y, x - width/2, x + width/2). Applied to a muscle's free length it is static
    friction in the braid: a contracting muscle (pressure rising) stops width/2 longer than
    its frictionless length l(p), an extending one (pressure falling) width/2 shorter, so one
    pressure reached rising and falling gives lengths width apart; a reversal smaller than
    width moves nothing. The first input is taken as is (no history yet). width 0: y = x.
    A width that is negative or not finite is a CctmError (a ValueError).
    """

    def __init__(self, width: float, n: int):
        width = float(width)
        if not (math.isfinite(width) and width >= 0):
            raise CctmError(f"hysteresis width must be finite and >= 0 m, got {width!r}")
        self.width = width
        self.n = int(n)
        self.state: np.ndarray | None = None

    def __call__(self, x) -> np.ndarray:
        """The output (n,) for the next input (n,), updating the memory."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,):
            raise CctmError(f"play operator input must have shape ({self.n},), got {x.shape}")
        half = 0.5 * self.width
        self.state = x.copy() if self.state is None else np.clip(self.state, x - half, x + half)
        return self.state.copy()

    def reset(self) -> None:
        """Forget the history: the next input is taken as is."""
        self.state = None
