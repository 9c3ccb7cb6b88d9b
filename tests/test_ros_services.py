"""ResponseResender: a dropped service response is held and sent again on the node's timer.

The middleware's drop itself (Fast DDS, a caller whose response reader never matches) is
exercised over DDS in test_node_inverse.py; here the attempts are scripted, so the re-send
that succeeds, the back-off and the give-up are each seen deterministically."""

from __future__ import annotations

import threading

from ros_harness import wait_until

from cctm_model.ros.services import ResponseResender

NEVER = (
    1e9  # [s] give_up_after where giving up is not what is tested: however slow the machine, never reached
)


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
    resender = ResponseResender(probe.node, give_up_after=NEVER, first_retry=0.02, send_once=sends)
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


class SteppedClock:
    """The resender's clock, moved by the test; counts its reads (one per retry tick while
    something is held), so a test can wait for ticks that ran at a given time."""

    def __init__(self):
        self.now = 0.0
        self.reads = 0

    def __call__(self) -> float:
        self.reads += 1
        return self.now

    def wait_ticks(self, k: int = 2) -> None:
        """Wait until the timer has read the clock ``k`` more times (it is running and saw ``now``)."""
        start = self.reads
        wait_until(lambda: self.reads >= start + k, 30, f"{k} retry ticks")


def attempts_of(sends, response) -> int:
    return sum(1 for _, r in list(sends.attempts) if r is response)


def test_a_response_never_delivered_is_retried_backing_off_then_given_up(ros):
    """The schedule on an injected clock: retries due at first_retry, then doubling gaps, the
    last at give_up_after, where the response is dropped; nothing tried before it is due, the
    executor never stalled while one is held, and nothing given up tried again."""
    _, probe = ros
    never = ScriptedSends(drops=None)
    clock = SteppedClock()
    first, give_up = 1 / 64, 0.5  # binary fractions: the due times below are exact
    resender = ResponseResender(
        probe.node, give_up_after=give_up, first_retry=first, send_once=never, clock=clock
    )
    srv = ScriptedService("/deaf")
    resender.watch(srv)
    lost = object()
    in_executor(probe, lambda: srv.send_response(lost, "h"))  # held at t = 0
    assert attempts_of(never, lost) == 1 and resender.held == 1
    due = [
        1 / 64,
        3 / 64,
        7 / 64,
        15 / 64,
        31 / 64,
        0.5,
    ]  # gaps 1, 2, 4, 8, 16 /64, then capped at give_up_after
    for k, t in enumerate(due, start=2):
        clock.now = t - 1 / 1024  # just before it is due: ticks run, nothing is tried
        clock.wait_ticks()
        in_executor(probe, lambda: None)  # the executor runs other callbacks while a response is held
        assert attempts_of(never, lost) == k - 1 and resender.held == 1 and resender.lost == 0, (
            t,
            never.attempts,
        )
        clock.now = t
        wait_until(lambda: attempts_of(never, lost) >= k, 30, f"attempt {k} at t = {t}")
        if t < give_up:
            clock.wait_ticks()
            assert resender.held == 1 and resender.lost == 0 and attempts_of(never, lost) == k
    wait_until(lambda: resender.lost >= 1, 30, "the response given up at give_up_after")
    assert resender.lost == 1 and resender.held == 0 and resender.resent == 0 and never.delivered == []

    # Nothing given up is tried again: another response, held and retried meanwhile, is the
    # positive control that the retry ticks kept running.
    other = object()
    in_executor(probe, lambda: srv.send_response(other, "h2"))  # held at t = 0.5
    for t in (0.5 + 1 / 64, 0.5 + 3 / 64, 0.5 + 7 / 64):
        clock.now = t
        clock.wait_ticks()
    wait_until(lambda: attempts_of(never, other) >= 4, 30, "the other response retried")
    assert (
        attempts_of(never, other) == 4
        and attempts_of(never, lost) == len(due) + 1
        and resender.lost == 1
        and resender.held == 1
    )


def test_the_nodes_own_services_are_watched(ros):
    _, probe = ros
    sends = ScriptedSends(drops=1)
    resender = ResponseResender(probe.node, give_up_after=NEVER, first_retry=0.02, send_once=sends)
    # The probe's parameter services, created with the node, now send through the resender.
    watched = [s for s in probe.node.services if "send_response" in vars(s)]
    assert {s.srv_name.rsplit("/", 1)[-1] for s in watched} >= {
        "get_parameters",
        "set_parameters",
        "list_parameters",
    }
    in_executor(probe, lambda: watched[0].send_response("r", "h"))
    wait_until(lambda: resender.resent == 1, 10, "the re-send")
    assert sends.attempts == [(watched[0].srv_name, "r")] * 2
