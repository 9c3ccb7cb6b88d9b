"""Parameter declaration with descriptors (type, range, description) and validation on set."""

from __future__ import annotations

from typing import Any, Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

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
    if isinstance(default, (list, tuple)) and len(default) == 0:
        # rclpy infers the type from the default value and takes [] for a BYTE_ARRAY, which then
        # refuses a string-array override; declare by type instead (value None when not given).
        value = node.declare_parameter(name, Parameter.Type(ptype), desc).value
        return [] if value is None else value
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


# --- node start-up (shared by every cctm node) ------------------------------------------


class StartupError(Exception):
    """A node cannot start with the parameters it was given (logged, exit code 2)."""


def check_values(node: Node, validators: dict[str, Validator]) -> None:
    """Run ``validators`` on the current values (start-up overrides, which on-set callbacks
    installed after the declarations never see); raise StartupError naming every problem."""
    problems = []
    for name, v in validators.items():
        reason = v(node.get_parameter(name).value)
        if reason:
            problems.append(f"{name}: {reason}")
    if problems:
        raise StartupError("invalid parameter(s): " + "; ".join(problems))


def declare_arm(node: Node):
    """Declare the read-only ``arm_config`` parameter and load the arm it names.

    Raises StartupError when it is empty and ConfigError (naming the file) when it is bad.
    The core's RankDeficiencyWarning (planar arms) goes to the node's log.
    """
    import warnings

    from ..model import ArmModel

    path = declare(node, "arm_config", "", "Path to the arm YAML (config/arms/<arm>.yaml).", read_only=True)
    if not path:
        raise StartupError("parameter arm_config is required (path to an arm YAML such as config/arms/helical_50mm.yaml)")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        arm = ArmModel.from_yaml(path)
    for w in caught:
        node.get_logger().warning(str(w.message))
    node.get_logger().info(f"arm {arm.name!r} from {path}: actuators {', '.join(arm.actuator_names)}")
    return arm


def run_node(factory: Callable[[], Node], name: str, args=None) -> int:
    """init, build the node, spin until Ctrl-C / shutdown, clean up; return the exit code.

    0 on a normal stop (SIGINT included, no traceback); 2 when the node cannot start
    (ConfigError, StartupError, or a parameter override rclpy refuses), after logging why.
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException

    from ..config import ConfigError

    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, StartupError, ParameterException) as exc:
        logger = node.get_logger() if node is not None else rclpy.logging.get_logger(name)
        logger.fatal(f"cannot start: {exc}")
        code = 2
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # already torn down by a shutdown racing with us
                pass
        rclpy.try_shutdown()
    return code
