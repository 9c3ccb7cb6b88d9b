"""Service responses the middleware dropped, sent again.

Fast DDS (rmw_fastrtps, the Jazzy default) sends a response only once the server's response
writer has matched the calling client's response reader, and waits at most 100 ms for that;
request and response are separate DDS endpoints, so a request can arrive before the response
path has matched (a client created just before its call, a loaded machine). Then
rmw_send_response returns RMW_RET_TIMEOUT, rclpy only warns "failed to send response
(timeout)", and the caller waits forever although its request was served. Upstream:
ros2/rmw_fastrtps#842 (open), the race explained in ros2/ros2#1253, the 100 ms wait from
ros2/rmw_fastrtps#467. Every service of a cctm node keeps such a response and sends it again,
backing off, until the reader turns up or ``GIVE_UP_AFTER`` s have passed.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Any, Callable

from rclpy.node import Node
from rclpy.service import Service

GIVE_UP_AFTER = 5.0  # [s] a reader not discovered by then will not be (incompatible QoS, a client gone)
FIRST_RETRY = 0.1  # [s] after the dropped send; doubling after each failed attempt
_DROPPED = "failed to send response"  # rclpy's RuntimeWarning when rmw_send_response times out


def send_response_once(srv: Service, response: Any, header: Any) -> bool:
    """Send one response; False when the middleware dropped it (the client's reader unknown).

    Other warnings raised meanwhile are passed on. (catch_warnings changes process-wide state:
    fine for the single-threaded executors the cctm nodes spin.)
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        Service.send_response(srv, response, header)
    dropped = False
    for w in caught:
        if issubclass(w.category, RuntimeWarning) and _DROPPED in str(w.message):
            dropped = True
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return not dropped


@dataclass
class _Held:
    srv: Service
    response: Any
    header: Any
    first_sent: float  # [s] on the resender's clock
    next_try: float  # [s] on the resender's clock
    attempts: int = 1


class ResponseResender:
    """Holds the node's dropped service responses and re-sends them from a timer.

    ``resent`` counts responses delivered on a later attempt, ``lost`` those given up.
    ``send_once(srv, response, header) -> bool`` makes one attempt (False: dropped).
    ``clock() -> float`` [s] decides when a held response is due and when it is given up
    (the timer only polls it; tests pass their own).
    """

    def __init__(
        self,
        node: Node,
        give_up_after: float = GIVE_UP_AFTER,
        first_retry: float = FIRST_RETRY,
        send_once: Callable[[Service, Any, Any], bool] = send_response_once,
        clock: Callable[[], float] = time.monotonic,
    ):
        self._node = node
        self._send_once = send_once
        self._clock = clock
        self._give_up_after = give_up_after
        self._first_retry = first_retry
        self._held: list[_Held] = []
        self.resent = 0
        self.lost = 0
        self._timer = node.create_timer(first_retry / 2, self._retry)
        self._timer.cancel()  # runs only while something is held
        for srv in list(node.services):
            self.watch(srv)

    def watch(self, srv: Service) -> None:
        """Route the executor's ``srv.send_response`` through this resender."""

        def send_response(response, header, _srv=srv):
            if not self._send_once(_srv, response, header):
                self._hold(_srv, response, header)

        srv.send_response = send_response  # the executor looks it up on the instance

    @property
    def held(self) -> int:
        return len(self._held)

    def _hold(self, srv: Service, response: Any, header: Any) -> None:
        now = self._clock()
        self._held.append(_Held(srv, response, header, now, now + self._first_retry))
        self._node.get_logger().warn(
            f"{srv.srv_name}: the caller's response reader is not discovered yet; holding the response "
            "to send it again"
        )
        if self._timer.is_canceled():
            self._timer.reset()

    def _retry(self) -> None:
        now = self._clock()
        keep, resent, lost = [], 0, 0
        for h in self._held:
            if now < h.next_try:
                keep.append(h)
                continue
            h.attempts += 1
            late = now - h.first_sent
            if self._send_once(h.srv, h.response, h.header):
                resent += 1
                self._node.get_logger().info(
                    f"{h.srv.srv_name}: response delivered on attempt {h.attempts}, {late:.2f} s late"
                )
            elif late >= self._give_up_after:
                lost += 1
                self._node.get_logger().error(
                    f"{h.srv.srv_name}: response dropped after {h.attempts} attempts over {late:.1f} s: "
                    "the caller's response reader was never discovered (incompatible QoS, or the caller "
                    "has gone)"
                )
            else:
                h.next_try = min(
                    now + self._first_retry * 2 ** (h.attempts - 1), h.first_sent + self._give_up_after
                )
                keep.append(h)
        # held first, counters after: whoever reads a count from another thread finds that
        # response gone from held
        self._held = keep
        self.resent += resent
        self.lost += lost
        if not keep:
            self._timer.cancel()
