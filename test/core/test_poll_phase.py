"""The poll's phase lock (core.poll_phase): a poll settles just after its stream's bursts."""

from __future__ import annotations

import math
import random

import pytest

from calib_rig.core.poll_phase import GAIN, MAX_SHIFT_FRACTION, TARGET_LAG_S, poll_shift_s

PERIOD_S = 0.005


def _settle(burst_period_s: float, *, jitter_s: float = 0.0, polls: int = 400, seed: int = 3) -> list[float]:
    """Polls on a 5 ms grid shifted by poll_shift_s against bursts every burst_period_s: the lags seen."""
    rng = random.Random(seed)
    poll_s, lags = 0.00123, []
    for _ in range(polls):
        newest_burst_s = math.floor(poll_s / burst_period_s) * burst_period_s
        arrival_s = newest_burst_s + rng.uniform(0.0, jitter_s)
        if arrival_s > poll_s:                     # this burst's jitter put it after the poll
            arrival_s -= burst_period_s
        lag_s = poll_s - arrival_s
        lags.append(lag_s)
        poll_s += PERIOD_S + poll_shift_s(lag_s, period_s=PERIOD_S)
    return lags


@pytest.mark.parametrize('burst_period_s', [0.005, 4 / 819.2, 0.0052])
def test_a_poll_settles_the_target_lag_after_periodic_bursts(burst_period_s):
    lags = _settle(burst_period_s)
    settled = lags[50:]
    # The residual is the grid's drift per poll over the gain (0.12 ms / 0.5 at 819.2 Hz's ticks).
    residual_s = abs(burst_period_s - PERIOD_S) / GAIN
    assert max(abs(lag - TARGET_LAG_S) for lag in settled) < residual_s + 1e-6, (min(settled), max(settled))
    assert residual_s < 0.5e-3
    # A free-running grid would see lags spread over the whole period.
    assert max(_settle(burst_period_s, polls=1)) < burst_period_s


def test_jittered_bursts_are_read_soon_after_they_arrive():
    lags = _settle(4 / 819.2, jitter_s=0.0005)[50:]
    assert sum(lags) / len(lags) < 1.0e-3


def test_a_poll_just_before_a_burst_moves_later_and_one_long_after_moves_earlier():
    assert poll_shift_s(PERIOD_S - 0.0002, period_s=PERIOD_S) > 0.0
    assert poll_shift_s(0.002, period_s=PERIOD_S) < 0.0
    assert poll_shift_s(TARGET_LAG_S, period_s=PERIOD_S) == pytest.approx(0.0, abs=1e-15)


def test_the_shift_is_bounded_and_a_stream_without_bursts_keeps_the_rate():
    limit = MAX_SHIFT_FRACTION * PERIOD_S
    assert all(abs(poll_shift_s(lag, period_s=PERIOD_S)) <= limit + 1e-15 for lag in
               [i * 1e-4 for i in range(200)])
    # Samples every 2 ms one at a time (a serial line without a host-side latency timer): the lags are
    # the poll's phase within the sample period, and the polls' mean period stays within the bound.
    rng = random.Random(5)
    periods = []
    for _ in range(2000):
        shift = poll_shift_s(rng.uniform(0.0, 0.002), period_s=PERIOD_S)
        periods.append(PERIOD_S + shift)
    mean_period = sum(periods) / len(periods)
    assert PERIOD_S * (1 - MAX_SHIFT_FRACTION) <= mean_period <= PERIOD_S * (1 + MAX_SHIFT_FRACTION)


def test_a_period_must_be_positive():
    with pytest.raises(ValueError, match='positive'):
        poll_shift_s(0.001, period_s=0.0)
