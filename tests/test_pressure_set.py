"""PressureSetAssembler, model_node's input policy, without DDS: freshness, range and
tolerance, staleness, the sync window, rate mode, and the level changes it reports."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cctm_model.policy.pressure_set import Level, PressureSetAssembler
from cctm_model.topics import STANDARD_ATMOSPHERE as ATM

NAMES = ["m1", "m2", "m3"]
LO, HI = 0.0, 380e3
MS = 1_000_000  # [ns]
T0 = 1_700_000_000 * 1_000_000_000  # an arbitrary epoch [ns]


def make(**kw) -> PressureSetAssembler:
    kw = {"stale_timeout": 0.5, "tolerance": 2000.0, **kw}
    return PressureSetAssembler(NAMES, (LO, HI), **kw)


def feed(asm, gauges, t, stamps=None, order=(0, 1, 2)):
    """One sample per actuator (in ``order``), received at t [ns]; returns the set one of them
    completed, or None."""
    out = None
    for i in order:
        stamp = t if stamps is None else stamps[i]
        out = asm.add(i, gauges[i] + ATM, stamp, t) or out
    return out


def test_a_set_is_handed_out_once_every_actuator_has_a_new_good_sample():
    asm = make()
    assert asm.add(0, 100e3 + ATM, T0, T0) is None
    assert asm.add(1, 200e3 + ATM, T0, T0) is None
    s = asm.add(2, 50e3 + ATM, T0 + 5, T0)
    assert s is not None and s.new
    np.testing.assert_array_equal(s.gauges, [100e3, 200e3, 50e3])
    assert s.stamp_ns == T0 + 5  # the newest stamp
    # a second sample of one actuator alone completes nothing (half-new set)
    assert asm.add(0, 110e3 + ATM, T0 + MS, T0 + MS) is None
    assert asm.add(0, 120e3 + ATM, T0 + 2 * MS, T0 + 2 * MS) is None
    assert asm.add(1, 210e3 + ATM, T0 + 2 * MS, T0 + 2 * MS) is None
    s = asm.add(2, 60e3 + ATM, T0 + 2 * MS, T0 + 2 * MS)
    np.testing.assert_array_equal(s.gauges, [120e3, 210e3, 60e3])  # the latest of each
    assert asm.sets == 2


def test_gauge_is_absolute_minus_the_atmosphere_and_noise_at_the_ends_is_clipped():
    asm = make(atmosphere=95_000.0, tolerance=1000.0)
    s = feed_abs(asm, [95_000.0 - 900.0, 95_000.0 + HI + 900.0, 95_000.0 + 1234.5], T0)
    np.testing.assert_allclose(s.gauges, [LO, HI, 1234.5], rtol=0, atol=1e-9)


def feed_abs(asm, absolutes, t):
    out = None
    for i, a in enumerate(absolutes):
        out = asm.add(i, a, t, t)
    return out


@pytest.mark.parametrize(
    "bad, word",
    [
        (math.nan, "pressure is nan"),
        (math.inf, "pressure is inf"),
        (-3000.0, "outside"),
        (HI + 3000.0, "outside"),
    ],
)
def test_a_bad_value_is_an_error_and_blocks_the_set_until_good_data_returns(bad, word):
    asm = make()
    assert feed(asm, [100e3, bad, 50e3], T0) is None
    c = asm.check(1, T0)
    assert c.level is Level.ERROR and word in c.message
    assert [t.actuator for t in asm.transitions() if t.level is Level.ERROR] == ["m2"]
    # the good actuators are fresh already: the good sample that replaces the bad one completes it
    s = asm.add(1, 200e3 + ATM, T0 + MS, T0 + MS)
    assert s is not None and s.gauges[1] == 200e3
    assert [(t.actuator, t.level) for t in asm.transitions()] == [("m2", Level.OK)]


def test_stale_samples_are_errors_and_never_complete_a_set():
    asm = make(stale_timeout=0.5)
    asm.add(0, 100e3 + ATM, T0, T0)  # m1 once, then silence
    t = T0 + 600 * MS
    assert asm.add(1, 200e3 + ATM, t, t) is None
    assert asm.add(2, 50e3 + ATM, t, t) is None  # m1 is 0.6 s old: no set
    c = asm.check(0, t)
    assert c.level is Level.ERROR and c.short == "stale" and "0.60 s" in c.message
    assert asm.check(1, t).level is Level.OK
    s = asm.add(0, 101e3 + ATM, t + MS, t + MS)  # it returns
    assert s is not None and s.gauges[0] == 101e3


def test_no_data_yet_is_a_warn_and_the_start_up_warn_is_not_reported_as_a_change():
    asm = make()
    assert all(c.level is Level.WARN and c.message == "no data yet" for c in asm.checks(T0))
    assert asm.transitions() == []
    feed(asm, [1e3, 2e3, 3e3], T0)
    assert [t.level for t in asm.transitions()] == [Level.OK] * 3


def test_each_level_change_is_reported_once():
    asm = make(stale_timeout=0.1)
    feed(asm, [1e3, 2e3, 3e3], T0)
    asm.transitions()
    for k in range(5):  # stale, checked five times: one ERROR
        asm.checks(T0 + (200 + k) * MS)
    assert [(t.actuator, t.level) for t in asm.transitions()] == [(a, Level.ERROR) for a in NAMES]
    asm.add(0, 1e3 + ATM, T0 + 300 * MS, T0 + 300 * MS)
    assert asm.pending_transitions
    assert [(t.actuator, t.level) for t in asm.transitions()] == [("m1", Level.OK)]
    assert not asm.pending_transitions


def test_sync_window_refuses_mixed_sets_and_warns_after_stale_timeout():
    asm = make(sync_tolerance=0.001, stale_timeout=0.5)
    # stamps 0.5 ms apart: one sampling instant
    s = feed(asm, [1e3, 2e3, 3e3], T0, stamps=[T0, T0 + MS // 2, T0 + MS // 4])
    assert s is not None
    # one regulator's stamp 5 ms behind: refused, counted
    assert feed(asm, [1e3, 2e3, 3e3], T0 + 10 * MS, stamps=[T0 + 5 * MS, T0 + 10 * MS, T0 + 10 * MS]) is None
    assert asm.unsynchronized == 1
    assert asm.stamp_spread() == pytest.approx(0.005)
    assert asm.sync_check(T0 + 100 * MS).level is Level.OK  # not long enough to warn
    late = T0 + 10 * MS + 501 * MS
    feed(asm, [1e3, 2e3, 3e3], late - MS, stamps=[late, late - 5 * MS, late])  # keeps good, keeps mixed
    w = asm.sync_check(late)
    assert w.level is Level.WARN and "inputs not synchronized" in w.message and "0.0050 s" in w.message
    # sync off: the same spread is accepted
    asm.sync_tolerance = 0.0
    assert feed(asm, [1e3, 2e3, 3e3], late, stamps=[late, late - 5 * MS, late]) is not None


def test_rate_mode_repeats_the_last_set_and_stops_when_an_input_goes_stale():
    asm = make(every_set=False, stale_timeout=0.5)
    assert asm.latest(T0) is None  # no data
    assert feed(asm, [1e3, 2e3, 3e3], T0) is None  # rate mode: add() hands out nothing
    first = asm.latest(T0 + MS)
    assert first.new and first.gauges.tolist() == [1e3, 2e3, 3e3]
    again = asm.latest(T0 + 100 * MS)
    assert not again.new and again.stamp_ns == first.stamp_ns
    asm.add(2, 4e3 + ATM, T0 + 200 * MS, T0 + 200 * MS)
    newer = asm.latest(T0 + 200 * MS)
    assert newer.new and newer.gauges.tolist() == [1e3, 2e3, 4e3]  # the latest of each, one of them new
    assert asm.latest(T0 + 600 * MS) is None  # m1 and m2 stale


def test_rate_mode_with_sync_repeats_the_last_consistent_set_while_stamps_are_mixed():
    asm = make(every_set=False, sync_tolerance=0.001)
    assert feed(asm, [1e3, 2e3, 3e3], T0) is None
    assert asm.latest(T0).new
    feed(asm, [5e3, 6e3, 7e3], T0 + 10 * MS, stamps=[T0 + 10 * MS, T0 + 3 * MS, T0 + 10 * MS])
    held = asm.latest(T0 + 10 * MS)
    assert not held.new and held.gauges.tolist() == [1e3, 2e3, 3e3]
    assert asm.unsynchronized == 1


def test_changing_atmosphere_or_tolerance_rechecks_the_stored_samples():
    asm = make(tolerance=0.0)
    feed(asm, [HI + 500.0, 1e3, 1e3], T0)
    assert asm.check(0, T0).level is Level.ERROR
    asm.tolerance = 1000.0
    assert asm.check(0, T0).level is Level.OK and asm.check(0, T0).gauge == HI
    asm.atmosphere = ATM + 600.0  # the same absolute reading is now 100 Pa below p_max
    assert asm.check(0, T0).gauge == pytest.approx(HI - 100.0)


@pytest.mark.parametrize(
    "field, value",
    [
        ("stale_timeout", 0.0),
        ("stale_timeout", math.nan),
        ("tolerance", -1.0),
        ("sync_tolerance", math.inf),
        ("atmosphere", -5.0),
    ],
)
def test_bad_settings_are_refused_and_change_nothing(field, value):
    asm = make()
    before = getattr(asm, field)
    with pytest.raises(ValueError, match=field):
        setattr(asm, field, value)
    assert getattr(asm, field) == before


def test_bad_construction_is_refused():
    with pytest.raises(ValueError):
        PressureSetAssembler(NAMES, (10.0, 10.0))
    with pytest.raises(ValueError):
        PressureSetAssembler([], (LO, HI))


def test_random_streams_never_hand_out_a_bad_stale_or_mixed_set():
    """Whatever arrives (drops, NaN, out of range, stamp jitter, any order, gaps), every set
    handed out is inside the range, recent and synchronized, and stamped with its newest stamp."""
    rng = np.random.default_rng(3)
    stale_ns, sync_ns = 50 * MS, MS
    asm = make(stale_timeout=stale_ns * 1e-9, sync_tolerance=sync_ns * 1e-9, tolerance=1000.0)
    t = T0
    received, stamps = [None] * 3, [None] * 3
    handed = refused = 0
    for _ in range(3000):
        t += int(rng.integers(1, 40 * MS))  # sometimes longer than stale_timeout
        tick = t
        for i in rng.permutation(3):
            if rng.random() < 0.1:
                continue  # dropped
            roll = rng.random()
            value = math.nan if roll < 0.03 else float(rng.uniform(LO - 3000, HI + 3000))
            stamp = tick + (int(rng.integers(0, 3 * MS)) if rng.random() < 0.2 else 0)
            s = asm.add(int(i), value + ATM, stamp, t)
            received[i], stamps[i] = t, stamp
            if s is None:
                refused += 1
                continue
            handed += 1
            assert np.all(s.gauges >= LO) and np.all(s.gauges <= HI)
            assert t - min(received) <= stale_ns
            assert max(stamps) - min(stamps) <= sync_ns
            assert s.stamp_ns == max(stamps)
    assert handed > 300 and refused > 300  # the rules were exercised both ways
