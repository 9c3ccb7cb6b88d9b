"""Node policy, pure classes beside the core: assembling pressure sets (pressure_set),
setpoint ramps (setpoint_ramp), rate limits (rate_limit), whether captures still arrive
(capture_watch)."""

from .capture_watch import (
    CaptureCheck,
    CaptureWatch,
    check_timeout,
)
from .pressure_set import (
    InputCheck,
    Level,
    PressureSet,
    PressureSetAssembler,
    Transition,
)
from .rate_limit import (
    RateLimiter,
    check_rate,
)
from .setpoint_ramp import (
    SetpointRamp,
    check_limits,
)

__all__ = [
    "CaptureCheck",
    "CaptureWatch",
    "InputCheck",
    "Level",
    "PressureSet",
    "PressureSetAssembler",
    "RateLimiter",
    "SetpointRamp",
    "Transition",
    "check_limits",
    "check_rate",
    "check_timeout",
]
