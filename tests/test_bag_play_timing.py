"""The player's timing rules on an injected clock, with no ROS graph and no sleeping: when
each message goes out (rate, start offset, end), /clock ticks and the bag time they carry,
pause, resume and step, a stop, and the wait for subscribers and --delay before the first
message. `cctm-bag play` runs exactly these (``paced``, ``wait_to_start``,
``PlaybackControl``) on the monotonic clock; the DDS tests in test_bag_record_play.py and
test_bag_parity.py check the wiring only."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import pytest

from cctm_model.ros.bag.play import PlaybackControl, paced, wait_to_start

T0 = 1_700_000_000 * 10**9  # [ns] the bag's first timestamp
MS = 1_000_000


@dataclass
class Msg:
    timestamp: int
    name: str


class FakeClock:
    """Time stands still until someone waits. A wait moves it on by what was asked, or to the
    first scheduled action (a key press, a stop) in between, which it runs and which ends the
    wait there, as a key wakes the player's real wait (PlaybackControl.wait)."""

    def __init__(self, start: float = 100.0):
        self.t = start
        self.events: list[tuple[float, object]] = []

    def now(self) -> float:
        return self.t

    def at(self, when: float, action) -> None:
        self.events.append((when, action))
        self.events.sort(key=lambda e: e[0])

    def wait(self, seconds: float) -> None:
        assert seconds >= 0, seconds
        stop_at = self.t + seconds
        if self.events and self.events[0][0] <= stop_at:
            when, action = self.events.pop(0)
            self.t = max(self.t, when)
            action()  # may move the clock on itself (a process not scheduled for a while)
            return
        self.t = stop_at


def bag(*offsets_ms: float) -> list[Msg]:
    return [Msg(T0 + int(round(o * MS)), f"m{k}") for k, o in enumerate(offsets_ms)]


def run(messages, control: PlaybackControl, clock: FakeClock, *, start_bag=T0, stop=None, **kw):
    """[(wall time, name, stepped)] of what the player hands out, and the /clock ticks
    [(wall time, bag ns)]."""
    stop = stop or threading.Event()
    ticks: list[tuple[float, int]] = []
    control.start(clock.now(), start_bag)
    if "clock_period" in kw:
        kw["publish_clock"] = lambda bag_ns: ticks.append((clock.now(), bag_ns))
    out = [
        (clock.now(), m.name, stepped)
        for m, stepped in paced(messages, control, stop, now=clock.now, wait=clock.wait, **kw)
    ]
    return out, ticks


def wall_offsets(out, start=100.0):
    return [round(t - start, 9) for t, _, _ in out]


@pytest.mark.parametrize("rate", [1.0, 2.0, 0.5])
def test_each_message_goes_out_at_its_bag_time_over_the_rate(rate):
    msgs = bag(0, 30, 110, 260, 310, 1000)
    clock = FakeClock()
    out, _ = run(msgs, PlaybackControl(rate), clock)
    assert [n for _, n, _ in out] == [m.name for m in msgs]
    assert wall_offsets(out) == pytest.approx([o / rate for o in (0, 0.03, 0.11, 0.26, 0.31, 1.0)], abs=1e-9)
    assert not any(s for _, _, s in out)


def test_a_start_offset_counts_from_the_offset_and_the_end_stops_playback():
    msgs = [
        m for m in bag(0, 100, 200, 300, 400, 500) if m.timestamp >= T0 + 250 * MS
    ]  # what the reader hands out after 0.25 s
    clock = FakeClock()
    out, _ = run(msgs, PlaybackControl(), clock, start_bag=T0 + 250 * MS, end=T0 + 400 * MS)
    assert [n for _, n, _ in out] == ["m3", "m4"]  # m5 is after the end
    assert wall_offsets(out) == pytest.approx(
        [0.05, 0.15], abs=1e-9
    )  # 0.3 s and 0.4 s of bag time, from 0.25 s


def test_clock_ticks_carry_the_bag_time_at_the_clock_rate():
    msgs = bag(0, 500)
    clock = FakeClock()
    out, ticks = run(msgs, PlaybackControl(2.0), clock, clock_period=0.02)
    assert wall_offsets(out) == pytest.approx([0.0, 0.25], abs=1e-9)
    times = [round(t - 100.0, 9) for t, _ in ticks]
    assert (
        times == pytest.approx([0.02 * k for k in range(len(times))], abs=1e-9) and len(times) == 13
    )  # 50 Hz up to 0.25 s
    for t, ns in ticks:  # the bag time at that wall time: rate 2
        assert abs(ns - (T0 + (t - 100.0) * 2.0 * 1e9)) <= 2


