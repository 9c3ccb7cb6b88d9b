"""PressureSetAssembler, model_node's input policy, without DDS: freshness, range and
tolerance, staleness, the sync window, rate mode, and the level changes it reports."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cctm_model.policy.pressure_set import InputCheck, Level, PressureSetAssembler, Transition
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


# ------------------------------------------------------------ exact verdicts
# PressureSetAssembler's defaults, its exact verdicts and messages (they are model_node's
# /diagnostics and log lines), the boundaries of its windows (stale, sync, tolerance) and the
# counters and repeated sets of rate mode. Time is the injected receipt clock: every "now" is an
# integer number of nanoseconds chosen by the test. (docs/mutation.md, section pressure_set.)


def test_the_defaults_are_the_documented_ones():
    asm = PressureSetAssembler(NAMES, (LO, HI))
    assert asm.atmosphere == ATM == 101325.0
    assert asm.stale_timeout == pytest.approx(0.5, abs=1e-12)
    assert asm.tolerance == 0.0
    assert asm.sync_tolerance == 0.0
    assert asm.every_set is True
    assert asm.sets == 0 and asm.unsynchronized == 0


def test_by_default_a_gauge_half_a_pascal_above_the_range_is_out_of_range():
    """tolerance 0 by default: no slack at all outside the range."""
    asm = PressureSetAssembler(NAMES, (LO, HI))
    asm.add(0, HI + 0.5 + ATM, T0, T0)
    assert asm.check(0, T0).level is Level.ERROR


def test_by_default_a_sample_is_stale_just_after_half_a_second():
    asm = PressureSetAssembler(NAMES, (LO, HI))
    asm.add(0, 1e3 + ATM, T0, T0)
    assert asm.check(0, T0 + 500 * MS).level is Level.OK
    assert asm.check(0, T0 + 500 * MS + 1).level is Level.ERROR


def test_by_default_every_new_set_is_handed_out_whatever_its_stamps():
    """every_set on and sync off by default: stamps 2 s apart still make a set."""
    asm = PressureSetAssembler(NAMES, (LO, HI))
    s = feed(asm, [1e3, 2e3, 3e3], T0, stamps=[T0 - 2000 * MS, T0, T0])
    assert s is not None and s.new and s.stamp_ns == T0
    assert asm.sets == 1 and asm.unsynchronized == 0


# --- construction ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad", [(10.0, 10.0), (20.0, 10.0), (0.0, math.inf), (-math.inf, 0.0), (math.nan, 1.0)]
)
def test_a_bad_pressure_range_is_refused_with_its_message(bad):
    with pytest.raises(ValueError, match=r"^pressure_range must be finite with p_min < p_max, got \("):
        PressureSetAssembler(NAMES, bad)


def test_no_actuators_is_refused_with_its_message_and_one_is_enough():
    with pytest.raises(ValueError, match="^at least one actuator is needed$"):
        PressureSetAssembler([], (LO, HI))
    asm = PressureSetAssembler(["only"], (LO, HI))
    s = asm.add(0, 5e3 + ATM, T0, T0)
    assert s is not None and s.gauges.tolist() == [5e3]


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("stale_timeout", 0.0, "stale_timeout must be finite and > 0, got 0.0"),
        ("atmosphere", math.inf, "atmosphere must be finite and > 0, got inf"),
        ("tolerance", -1.0, "tolerance must be finite and >= 0, got -1.0"),
        ("sync_tolerance", math.nan, "sync_tolerance must be finite and >= 0, got nan"),
    ],
)
def test_a_bad_setting_names_itself_the_rule_and_the_value(field, value, message):
    asm = make()
    with pytest.raises(ValueError) as err:
        setattr(asm, field, value)
    assert str(err.value) == message


# --- verdicts and their messages --------------------------------------------------------


def test_before_any_data_there_is_no_sample_and_no_spread():
    asm = make(sync_tolerance=0.001)
    count, absolute = asm.samples(1)
    assert count == 0 and math.isnan(absolute)
    assert math.isnan(asm.stamp_spread())
    c = asm.check(1, T0)
    assert (c.level, c.short, c.message) == (Level.WARN, "no data yet", "no data yet")


def test_samples_counts_every_message_and_keeps_the_latest_absolute_pressure():
    asm = make()
    for k, gauge in enumerate([1e3, 2e3, 3e3, 4e3]):
        asm.add(2, gauge + ATM, T0 + k * MS, T0 + k * MS)
    assert asm.samples(2) == (4, 4e3 + ATM)
    assert asm.samples(0)[0] == 0


def test_a_good_sample_reads_ok_with_its_gauge_and_age():
    asm = make()
    asm.add(0, 1234.4 + ATM, T0, T0)
    c = asm.check(0, T0 + 250 * MS)
    assert c == InputCheck(
        Level.OK,
        "ok",
        "gauge pressure 1234 Pa",
        gauge=pytest.approx(1234.4, abs=1e-9),
        age=pytest.approx(0.25, abs=1e-12),
    )


def test_a_non_finite_sample_names_the_value():
    asm = make()
    asm.add(1, math.nan, T0, T0)
    c = asm.check(1, T0)
    assert (c.level, c.short, c.message) == (Level.ERROR, "pressure is nan", "pressure is nan")
    assert math.isnan(c.gauge)


def test_an_out_of_range_sample_says_gauge_range_and_absolute():
    asm = make(tolerance=1000.0)
    asm.add(0, -3000.0 + ATM, T0, T0)
    c = asm.check(0, T0)
    assert (c.level, c.short) == (Level.ERROR, "out of range")
    assert c.message == "gauge pressure -3000 Pa outside [0, 380000] Pa (absolute 98325 Pa)"
    assert math.isnan(c.gauge)


def test_a_stale_sample_says_its_age_and_the_timeout():
    asm = make(stale_timeout=0.25)
    asm.add(0, 1e3 + ATM, T0, T0)
    c = asm.check(0, T0 + 600 * MS)
    assert (c.level, c.short) == (Level.ERROR, "stale")
    assert c.message == "stale: no pressure for 0.60 s (stale_timeout 0.25 s)"
    assert c.age == pytest.approx(0.6, abs=1e-12)


def test_the_tolerance_window_includes_its_ends():
    """Exactly `tolerance` outside the range is still clipped in; a little more is an error."""
    asm = make(tolerance=1000.0)
    asm.add(0, LO - 1000.0 + ATM, T0, T0)
    asm.add(1, HI + 1000.0 + ATM, T0, T0)
    assert [asm.check(k, T0).gauge for k in (0, 1)] == [LO, HI]
    asm.add(0, LO - 1000.5 + ATM, T0, T0)
    asm.add(1, HI + 1000.5 + ATM, T0, T0)
    assert [asm.check(k, T0).level for k in (0, 1)] == [Level.ERROR, Level.ERROR]


def test_the_stale_window_includes_its_end():
    asm = make(stale_timeout=0.5)
    asm.add(0, 1e3 + ATM, T0, T0)
    assert asm.check(0, T0 + 500 * MS).level is Level.OK
    assert asm.check(0, T0 + 500 * MS + 1).level is Level.ERROR
    # and a set whose oldest sample is exactly stale_timeout old is still complete
    asm = make(stale_timeout=0.5)
    asm.add(0, 1e3 + ATM, T0, T0)
    asm.add(1, 2e3 + ATM, T0 + 500 * MS, T0 + 500 * MS)
    assert asm.add(2, 3e3 + ATM, T0 + 500 * MS, T0 + 500 * MS) is not None
    asm = make(stale_timeout=0.5)
    asm.add(0, 1e3 + ATM, T0, T0)
    asm.add(1, 2e3 + ATM, T0 + 500 * MS + 1, T0 + 500 * MS + 1)
    assert asm.add(2, 3e3 + ATM, T0 + 500 * MS + 1, T0 + 500 * MS + 1) is None


def test_the_sync_window_includes_its_end_and_works_down_to_one_nanosecond():
    asm = make(sync_tolerance=0.001)
    assert feed(asm, [1e3, 2e3, 3e3], T0, stamps=[T0, T0 + MS, T0]) is not None  # exactly 1 ms apart
    assert feed(asm, [1e3, 2e3, 3e3], T0 + MS, stamps=[T0, T0 + MS + 1, T0]) is None
    asm = make(sync_tolerance=1e-9)
    assert feed(asm, [1e3, 2e3, 3e3], T0, stamps=[T0, T0 + 1, T0]) is not None
    assert feed(asm, [1e3, 2e3, 3e3], T0 + MS, stamps=[T0, T0 + 2, T0]) is None
    assert asm.unsynchronized == 1
    w = asm.sync_check(T0 + 501 * MS)
    assert w.level is Level.WARN and "sync_tolerance 1e-09 s" in w.message


# --- transitions -----------------------------------------------------------------------


def test_transitions_carry_the_actuator_the_level_and_the_message():
    asm = make()
    feed(asm, [1e3, math.nan - ATM, 3e3], T0)
    assert asm.transitions() == [
        Transition("m1", Level.OK, "gauge pressure 1000 Pa"),
        Transition("m2", Level.ERROR, "pressure is nan"),
        Transition("m3", Level.OK, "gauge pressure 3000 Pa"),
    ]
    assert asm.transitions() == []


def test_a_recheck_that_changes_no_level_reports_nothing_and_one_that_does_reports_it():
    asm = make(tolerance=0.0)
    feed(asm, [HI + 500.0, 1e3, 1e3], T0)
    asm.transitions()
    asm.atmosphere = ATM + 1.0  # every level stays what it was
    asm.tolerance = 100.0
    assert asm.transitions() == []
    asm.tolerance = 1000.0  # m1's reading is now inside the slack
    assert asm.transitions() == [Transition("m1", Level.OK, "gauge pressure 380000 Pa")]


# --- counters, the sync warning and rate mode -------------------------------------------


def test_each_refused_set_is_counted_once():
    """The first round completes a set at its third sample; as nothing is taken, every sample
    after that completes a set of fresh samples again: 1 + 3 + 3 refusals."""
    asm = make(sync_tolerance=0.001)
    for k in range(3):
        t = T0 + k * 10 * MS
        assert feed(asm, [1e3, 2e3, 3e3], t, stamps=[t, t - 5 * MS, t]) is None
    assert asm.unsynchronized == 7
    assert asm.sets == 0


def test_inputs_that_never_line_up_warn_stale_timeout_after_every_actuator_first_reported():
    """Free-running regulators 5 ms apart with sync_tolerance 1 ms, from the start: no set is
    ever taken, and the warning comes 0.5 s after the last actuator's first sample, although
    fresh samples keep arriving (it used to count from the oldest latest sample, so a live
    stream of mixed stamps never warned and the status said OK while nothing was published)."""
    asm = make(sync_tolerance=0.001, stale_timeout=0.5)
    asm.add(0, 1e3 + ATM, T0, T0)
    assert asm.sync_check(T0 + 600 * MS).level is Level.OK  # m2, m3 have not reported: their WARN says it
    t_all = T0 + 100 * MS
    asm.add(1, 2e3 + ATM, t_all - 5 * MS, t_all)
    asm.add(2, 3e3 + ATM, t_all, t_all)
    t = t_all
    while t < t_all + 510 * MS:  # a live, never synchronized stream: 10 ms period
        t += 10 * MS
        assert feed(asm, [1e3, 2e3, 3e3], t, stamps=[t, t - 5 * MS, t]) is None
        if t <= t_all + 500 * MS:
            assert asm.sync_check(t).level is Level.OK
    assert asm.sets == 0
    w = asm.sync_check(t)
    assert (w.level, w.short) == (Level.WARN, "unsynchronized")
    assert w.message == (
        "inputs not synchronized: stamps spread 0.0050 s > sync_tolerance 0.001 s "
        "(no consistent set for 0.51 s)"
    )


def test_the_same_in_rate_mode():
    asm = make(every_set=False, sync_tolerance=0.001, stale_timeout=0.5)
    t = T0
    while t <= T0 + 520 * MS:
        feed(asm, [1e3, 2e3, 3e3], t, stamps=[t, t - 5 * MS, t])
        assert asm.latest(t) is None
        assert asm.sync_check(t).level is (Level.OK if t <= T0 + 500 * MS else Level.WARN)
        t += 10 * MS


def test_checks_passed_by_the_caller_that_claim_good_inputs_before_any_data_give_no_warning():
    asm = make(sync_tolerance=0.001)
    good = [InputCheck(Level.OK, "ok", "")] * 3
    assert asm.sync_check(T0 + 10_000 * MS, good).level is Level.OK


def test_the_sync_warning_counts_from_the_last_set_taken_not_from_the_latest_samples():
    asm = make(sync_tolerance=0.001, stale_timeout=0.5)
    assert feed(asm, [1e3, 2e3, 3e3], T0, stamps=[T0, T0 - 5 * MS, T0]) is None  # all there, mixed
    t1 = T0 + 200 * MS
    assert feed(asm, [1e3, 2e3, 3e3], t1) is not None  # taken at t1
    t2 = T0 + 300 * MS
    assert feed(asm, [1e3, 2e3, 3e3], t2, stamps=[t2, t2 - 5 * MS, t2]) is None
    assert asm.sync_check(t1 + 500 * MS).level is Level.OK
    w = asm.sync_check(t1 + 501 * MS)
    assert w.level is Level.WARN and w.message.endswith("(no consistent set for 0.50 s)")


def test_rate_mode_sync_warning_counts_from_the_last_set_published():
    asm = make(every_set=False, sync_tolerance=0.001, stale_timeout=0.5)
    feed(asm, [1e3, 2e3, 3e3], T0)
    assert asm.latest(T0 + 100 * MS).new  # taken at T0 + 100 ms
    t2 = T0 + 300 * MS
    feed(asm, [1e3, 2e3, 3e3], t2, stamps=[t2, t2 - 5 * MS, t2])
    assert asm.sync_check(T0 + 600 * MS).level is Level.OK
    assert asm.sync_check(T0 + 601 * MS).level is Level.WARN


def test_no_sync_warning_while_an_input_is_bad_or_when_sync_is_switched_off():
    asm = make(sync_tolerance=0.001, stale_timeout=0.5)
    feed(asm, [1e3, 2e3, 3e3], T0, stamps=[T0, T0 - 5 * MS, T0])
    t = T0 + 400 * MS
    feed(asm, [1e3, 2e3, 3e3], t, stamps=[t, t - 5 * MS, t])
    late = T0 + 800 * MS
    assert asm.sync_check(late).level is Level.WARN  # positive control
    # the inputs' own verdicts are what the caller passes: an error there covers it
    bad = [InputCheck(Level.ERROR, "stale", "stale")] + asm.checks(late)[1:]
    assert asm.sync_check(late, bad).level is Level.OK
    # inputs gone stale: their errors say it, the sync check does not add a warning
    assert asm.sync_check(t + 501 * MS).level is Level.OK
    asm.sync_tolerance = 0.0
    assert asm.sync_check(late).level is Level.OK


def test_rate_mode_repeats_exactly_the_last_set_and_counts_each_held_publication():
    asm = make(every_set=False, sync_tolerance=0.001)
    feed(asm, [1e3, 2e3, 3e3], T0, stamps=[T0, T0 + 1, T0])
    first = asm.latest(T0)
    assert first.new is True and first.stamp_ns == T0 + 1
    again = asm.latest(T0 + MS)
    assert again.new is False and again.stamp_ns == T0 + 1 and again.gauges.tolist() == [1e3, 2e3, 3e3]
    t = T0 + 10 * MS
    feed(asm, [5e3, 6e3, 7e3], t, stamps=[t, t - 3 * MS, t])
    for k in range(2):
        held = asm.latest(t + k * MS)
        assert held.new is False and held.stamp_ns == T0 + 1 and held.gauges.tolist() == [1e3, 2e3, 3e3]
    assert asm.unsynchronized == 2
    assert asm.sets == 1


def test_rate_mode_publishes_nothing_until_a_first_synchronized_set():
    asm = make(every_set=False, sync_tolerance=0.001)
    feed(asm, [1e3, 2e3, 3e3], T0, stamps=[T0, T0 - 5 * MS, T0])
    assert asm.latest(T0) is None
    assert asm.unsynchronized == 0 and asm.sets == 0


def test_rate_mode_recomputes_the_set_after_a_change_of_atmosphere():
    """The repeated set was computed under the old atmosphere: it is not repeated."""
    asm = make(every_set=False)
    feed(asm, [1e3, 2e3, 3e3], T0)
    assert asm.latest(T0).gauges.tolist() == [1e3, 2e3, 3e3]
    asm.atmosphere = ATM - 500.0
    s = asm.latest(T0 + MS)
    assert s is not None and s.new
    np.testing.assert_array_equal(s.gauges, [1.5e3, 2.5e3, 3.5e3])


def test_the_stamp_spread_waits_for_every_actuator_then_is_exact():
    """A missing actuator has no stamp: no spread (NaN), not the distance to stamp 0."""
    asm = make(sync_tolerance=0.001)
    asm.add(0, 1e3 + ATM, T0, T0)
    asm.add(2, 1e3 + ATM, T0 + 3 * MS, T0 + 3 * MS)
    assert math.isnan(asm.stamp_spread())
    asm.add(1, 1e3 + ATM, T0 + 1 * MS, T0 + 4 * MS)
    assert asm.stamp_spread() == pytest.approx(0.003, abs=1e-12)
