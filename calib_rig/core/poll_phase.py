"""Where a periodic poll should fall: just after the bursts of the stream that makes its work decidable.

A poll every P adds to a sample's latency the time from the sample's arrival to the next poll:
uniform in [0, P) when the poll's grid runs free of the data, P/2 on average and nearly P at the
99th percentile. Data that come in bursts have a phase: a serial device's samples reach the host
a read at a time (the simulator writes a tick's frames together; a USB-serial adapter hands on
what its latency timer gathered), and a node that publishes what one poll made decidable sends a
burst each poll. A poll that falls ``target_lag_s`` after each burst adds only that.

``poll_shift_s`` is the correction of the next poll, from the time since the newest message of
the stream the poll locks to (its DDS reception stamp) when the poll began: a fraction ``gain``
of the error, the error taken modulo the period (a poll just before a burst is early, not late
by almost a period), and at most ``max_shift_fraction`` of the period. A stream without bursts
(each sample alone) gives lags spread over the sample period; the grid then moves by at most
±P/4 a poll and keeps its average rate within that bound.
"""

from __future__ import annotations

# The time a poll falls after its stream's newest message: a burst's messages arrive ~0.1 ms apart
# (one publish each), and a poll inside a burst sees a newest message younger than this and moves
# later, so the poll settles this long after a burst's last message.
TARGET_LAG_S = 0.0005
GAIN = 0.5
MAX_SHIFT_FRACTION = 0.25


def poll_shift_s(lag_s: float, *, period_s: float, target_lag_s: float = TARGET_LAG_S, gain: float = GAIN,
                 max_shift_fraction: float = MAX_SHIFT_FRACTION) -> float:
    """Seconds to add to the next poll's time (negative: earlier) for a newest message ``lag_s`` old.

    The error is lag − target wrapped into [−P/2, P/2): positive when the poll came late after
    a burst (move earlier), negative when it came too soon after one or just before the next
    (move later).
    """
    if period_s <= 0.0:
        raise ValueError(f'poll period must be positive, got {period_s!r}')
    error_s = (lag_s - target_lag_s + period_s / 2.0) % period_s - period_s / 2.0
    limit_s = max_shift_fraction * period_s
    return min(max(-gain * error_s, -limit_s), limit_s)