def test_a_clock_tick_missed_under_load_is_skipped_not_caught_up():
    msgs = bag(0, 100)
    clock = FakeClock()
    clock.at(100.001, lambda: setattr(clock, "t", 100.057))  # the process was not scheduled for 56 ms
    _, ticks = run(msgs, PlaybackControl(), clock, clock_period=0.02)
    times = [round(t - 100.0, 6) for t, _ in ticks]
    assert times[:3] == [0.0, 0.057, 0.077]  # one tick at the late moment, then the period again


def test_pause_holds_everything_and_resume_goes_on_from_where_bag_time_stood():
    msgs = bag(0, 100, 200, 300)
    clock = FakeClock()
    control = PlaybackControl()
    clock.at(100.15, lambda: control.toggle(clock.now()))  # pause between m1 and m2
    clock.at(101.15, lambda: control.toggle(clock.now()))  # resume a second later
    out, ticks = run(msgs, control, clock, clock_period=0.05)
    assert [n for _, n, _ in out] == ["m0", "m1", "m2", "m3"]
    assert wall_offsets(out) == pytest.approx([0.0, 0.1, 1.2, 1.3], abs=1e-9)  # the rest one second later
    paused = [ns for t, ns in ticks if 100.15 <= t <= 101.15]
    assert paused and set(paused) == {T0 + 150 * MS}  # /clock stands still while paused
    assert [ns for _, ns in ticks] == sorted(ns for _, ns in ticks)


def test_start_paused_publishes_nothing_until_resumed():
    msgs = bag(0, 100)
    clock = FakeClock()
    control = PlaybackControl(start_paused=True)
    clock.at(130.0, lambda: control.toggle(clock.now()))
    out, _ = run(msgs, control, clock)
    assert wall_offsets(out) == pytest.approx([30.0, 30.1], abs=1e-9)


def test_each_step_while_paused_lets_exactly_one_message_out():
    msgs = bag(0, 100, 200, 300, 400)
    clock = FakeClock()
    control = PlaybackControl(start_paused=True)
    clock.at(105.0, control.step)
    clock.at(110.0, control.step)
    clock.at(120.0, lambda: control.toggle(clock.now()))  # resume: from m1's bag time
    out, ticks = run(msgs, control, clock, clock_period=1.0)
    assert [(n, s) for _, n, s in out] == [
        ("m0", True),
        ("m1", True),
        ("m2", False),
        ("m3", False),
        ("m4", False),
    ]
    assert wall_offsets(out) == pytest.approx([5.0, 10.0, 20.1, 20.2, 20.3], abs=1e-9)
    assert [ns for t, ns in ticks if 110.0 < t < 120.0] and all(
        ns == T0 + 100 * MS for t, ns in ticks if 110.0 < t < 120.0
    )
    assert not PlaybackControl().step()  # a step while running is ignored


def test_a_stop_ends_playback_and_nothing_goes_out_after_it():
    msgs = bag(0, 100, 200, 300)
    clock = FakeClock()
    stop = threading.Event()
    clock.at(100.15, stop.set)
    out, _ = run(msgs, PlaybackControl(), clock, stop=stop)
    assert [n for _, n, _ in out] == ["m0", "m1"]


def test_the_delay_comes_after_the_wait_for_subscribers():
    clock = FakeClock()
    matched = {"yes": False}
    clock.at(100.3, lambda: matched.update(yes=True))  # every topic has a subscriber at 0.3 s
    assert wait_to_start(
        lambda: matched["yes"], 10.0, 2.0, threading.Event(), now=clock.now, sleep=clock.wait
    )
    assert clock.now() == pytest.approx(102.3, abs=0.011)  # matched (polled every 10 ms), then --delay 2
    clock = FakeClock()
    assert not wait_to_start(lambda: False, 1.0, 0.5, threading.Event(), now=clock.now, sleep=clock.wait)
    assert clock.now() == pytest.approx(101.5, abs=0.011)  # nobody came: up to 1 s, then the delay
    clock = FakeClock()
    assert wait_to_start(lambda: True, 10.0, 0.0, threading.Event(), now=clock.now, sleep=clock.wait)
    assert clock.now() == 100.0  # subscribers already there, no delay: at once
