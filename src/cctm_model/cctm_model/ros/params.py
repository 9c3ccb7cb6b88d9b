"""ROS parameters of the cctm nodes: declaration with a descriptor (type, range, description),
validation at start-up and on set, and the two every node shares (arm_config, regulator topics)."""

from __future__ import annotations

import copy
import math
import warnings
from typing import Any, Callable

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..arm.single_section import ArmModel
from ..topics import regulator_topics as default_regulator_topics
from .runtime import StartupError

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
    desc = ParameterDescriptor(
        name=name,
        type=ptype,
        description=description,
        read_only=read_only,
        additional_constraints=constraints,
    )
    if range_ is not None:
        lo, hi, *step = range_
        if ptype == ParameterType.PARAMETER_INTEGER:
            desc.integer_range = [
                IntegerRange(from_value=int(lo), to_value=int(hi), step=int(step[0]) if step else 1)
            ]
        else:
            desc.floating_point_range = [
                FloatingPointRange(
                    from_value=float(lo), to_value=float(hi), step=float(step[0]) if step else 0.0
                )
            ]
    if isinstance(default, (list, tuple)) and len(default) == 0:
        return _declare_empty_array(node, name, Parameter.Type(ptype), desc)
    return node.declare_parameter(name, default, desc).value


def _declare_empty_array(node: Node, name: str, ptype: Parameter.Type, desc: ParameterDescriptor) -> list:
    """Declare an array parameter whose default is [] so that it always reads back typed.

    rclpy infers a type from the default value and takes [] for a BYTE_ARRAY (which then
    refuses a string-array override), so declare by type instead. Declared by type and not
    overridden, the parameter stays unset (get_parameter raises, a remote get_parameters
    answers nothing): give it a typed [] at once. rclpy refuses every set of a read-only
    parameter, that first one included, so it becomes read-only only after it has its value.
    """
    read_only = desc.read_only
    desc.read_only = False
    value = node.declare_parameter(name, ptype, desc).value
    if value is None:
        result = node.set_parameters([Parameter(name, ptype, [])])[0]
        if not result.successful:  # only a callback installed before the declaration could refuse
            raise StartupError(f"cannot initialise {name} to []: {result.reason}")
        value = []
    if read_only:
        final = copy.deepcopy(desc)
        final.read_only = True
        node.set_descriptor(name, final)
    return value


def install_validators(
    node: Node, validators: dict[str, Validator], on_change: Callable[[dict], None] | None = None
) -> None:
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


def install_joint_check(
    node: Node, names: tuple[str, ...], check: Validator, what: str = "parameter change"
) -> None:
    """Refuse a set that leaves the parameters ``names`` inconsistent with each other.

    When a set touches any of them, ``check`` gets {name: value} of all of them, the pending
    values over the current ones (several may come in one atomic set), and returns the
    reason to refuse or None; a refusal is logged as "refused <what>: <reason>".
    """

    def joint(params) -> SetParametersResult:
        pending = {p.name: p.value for p in params if p.name in names}
        if pending:
            reason = check({n: pending[n] if n in pending else node.get_parameter(n).value for n in names})
            if reason:
                node.get_logger().warning(f"refused {what}: {reason}")
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(joint)


def reason(check: Callable[..., Any], *args) -> str | None:
    """The message of the ValueError that ``check(*args)`` raises, or None: a core check
    (the one rule, with its message) used as a parameter validator."""
    try:
        check(*args)
    except ValueError as exc:
        return str(exc)
    return None


def count_problem(values, n: int, what: str, each: str) -> str | None:
    """The reason a list that must be empty or hold ``n`` entries (one per ``each``) is not, or None."""
    if len(values) not in (0, n):
        return f"needs 0 or {n} {what} (one per {each}), got {len(values)}"
    return None


def per_actuator_problem(
    values, actuator_names, valid: Callable[[float], bool] = math.isfinite, requirement: str = "finite"
) -> str | None:
    """The reason a list of values that must be empty or hold one per actuator, each
    ``valid``, is not ("values must be <requirement>"), or None."""
    reason = count_problem(values, len(actuator_names), "values", f"actuator: {', '.join(actuator_names)}")
    if reason:
        return reason
    if not all(valid(x) for x in values):
        return f"values must be {requirement}"
    return None


