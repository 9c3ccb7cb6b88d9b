"""Parameter declaration with descriptors (type, range, description) and validation on set."""

from __future__ import annotations

from typing import Any, Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node

_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}
_ARRAY_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE_ARRAY,
    str: ParameterType.PARAMETER_STRING_ARRAY,
    int: ParameterType.PARAMETER_INTEGER_ARRAY,
    bool: ParameterType.PARAMETER_BOOL_ARRAY,
}

Validator = Callable[[Any], "str | None"]


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    type_: type | None = None,
    array_of: type | None = None,
    range_: tuple | None = None,
    read_only: bool = False,
    constraints: str = "",
) -> Any:
    """Declare ``name`` with a full descriptor and return its (possibly overridden) value.

    ``range_`` is (min, max) or (min, max, step) for int/float parameters; rclpy itself then
    refuses out-of-range values, at start-up and on set.
    """
    if array_of is not None:
        ptype = _ARRAY_TYPES[array_of]
    else:
        ptype = _TYPES[type_ or type(default)]
    desc = ParameterDescriptor(name=name, type=ptype, description=description, read_only=read_only, additional_constraints=constraints)
    if range_ is not None:
        lo, hi, *step = range_
        if ptype == ParameterType.PARAMETER_INTEGER:
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=int(step[0]) if step else 1)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=float(step[0]) if step else 0.0)]
    return node.declare_parameter(name, default, desc).value


def install_validators(node: Node, validators: dict[str, Validator], on_change: Callable[[dict], None] | None = None) -> None:
    """Refuse parameter updates whose validator returns a reason; then call ``on_change``
    with {name: value} of the accepted updates (after they are applied)."""

    def check(params) -> SetParametersResult:
        for p in params:
            v = validators.get(p.name)
            if v is not None:
                reason = v(p.value)
                if reason:
                    node.get_logger().warning(f"refused {p.name}={p.value!r}: {reason}")
                    return SetParametersResult(successful=False, reason=f"{p.name}: {reason}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)
    if on_change is not None:
        node.add_post_set_parameters_callback(lambda params: on_change({p.name: p.value for p in params}))
