"""RateLimiter, model_node's visualization_rate policy, on made-up times (no clock, no DDS):
every rule of cctm_model.policy.rate_limit, then a randomized stream checked against the two
promises (never two shows closer than a period; the latest update never left unshown)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cctm_model.policy.rate_limit import RateLimiter, check_rate

MS = 1_000_000  # [ns]
T0 = 1_700_000_000_000_000_000  # an arbitrary start [ns]


def test_rate_zero_shows_every_update_at_once():
    rl = RateLimiter(0.0)
    assert all(rl.offer(T0 + k) for k in range(100))  # 1 ns apart: still every one
    assert not rl.pending
    assert not rl.poll(T0 + 10**9)  # nothing held


def test_the_first_update_is_shown_at_once():
    rl = RateLimiter(50.0)
    assert rl.offer(T0) and not rl.pending


def test_updates_within_a_period_are_held_and_the_poll_shows_the_latest_once():
    rl = RateLimiter(50.0)  # 20 ms
    assert rl.offer(T0)
    assert not rl.offer(T0 + 5 * MS) and rl.pending
    assert not rl.offer(T0 + 19 * MS) and rl.pending
    assert not rl.poll(T0 + 19 * MS)  # a poll before the period is over shows nothing
    assert rl.pending
    assert rl.poll(T0 + 20 * MS)  # exactly one period after the last show
    assert not rl.pending
    assert not rl.poll(T0 + 60 * MS)  # nothing new since: nothing to show


def test_an_update_a_period_after_the_last_show_is_shown_at_once():
    rl = RateLimiter(50.0)
    assert rl.offer(T0)
    assert not rl.offer(T0 + 20 * MS - 1)
    assert rl.offer(T0 + 20 * MS)  # the period counts from the last show, not from the last offer
    assert not rl.pending
    assert not rl.offer(T0 + 39 * MS)
    assert rl.offer(T0 + 45 * MS)  # a new update past the period also clears what was held
    assert not rl.pending and not rl.poll(T0 + 100 * MS)


def test_the_period_counts_from_a_poll_show_too():
    rl = RateLimiter(10.0)  # 100 ms
    assert rl.offer(T0)
    assert not rl.offer(T0 + 50 * MS)
    assert rl.poll(T0 + 130 * MS)
    assert not rl.offer(T0 + 200 * MS)  # 70 ms after the poll's show
    assert rl.offer(T0 + 230 * MS)


def test_a_clock_that_goes_back_starts_the_period_afresh():
    rl = RateLimiter(10.0)
    assert rl.offer(T0)
    assert rl.offer(T0 - 5 * MS)  # before the last show: shown, and the period restarts there
    assert not rl.offer(T0 + 90 * MS)  # 95 ms after it
    assert rl.poll(T0 - 10 * MS)  # a poll with the clock gone back shows the held update
    assert not rl.pending


def test_rate_changes_apply_from_the_next_call():
    rl = RateLimiter(10.0)
    assert rl.offer(T0)
    rl.rate = 50.0  # 20 ms from the last show
    assert rl.offer(T0 + 20 * MS)
    assert not rl.offer(T0 + 30 * MS) and rl.pending
    rl.rate = 0.0  # every update from now on, and what was held is shown at the next poll
    assert rl.poll(T0 + 30 * MS) and not rl.pending
    assert rl.offer(T0 + 30 * MS) and rl.offer(T0 + 30 * MS + 1)
    rl.rate = 1.0
    assert not rl.offer(T0 + 500 * MS)
    assert rl.offer(T0 + 30 * MS + 1 + 10**9)


@pytest.mark.parametrize("bad", [-1.0, -1e-9, math.nan, math.inf, -math.inf])
def test_a_bad_rate_is_refused_and_changes_nothing(bad):
    with pytest.raises(ValueError, match="finite number >= 0"):
        RateLimiter(bad)
    with pytest.raises(ValueError, match="finite number >= 0"):
        check_rate(bad)
    rl = RateLimiter(50.0)
    assert rl.offer(T0)
    with pytest.raises(ValueError):
        rl.rate = bad
    assert rl.rate == 50.0
    assert not rl.offer(T0 + 10 * MS)  # still 20 ms


def test_check_rate_returns_a_float():
    assert check_rate(30) == 30.0 and isinstance(check_rate(30), float)
    assert check_rate(0) == 0.0


@pytest.mark.parametrize("rate", [1.0, 10.0, 30.0, 50.0, 333.0])
def test_a_random_stream_is_thinned_to_the_rate_and_its_last_update_shown(rate):
    """Updates at random times (bursts and gaps), polled every period as model_node's timer
    does: consecutive shows are at least a period apart, every update is either shown at once
    or followed by a show within a period plus a poll interval, and the stream is thinned."""
    rng = np.random.default_rng(int(rate * 7))
    period = round(1e9 / rate)
    rl = RateLimiter(rate)
    gaps = np.concatenate([rng.exponential(period / 7, 400), rng.exponential(3 * period, 50)])
    rng.shuffle(gaps)
    offers = T0 + np.cumsum(gaps).astype(np.int64)
    polls = np.arange(T0 + period // 3, int(offers[-1]) + 3 * period, period)
    events = sorted(
        [(int(t), 0) for t in offers] + [(int(t), 1) for t in polls]
    )  # an offer before a poll at the same time
    shows, unshown_since = [], None
    for t, is_poll in events:
        shown = rl.poll(t) if is_poll else rl.offer(t)
        if shown:
            shows.append(t)
            unshown_since = None
        elif not is_poll and unshown_since is None:
            unshown_since = t
        if unshown_since is not None:
            assert t - unshown_since <= 2 * period, "an update left unshown for more than a period and a poll"
    assert unshown_since is None and not rl.pending  # the last update was shown
    assert np.all(np.diff(shows) >= period)
    assert len(shows) < len(offers)  # it did thin (bursts are 7 updates a period)


def test_nothing_is_pending_before_the_first_update_or_after_a_show():
    lim = RateLimiter(10.0)
    assert lim.pending is False
    assert lim.poll(0) is False and lim.poll(10**9) is False  # nothing offered: nothing shown
    assert lim.offer(5 * 10**9) is True
    assert lim.pending is False
    assert lim.offer(5 * 10**9 + 1) is False and lim.pending is True
    assert lim.poll(6 * 10**9) is True
    assert lim.pending is False


def test_a_second_update_in_the_same_nanosecond_as_a_show_is_held():
    lim = RateLimiter(10.0)
    assert lim.offer(10**9) is True
    assert lim.offer(10**9) is False  # zero time since the show is not a clock going back
    assert lim.poll(10**9 + 99_999_999) is False
    assert lim.poll(10**9 + 100_000_000) is True