# --- start-up ---------------------------------------------------------------------------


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


def declare_arm(node: Node, *, multi_section: bool = False):
    """Declare the read-only ``arm_config`` parameter and load the arm it names.

    Raises StartupError when it is empty and ConfigError (naming the file) when it is bad.
    The core's RankDeficiencyWarning (planar arms) goes to the node's log. A multi-section
    arm is a StartupError unless the node supports one (``multi_section``), and then also
    when its sections have different pressure ranges (the nodes' pressure checks need one).
    """
    path = declare(
        node,
        "arm_config",
        "",
        "The arm YAML: a path (config/arms/<arm>.yaml), "
        "package://cctm_model/config/arms/<arm>.yaml or an installed arm's name (helical_50mm).",
        read_only=True,
    )
    if not path:
        raise StartupError(
            "parameter arm_config is required (an arm YAML such as config/arms/helical_50mm.yaml, "
            "package://cctm_model/config/arms/helical_50mm.yaml or helical_50mm)"
        )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        arm = ArmModel.from_yaml(path)
    for w in caught:
        node.get_logger().warning(str(w.message))
    if arm.n_sections > 1:
        names = ", ".join(s.name for s in arm.sections)
        sections = f"arm {arm.name!r} ({path}) has {arm.n_sections} sections ({names})"
        if not multi_section:
            raise StartupError(f"{sections}: {node.get_name()} supports single-section arms only")
        try:
            arm.pressure_limits
        except ValueError as exc:
            raise StartupError(
                f"{sections} with different pressure ranges, which {node.get_name()} does not support: {exc}"
            ) from None
    node.get_logger().info(f"arm {arm.name!r} from {path}: actuators {', '.join(arm.actuator_names)}")
    return arm


def declare_load(node: Node, arm, what: str) -> tuple[list[float], float, dict[str, Validator]]:
    """Declare ``gravity`` (3 floats [m/s^2], arm base frame, default zero) and ``tip_mass``
    [kg] (default: the arm YAML's), the loads of the loaded equilibrium; ``what`` says what
    a non-zero gravity does in this node. Returns their values and the validator to install."""
    gravity = declare(
        node,
        "gravity",
        [0.0, 0.0, 0.0],
        f"Gravity [m/s^2] in the arm base frame, 3 values (the arm's mass and tip_mass under it); {what}",
        array_of=float,
        constraints="3 finite values",
    )
    tip_mass = declare(
        node,
        "tip_mass",
        float(arm.spec.tip_mass),
        "Mass at the tip [kg] (end cap, payload) for the loaded equilibrium; default: the arm YAML's.",
        range_=(0.0, 100.0),
    )
    return gravity, tip_mass, {"gravity": gravity_problem}


def declare_diagnostics_period(node: Node) -> float:
    """The ``diagnostics_period`` [s] every node declares: how often /diagnostics goes out."""
    return declare(
        node,
        "diagnostics_period",
        1.0,
        "Period [s] of /diagnostics (also sent on a level change).",
        range_=(0.05, 60.0),
    )


def gravity_problem(g) -> str | None:
    """The reason a gravity parameter value is not 3 finite values, or None."""
    if len(g) != 3 or not all(math.isfinite(x) for x in g):
        return f"needs 3 finite values [gx gy gz] (m/s^2, arm base frame), got {list(g)}"
    return None


def regulator_topics(arm, kind: str, topics=(), parameter: str = "") -> list[str]:
    """The per-actuator topics, in the arm's actuator order: topics.regulator_topics, or
    the non-empty value ``topics`` of the string-array ``parameter`` (one per actuator, else
    StartupError)."""
    if not topics:
        return default_regulator_topics(arm.actuator_names, kind)
    if len(topics) != arm.n_actuators:
        raise StartupError(
            f"{parameter} has {len(topics)} entries but arm {arm.name!r} has {arm.n_actuators} actuators "
            f"({', '.join(arm.actuator_names)})"
        )
    return list(topics)
