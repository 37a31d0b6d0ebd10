#!/usr/bin/env python3
"""What a poll thread's wait costs a wakeup: ``threading.Event.wait(timeout)`` against ``time.sleep``.

    python bench/wakeup_costs.py [--seconds 2] [--repeats 7]

nodes.common.SteadyLoop (the reference model's and the estimator's 5 ms polls, the motor command's
20 ms loops, the recorder's and the runner monitor's polls) waits between calls. Each variant here
is a loop that waits 5 ms and does nothing else; the CPU its thread uses (time.thread_time) over the
wall time, % of one core, alternating the two variants ``--repeats`` times in one process (the host's
speed moves within minutes: compare the ratio within a repetition). No ROS.
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time
from collections.abc import Callable

PERIOD_S = 0.005


def _event_wait(seconds: float) -> int:
    event, n, end = threading.Event(), 0, time.monotonic() + seconds
    while time.monotonic() < end:
        event.wait(PERIOD_S)
        n += 1
    return n


def _sleep(seconds: float) -> int:
    n, end = 0, time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(PERIOD_S)
        n += 1
    return n


def _cpu_percent(loop: Callable[[float], int], seconds: float) -> tuple[float, float]:
    """(% of one core, µs of CPU a wakeup)."""
    cpu0, wall0 = time.thread_time(), time.monotonic()
    wakeups = loop(seconds)
    cpu_s, wall_s = time.thread_time() - cpu0, time.monotonic() - wall0
    return 100.0 * cpu_s / wall_s, 1e6 * cpu_s / max(wakeups, 1)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=2.0)
    parser.add_argument('--repeats', type=int, default=7)
    args = parser.parse_args()
    waits, sleeps = [], []
    for _ in range(args.repeats):
        waits.append(_cpu_percent(_event_wait, args.seconds))
        sleeps.append(_cpu_percent(_sleep, args.seconds))
    ratio = statistics.median(s[0] / w[0] for w, s in zip(waits, sleeps))
    print(f'Command: `python bench/wakeup_costs.py --seconds {args.seconds:g} --repeats {args.repeats}`; '
          f'medians of {args.repeats}.\n')
    print('| a loop waiting 5 ms by | % of one core | µs of CPU a wakeup |')
    print('|---|---|---|')
    for name, runs in (('threading.Event.wait(0.005)', waits), ('time.sleep(0.005)', sleeps)):
        print(f'| {name} | {statistics.median(r[0] for r in runs):.2f} | {statistics.median(r[1] for r in runs):.0f} |')
    print(f'\ntime.sleep / Event.wait within a repetition, median: {ratio:.2f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
