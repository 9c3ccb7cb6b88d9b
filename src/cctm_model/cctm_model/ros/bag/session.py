"""The short-lived ROS session shared by ``record`` and ``play``.

Its own rclpy Context (so a bag tool can run next to other rclpy code in one process) and
one node ``cctm_bag_<role>_<pid>``. rclpy's signal handlers are NOT installed: SIGINT and
SIGTERM only set a stop event (when asked, and only from the main thread), so the caller
can finish cleanly (close the bag, let reliable subscribers acknowledge) instead of taking
a KeyboardInterrupt in the middle. The previous handlers are put back on exit.

rclpy is imported when a session starts, so that ``cctm-bag info`` (cli.py) runs without it.
"""

from __future__ import annotations

import os
import signal
import threading
from contextlib import contextmanager
from typing import Callable, Iterator

__all__ = ["ros_session"]


@contextmanager
def ros_session(
    role: str,
    ros_args: list[str] | None,
    domain_id: int | None,
    install_signal_handlers: bool,
    stop: threading.Event,
    on_signal: Callable[[int], None] | None = None,
) -> Iterator[tuple[object, object]]:
    """Yield (context, node) with node ``cctm_bag_<role>_<pid>`` (no parameter services).

    With ``install_signal_handlers`` (and in the main thread), SIGINT/SIGTERM call
    ``on_signal(signum)`` if given, then set ``stop``. Node, context and handlers are torn
    down on exit, whatever happened."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    def handler(signum, _frame):
        if on_signal is not None:
            on_signal(signum)
        stop.set()

    previous = {}
    try:
        if install_signal_handlers and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, handler)
        context = Context()
        rclpy.init(
            args=ros_args,
            context=context,
            domain_id=domain_id,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        node = None
        try:
            node = rclpy.create_node(
                f"cctm_bag_{role}_{os.getpid()}", context=context, start_parameter_services=False
            )
            yield context, node
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
