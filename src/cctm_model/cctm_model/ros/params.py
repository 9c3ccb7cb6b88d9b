"""Parameter declaration with descriptors (type, range, description) and validation on set."""

from __future__ import annotations

import copy
import faulthandler
import math
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Any, Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from .services import ResponseResender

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


def install_joint_check(node: Node, names: tuple[str, ...], check: Validator, what: str = "parameter change") -> None:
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


def count_problem(values, n: int, what: str, each: str) -> str | None:
    """The reason a list that must be empty or hold ``n`` entries (one per ``each``) is not, or None."""
    if len(values) not in (0, n):
        return f"needs 0 or {n} {what} (one per {each}), got {len(values)}"
    return None


def per_actuator_problem(values, actuator_names, valid: Callable[[float], bool] = math.isfinite, requirement: str = "finite") -> str | None:
    """The reason a list of values that must be empty or hold one per actuator, each
    ``valid``, is not ("values must be <requirement>"), or None."""
    reason = count_problem(values, len(actuator_names), "values", f"actuator: {', '.join(actuator_names)}")
    if reason:
        return reason
    if not all(valid(x) for x in values):
        return f"values must be {requirement}"
    return None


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


def regulator_topics(arm, kind: str, topics=(), parameter: str = "") -> list[str]:
    """The per-actuator topics of the shared contract, in the arm's actuator order.

    ``kind`` is "pressure" (measured) or "setpoint" (commanded): regulators/<actuator>/<kind>.
    Non-empty ``topics`` (the value of the string-array ``parameter``) replace them and need
    one entry per actuator, else StartupError.
    """
    if not topics:
        return [f"regulators/{a}/{kind}" for a in arm.actuator_names]
    if len(topics) != arm.n_actuators:
        raise StartupError(
            f"{parameter} has {len(topics)} entries but arm {arm.name!r} has {arm.n_actuators} actuators ({', '.join(arm.actuator_names)})")
    return list(topics)


#: [s] after a SIGINT, a node that has not exited yet dumps its threads' stacks to stderr.
SHUTDOWN_REPORT_AFTER = 4.0
#: The signal on which a node dumps its threads' stacks to stderr, whatever it is doing.
STACK_DUMP_SIGNAL = signal.SIGUSR1


def kill_after_stack_dump(proc: subprocess.Popen, wait: float = 1.0) -> None:
    """SIGKILL the process group of a node process that did not stop, after asking it
    (STACK_DUMP_SIGNAL) to print its threads' stacks, so that its log shows where it hung."""
    try:
        os.kill(proc.pid, STACK_DUMP_SIGNAL)
        proc.wait(wait)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait(5)


def run_node(factory: Callable[[], Node], name: str, args=None) -> int:
    """init, build the node, spin until Ctrl-C / shutdown, clean up; return the exit code.

    0 on a normal stop (SIGINT included, also one racing with a message being taken; no
    traceback); 2 when the node cannot start (ConfigError, StartupError, or a parameter
    override rclpy refuses), after logging why.
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException

    from ..config import ConfigError

    interrupted = []  # SIGINTs seen, noted before their KeyboardInterrupt is raised

    def on_sigint(signum, frame):
        if not interrupted:
            # A node still alive this long after Ctrl-C prints every thread's stack (from a C
            # thread: works even if the hang holds the GIL), so a stuck shutdown says where.
            faulthandler.dump_traceback_later(SHUTDOWN_REPORT_AFTER, exit=False)
        interrupted.append(signum)
        raise KeyboardInterrupt

    # Installed before rclpy.init, whose own SIGINT handler (it shuts the context down) then
    # chains to this one; put back afterwards.
    previous_sigint = signal.signal(signal.SIGINT, on_sigint) if threading.current_thread() is threading.main_thread() else None
    # `kill -USR1 <pid>` prints every thread's stack (bringup does before it SIGKILLs a child).
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True, chain=False)
    default_unraisable = sys.unraisablehook
    sys.unraisablehook = _quiet_interrupt_hook(default_unraisable)
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = factory()
        ResponseResender(node)  # its services, parameter services included, re-send dropped responses
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, StartupError, ParameterException) as exc:
        logger = node.get_logger() if node is not None else rclpy.logging.get_logger(name)
        logger.fatal(f"cannot start: {exc}")
        code = 2
    except RuntimeError:
        # An rclpy race: the KeyboardInterrupt of a SIGINT that arrives while the executor
        # takes a message is raised inside rclpy's C++ conversion of it and comes out of spin
        # as RuntimeError("Unable to convert call argument '0' to Python object"), sometimes
        # before rclpy has shut the context down. After a SIGINT, or with the context already
        # shut down, that is a normal stop.
        if rclpy.ok() and not interrupted:
            raise
    finally:
        if interrupted:
            # rclpy's own SIGINT handler shuts the context down from another thread, and may
            # still be at it when the KeyboardInterrupt gets here (measured: up to ~1 ms
            # later). Destroying the node concurrently with that shutdown races in rclpy, so
            # let it finish first. (Suspected cause of one inverse_node that hung on SIGINT.)
            deadline = time.monotonic() + 2.0
            while rclpy.ok() and time.monotonic() < deadline:
                time.sleep(0.001)
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # already torn down by a shutdown racing with us
                pass
        rclpy.try_shutdown()
        faulthandler.cancel_dump_traceback_later()  # stopped in time: no report (run_node may run in-process)
        sys.unraisablehook = default_unraisable
        if previous_sigint is not None:
            signal.signal(signal.SIGINT, previous_sigint)
    return code


def _quiet_interrupt_hook(default):
    """sys.unraisablehook that drops a KeyboardInterrupt raised inside a finaliser.

    The SIGINT that stops a node raises KeyboardInterrupt wherever Python happens to be,
    sometimes in an rclpy object's __del__ (Future.__del__), where Python cannot propagate
    it and prints "Exception ignored ... Traceback" instead. rclpy's own SIGINT handler has
    shut the context down by then, so spin stops normally anyway: the print is only noise.
    """

    def hook(unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            return
        default(unraisable)

    return hook
