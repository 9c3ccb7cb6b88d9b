"""ResponseResender: a dropped service response is held and sent again on the node's timer.

The middleware's drop itself (Fast DDS, a caller whose response reader never matches) is
exercised over DDS in test_node_inverse.py; here the attempts are scripted, so the re-send
that succeeds, the back-off and the give-up are each seen deterministically."""

from __future__ import annotations

import threading
import time

from ros_harness import ros, wait_until  # noqa: F401

from cctm_model.ros.services import ResponseResender


def in_executor(probe, fn) -> None:
    """Run ``fn`` once on the probe's executor thread, where a node's service sends happen."""
    done = threading.Event()

    def once():
        # The timer may fire again before it is destroyed below (or before create_timer has
        # even returned here): run fn once only.
        if not done.is_set():
            fn()
            done.set()

    timer = probe.node.create_timer(0.001, once)
    try:
        assert done.wait(10), "the probe's executor did not run the call"
    finally:
        probe.node.destroy_timer(timer)


class ScriptedService:
    """Stands in for an rclpy Service: only the two attributes the resender touches."""

    def __init__(self, name: str):
        self.srv_name = name
        self.send_response = None


class ScriptedSends:
    """send_once that drops the first ``drops`` attempts of each response (all, if None)."""

    def __init__(self, drops: int | None):
        self.drops = drops
        self.attempts: list[tuple[str, object]] = []
        self.delivered: list[object] = []
        self.lock = threading.Lock()

    def __call__(self, srv, response, header) -> bool:
        with self.lock:
            tries = sum(1 for _, r in self.attempts if r is response)
            self.attempts.append((srv.srv_name, response))
            if self.drops is None or tries < self.drops:
                return False
            self.delivered.append((response, header))
            return True


def test_a_dropped_response_is_sent_again_until_delivered(ros):
    _, probe = ros
    sends = ScriptedSends(drops=3)
    resender = ResponseResender(probe.node, give_up_after=10.0, first_retry=0.02, send_once=sends)
    srv = ScriptedService("/solve_pressures")
    resender.watch(srv)
    in_executor(probe, lambda: srv.send_response("response-1", "header-1"))
    wait_until(lambda: resender.resent == 1, 10, "the response delivered on a later attempt")
    assert sends.delivered == [("response-1", "header-1")]
    assert len(sends.attempts) == 4 and resender.held == 0 and resender.lost == 0


def test_a_response_delivered_at_once_is_not_held(ros):
    _, probe = ros
    sends = ScriptedSends(drops=0)
    resender = ResponseResender(probe.node, send_once=sends)
    srv = ScriptedService("/x")
    resender.watch(srv)
    in_executor(probe, lambda: srv.send_response("r", "h"))
    assert sends.delivered == [("r", "h")] and resender.held == 0 and resender.resent == 0


def test_a_response_never_delivered_is_given_up(ros):
    _, probe = ros
    never = ScriptedSends(drops=None)
    resender = ResponseResender(probe.node, give_up_after=0.3, first_retry=0.02, send_once=never)
    srv = ScriptedService("/deaf")
    resender.watch(srv)
    in_executor(probe, lambda: srv.send_response("lost", "h"))
    wait_until(lambda: resender.lost == 1, 10, "the response given up")
    assert resender.held == 0 and resender.resent == 0 and never.delivered == []
    n = len(never.attempts)
    assert n >= 3  # first send plus retries, backing off
    time.sleep(0.2)  # ten retry periods: nothing is held, so nothing is tried again
    assert len(never.attempts) == n


def test_the_nodes_own_services_are_watched(ros):
    _, probe = ros
    sends = ScriptedSends(drops=1)
    resender = ResponseResender(probe.node, first_retry=0.02, send_once=sends)
    # The probe's parameter services, created with the node, now send through the resender.
    watched = [s for s in probe.node.services if "send_response" in vars(s)]
    assert {s.srv_name.rsplit("/", 1)[-1] for s in watched} >= {"get_parameters", "set_parameters", "list_parameters"}
    in_executor(probe, lambda: watched[0].send_response("r", "h"))
    wait_until(lambda: resender.resent == 1, 10, "the re-send")
    assert sends.attempts == [(watched[0].srv_name, "r")] * 2
