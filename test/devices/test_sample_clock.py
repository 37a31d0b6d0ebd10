"""SampleClock: stamps free of serial latency jitter and, once acquired, without steps."""

from __future__ import annotations

import numpy as np
import pytest

from calib_rig.devices.framing import SampleClock

PERIOD_S = 0.002


def _stamps(*, seconds: float, seed: int, drift: float = 0.0, latency_s: float = 0.03):
    """A 500 Hz device whose frames arrive in reads of 5–40 frames, each read 0.1 ms … latency_s late."""
    rng = np.random.default_rng(seed)
    clock = SampleClock(sample_period_s=PERIOD_S)
    t0 = 1000.0
    n = int(seconds / PERIOD_S)
    k, counters, stamps = 0, [], []
    while k < n:
        batch = int(rng.integers(5, 40))
        frames = list(range(k, min(k + batch, n)))
        last = frames[-1]
        receive_s = t0 + last * PERIOD_S * (1.0 + drift) + rng.uniform(1e-4, latency_s)
        for counter, stamp, _ in clock.stamp_frames(frames, frames, receive_s):
            counters.append(counter)
            stamps.append(stamp)
        k += batch
    true_s = t0 + np.array(counters) * PERIOD_S * (1.0 + drift)
    return np.array(counters), np.array(stamps), true_s


@pytest.mark.parametrize('drift', [0.0, 50e-6, -50e-6])   # a crystal off by 50 ppm either way
def test_after_acquisition_stamps_never_step_and_follow_the_device(drift):
    counters, stamps, true_s = _stamps(seconds=60.0, seed=4, drift=drift)
    # Acquired: past acquire_s and within ACQUIRE_GAP_S of the least-latency bound (a few seconds of reads).
    acquired = counters * PERIOD_S >= 10.0
    step = np.diff(stamps)[acquired[1:]]
    # Consecutive stamps one device period apart to within the 200 ppm slew around the measured
    # drift, which on this jittery link (30 ms) is within 100 ppm of the true one: no step a fit
    # could bend around.
    assert np.max(np.abs(step / (PERIOD_S * (1.0 + drift)) - 1.0)) <= 300e-6
    # And close to the true times: late by about the least latency, never by the jitter (30 ms).
    error_s = (stamps - true_s)[counters * PERIOD_S >= 10.0]
    assert 0.0 <= error_s.min() and error_s.max() < 2e-3


def test_a_jittery_start_is_acquired_quickly():
    counters, stamps, true_s = _stamps(seconds=4.0, seed=5, latency_s=0.05)
    error_s = (stamps - true_s)[counters * PERIOD_S >= 2.0]
    assert error_s.max() < 3e-3


def _clean_link_errors(*, drift: float, seconds: float = 60.0, seed: int = 8):
    """A 200 Hz device read one frame at a time with 0.30 ms of least latency, which only one read
    in 400 meets; the others wait 0.05-0.6 ms more (a host whose wake-up time varies)."""
    period = 0.005
    rng = np.random.default_rng(seed)
    clock = SampleClock(sample_period_s=period)
    n = int(seconds / period)
    late = np.where(rng.random(n) < 1 / 400, 0.0, rng.uniform(0.05e-3, 0.6e-3, n))
    true_s = 500.0 + np.arange(n) * period * (1.0 + drift)
    stamps = np.array([clock.stamp_frames([k], [k], true_s[k] + 0.3e-3 + late[k])[0][1] for k in range(n)])
    return np.arange(n) * period, stamps - true_s, clock


@pytest.mark.parametrize('drift', [0.0, 40e-6, -150e-6, 250e-6])
def test_on_a_clean_link_the_measured_drift_keeps_the_stamps_steady(drift):
    # Rising at the largest drift (100 ppm) between two least-latency frames, the envelope stood
    # up to 0.4 ms above the floor, and the IMU's and the encoder's stamps wandered apart by that
    # much (bench/live_stamps.py). Rising at the measured drift, they stay at the floor: within
    # 30 µs over the last 30 s, also for crystals 150 ppm fast and 250 ppm slow, beyond the 100 ppm
    # the envelope may rise before the drift is measured (the slow one's bound, left behind in the
    # first 10 s, is lifted back once the drift is known).
    t, error, clock = _clean_link_errors(drift=drift)
    assert clock.drift.drift == pytest.approx(drift, abs=2e-6)
    settled = error[t >= 30.0]
    assert settled.min() >= 0.3e-3 - 5e-6 and settled.max() <= 0.3e-3 + 30e-6
