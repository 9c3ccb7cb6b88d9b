"""diagnostic_msgs helpers shared by the cctm nodes: statuses, arrays and a publisher on
``/diagnostics`` that sends every ``period`` seconds and at once when a level changes.

Every node names its statuses through :meth:`DiagnosticsPublisher.status`, by the rule of
``contract.diagnostic_name`` / ``diagnostic_hardware_id``: '<ns>/<node>: <item>' with the
hardware_id '<ns>/<arm name>', so the arms in two namespaces never collide on the global
/diagnostics."""

from __future__ import annotations

from typing import Callable, Iterable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from ..topics import DIAGNOSTICS, diagnostic_hardware_id, diagnostic_name
from .runtime import set_timer_rate

# Levels as ints (DiagnosticStatus.level is a one-byte field: b'\x00' ...).
OK, WARN, ERROR, STALE = 0, 1, 2, 3


def status(
    name: str, level: int, message: str, hardware_id: str = "", values: Mapping[str, object] | None = None
) -> DiagnosticStatus:
    """One DiagnosticStatus; ``values`` become KeyValue pairs (str() of each value)."""
    return DiagnosticStatus(
        level=bytes([int(level)]),
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=str(v)) for k, v in (values or {}).items()],
    )


def array(stamp, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    msg = DiagnosticArray(status=list(statuses))
    msg.header.stamp = stamp
    return msg


class DiagnosticsPublisher:
    """Publishes ``collect()`` on /diagnostics every ``period`` [s] and, through
    :meth:`update`, at once whenever the caller's cheap summary of levels changes.
    ``arm_name``: the arm the node serves, its statuses' hardware_id (with the namespace)."""

    def __init__(
        self, node: Node, period: float, collect: Callable[[], list[DiagnosticStatus]], arm_name: str
    ):
        self._node = node
        self._collect = collect
        namespace = node.get_namespace()
        self._node_name = node.get_name()
        self._namespace = namespace
        self.hardware_id = diagnostic_hardware_id(namespace, arm_name)
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        self._timer = node.create_timer(float(period), self.publish)
        self._last_key = None

    def name(self, item: str) -> str:
        """The status name of ``item`` of this node: '<ns>/<node>: <item>'."""
        return diagnostic_name(self._namespace, self._node_name, item)

    def status(
        self, item: str, level: int, message: str, values: Mapping[str, object] | None = None
    ) -> DiagnosticStatus:
        """A status of this node about ``item``, named and hardware-identified by the suite's rule."""
        return status(self.name(item), level, message, self.hardware_id, values)

    def set_period(self, period: float) -> None:
        set_timer_rate(self._timer, 1.0 / period)

    def publish(self) -> None:
        statuses = self._collect()
        self._pub.publish(array(self._node.get_clock().now().to_msg(), statuses))

    def update(self, key) -> None:
        """Publish now if ``key`` (e.g. a tuple of levels) differs from the last one sent."""
        if key != self._last_key:
            self.publish()
            self._last_key = key
