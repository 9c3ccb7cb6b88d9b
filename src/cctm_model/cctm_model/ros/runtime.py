"""How every cctm node runs: the rclpy examples' main, plus "cannot start -> exit code 2".

    def main(args=None) -> int:
        return run_node(ModelNode, args)

Beyond ``rclpy.init; spin; destroy_node; shutdown``, three things, each for a reason:

- a node that cannot start (bad config, bad parameter) logs why and exits with code 2, so a
  launcher or a test sees the cause instead of a traceback;
- ``kill -USR1 <pid>`` prints every thread's stack, and a node still running
  ``SHUTDOWN_REPORT_AFTER`` s after Ctrl-C prints them by itself: a hang says where it is;
- dropped service responses are sent again (:mod:`.services`).
"""

from __future__ import annotations

import faulthandler
import signal
import sys
import threading
import time
from typing import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from ..config import ConfigError
from .services import ResponseResender

__all__ = [
    "StartupError",
    "run_node",
    "set_timer_rate",
    "SHUTDOWN_REPORT_AFTER",
    "STACK_DUMP_SIGNAL",
]

#: [s] after a SIGINT, a node that has not exited yet dumps its threads' stacks to stderr.
SHUTDOWN_REPORT_AFTER = 4.0
#: The signal on which a node dumps its threads' stacks to stderr, whatever it is doing.
STACK_DUMP_SIGNAL = signal.SIGUSR1


class StartupError(Exception):
    """A node cannot start with the parameters it was given (logged, exit code 2)."""


def run_node(node_class: Callable[[], Node], args=None, executor_class=SingleThreadedExecutor) -> int:
    """Spin one node until Ctrl-C or shutdown; return the exit code (0, or 2: cannot start)."""
    previous_sigint = signal.getsignal(signal.SIGINT)
    interrupted = _install_stack_dumps()
    default_unraisable = sys.unraisablehook
    sys.unraisablehook = _quiet_interrupt_hook(default_unraisable)
    node = None
    try:
        # In the try: a Ctrl-C before the node is up (during init or its construction) is a
        # normal stop too, with no traceback.
        rclpy.init(args=args)
        node = node_class()
        ResponseResender(node)
        executor = executor_class()
        executor.add_node(node)
        # spin_once in a loop, not spin(): rclpy 7.1's EventsExecutor.spin() holds the GIL
        # while it waits, so neither Ctrl-C nor another thread would get through.
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, StartupError, ParameterException) as exc:
        logger = (
            node.get_logger()
            if node is not None
            else rclpy.logging.get_logger(getattr(node_class, "NODE_NAME", "cctm"))
        )
        logger.fatal(f"cannot start: {exc}")
        return 2
    except (RuntimeError, SystemError, TypeError) as exc:
        # A SIGINT that lands while rclpy converts a taken message comes out of spin as
        # RuntimeError("Unable to convert call argument ...") or a TypeError, one inside
        # compiled code (numba's kernels) as SystemError("... returned a result with an
        # exception set"), the KeyboardInterrupt as its cause or context; one whose rclpy
        # handler shut the context down first as RCLError (a RuntimeError) from the wait set:
        # each a normal stop after Ctrl-C. Our own handler's KeyboardInterrupt may then land
        # inside this check: a normal stop too.
        try:
            stopping = bool(interrupted) or _cut_short_by_ctrl_c(exc) or not rclpy.ok()
        except KeyboardInterrupt:
            stopping = True
        if not stopping:
            raise
    finally:
        if interrupted:
            # rclpy's SIGINT handler shuts the context down on another thread; destroying the
            # node while that runs races inside rclpy, so let it finish (it takes ~1 ms).
            deadline = time.monotonic() + 2.0
            while rclpy.ok() and time.monotonic() < deadline:
                time.sleep(0.001)
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # already torn down by a shutdown racing with us
                pass
        rclpy.try_shutdown()
        faulthandler.cancel_dump_traceback_later()
        sys.unraisablehook = default_unraisable
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, previous_sigint)
    return 0


def _cut_short_by_ctrl_c(exc: BaseException) -> bool:
    """A KeyboardInterrupt among the causes and contexts of ``exc``."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def _install_stack_dumps() -> list:
    """SIGUSR1 -> every thread's stack on stderr; a SIGINT arms the same dump for
    SHUTDOWN_REPORT_AFTER s later. Returns the list the SIGINTs are noted in."""
    interrupted: list[int] = []
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True, chain=False)
    if threading.current_thread() is not threading.main_thread():
        return interrupted

    def on_sigint(signum, _frame):
        if not interrupted:
            # From a C thread: it works even when the hang holds the GIL.
            faulthandler.dump_traceback_later(SHUTDOWN_REPORT_AFTER, exit=False)
        interrupted.append(signum)
        raise KeyboardInterrupt

    # Installed before rclpy.init, whose own SIGINT handler then chains to this one.
    signal.signal(signal.SIGINT, on_sigint)
    return interrupted


def _quiet_interrupt_hook(default):
    """sys.unraisablehook without the KeyboardInterrupt a Ctrl-C raises inside a finaliser
    (an rclpy Future.__del__, say), nor the AttributeError of the finaliser of an rclpy
    Task whose __init__ that KeyboardInterrupt cut short ('Task' object has no attribute
    '_exception'): spin stops normally anyway, the print is noise."""

    def hook(unraisable) -> None:
        exc = unraisable.exc_value
        if isinstance(exc, KeyboardInterrupt) or _half_built_rclpy_task(unraisable):
            return
        default(unraisable)

    return hook


def _half_built_rclpy_task(unraisable) -> bool:
    """The finaliser of an rclpy Future (a Task) failing on an attribute its __init__ never
    set: what a KeyboardInterrupt inside Task.__init__ leaves behind."""
    return (
        isinstance(unraisable.exc_value, AttributeError)
        and str(getattr(unraisable.exc_value, "name", "") or "").startswith("_")
        and getattr(unraisable.object, "__qualname__", "") == "Future.__del__"
        and getattr(unraisable.object, "__module__", "") == "rclpy.task"
    )


def set_timer_rate(timer, rate: float) -> None:
    """Run ``timer`` at ``rate`` [Hz] from now on; 0 stops it (rclpy timers keep their object)."""
    if rate > 0:
        timer.timer_period_ns = int(round(1e9 / rate))
        timer.reset()
    else:
        timer.cancel()
