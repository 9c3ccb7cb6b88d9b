"""CaptureWatch, fit_node's measurement_timeout policy, on made-up times (no clock, no DDS):
every rule of cctm_model.policy.capture_watch."""

from __future__ import annotations

import math

import pytest

from cctm_model.policy import CaptureWatch as ExportedWatch
from cctm_model.policy.capture_watch import ERROR_FACTOR, CaptureWatch, check_timeout
from cctm_model.policy.pressure_set import Level

MS = 1_000_000  # [ns]
T0 = 1_700_000_000_000_000_000  # an arbitrary start [ns]


def test_exported_from_the_policy_package():
    assert ExportedWatch is CaptureWatch


def test_the_error_factor_is_three():
    assert ERROR_FACTOR == 3.0


def test_ok_while_the_last_capture_is_younger_than_the_timeout():
    w = CaptureWatch(0.3, T0)
    w.captured(T0 + 10 * MS)
    c = w.check(T0 + 10 * MS)
    assert c.level is Level.OK and c.age == 0.0
    c = w.check(T0 + 310 * MS)  # exactly one timeout: still OK
    assert c.level is Level.OK
    assert c.age == pytest.approx(0.3)
    assert "last capture 0.30 s ago" == c.message


def test_warn_past_the_timeout_then_error_past_three_timeouts():
    w = CaptureWatch(0.3, T0)
    w.captured(T0)
    c = w.check(T0 + 301 * MS)
    assert c.level is Level.WARN
    assert c.message == "no capture for 0.30 s (measurement_timeout 0.3 s)"
    assert w.check(T0 + 900 * MS).level is Level.WARN  # exactly 3 timeouts: still WARN
    c = w.check(T0 + 901 * MS)
    assert c.level is Level.ERROR
    assert c.message == "no capture for 0.90 s (measurement_timeout 0.3 s)"
    assert w.check(T0 + 3600 * 10**9).level is Level.ERROR  # and stays so


def test_a_new_capture_makes_it_ok_again():
    w = CaptureWatch(0.3, T0)
    w.captured(T0)
    assert w.check(T0 + 2000 * MS).level is Level.ERROR
    w.captured(T0 + 2000 * MS)
    assert w.check(T0 + 2000 * MS).level is Level.OK
    assert w.captures == 2


def test_before_the_first_capture_ok_for_one_timeout_from_the_start_then_warn_for_good():
    w = CaptureWatch(1.0, T0)
    c = w.check(T0 + 500 * MS)
    assert c.level is Level.OK and c.message == "waiting for the first capture"
    assert w.check(T0 + 1000 * MS).level is Level.OK
    c = w.check(T0 + 1001 * MS)
    assert c.level is Level.WARN and c.message.startswith("no capture yet")
    assert "measurement_timeout 1 s" in c.message
    # Never an ERROR before the first capture, however long.
    c = w.check(T0 + 100 * 10**9)
    assert c.level is Level.WARN and c.age == pytest.approx(100.0)
    assert w.captures == 0


def test_timeout_zero_is_not_watched():
    w = CaptureWatch(0.0, T0)
    assert not w.enabled
    for t in (T0, T0 + 10**12):
        c = w.check(t)
        assert c.level is Level.OK and math.isnan(c.age)
    w.captured(T0)
    assert w.check(T0 + 10**12).level is Level.OK


def test_a_new_timeout_applies_at_once_to_the_age_reached():
    w = CaptureWatch(1.0, T0)
    w.captured(T0)
    now = T0 + 700 * MS
    assert w.check(now).level is Level.OK
    w.timeout = 0.5
    assert w.check(now).level is Level.WARN
    w.timeout = 0.2
    assert w.check(now).level is Level.ERROR
    w.timeout = 0.0
    assert w.check(now).level is Level.OK
    w.timeout = 2.0
    assert w.check(now).level is Level.OK
    assert w.timeout == 2.0 and w.enabled


def test_a_clock_that_went_back_counts_as_age_zero():
    w = CaptureWatch(0.3, T0)
    w.captured(T0 + 10**9)
    c = w.check(T0)
    assert c.level is Level.OK and c.age == 0.0
    assert w.age(T0) == 0.0


def test_age_counts_from_the_start_then_from_the_last_capture():
    w = CaptureWatch(0.3, T0)
    assert w.age(T0 + 250 * MS) == pytest.approx(0.25)
    w.captured(T0 + 200 * MS)
    assert w.age(T0 + 250 * MS) == pytest.approx(0.05)


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, -math.inf])
def test_a_bad_timeout_is_refused_and_changes_nothing(bad):
    with pytest.raises(ValueError, match="measurement_timeout"):
        check_timeout(bad)
    with pytest.raises(ValueError):
        CaptureWatch(bad, T0)
    w = CaptureWatch(0.3, T0)
    with pytest.raises(ValueError):
        w.timeout = bad
    assert w.timeout == 0.3


def test_check_timeout_returns_a_float():
    assert check_timeout(1) == 1.0 and isinstance(check_timeout(1), float)
    assert check_timeout(0) == 0.0
