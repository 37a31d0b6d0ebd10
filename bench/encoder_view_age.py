#!/usr/bin/env python3
"""How old the encoder's ω is when the motor node's interlock judges it, from a run's bag.

    source .install/env.sh && python bench/encoder_view_age.py RUN_DIR [...]

Two numbers, from the bag alone:

- *encoder path*: each ``table/state`` received by the recorder − its stamp (the sample's time on the
  host's clock): serial, the encoder node, DDS. The recorder stands for every reader (they hear the
  same writer at about the same time); the recorder's own delay only adds to it.
- *view age at the interlock*: the motor node's ``/diagnostics`` status carries
  ``encoder_view_age_max_ms``, the largest (tick time − stamp of the newest encoder sample it holds)
  over each second of running legs, and ``encoder_view_age_run_max_ms`` over the run. It is what the
  overspeed and disagreement rules lose against their 0.15 s; its excess over the encoder path is
  the motor node's own reading (its 20 ms tick, and the tick waiting to be run).

Percentiles in ms over the running legs (table/state while motor/state says RUNNING).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib_rig.bag.fields import motor_fields, stamp_ns  # noqa: E402
from calib_rig.bag.reader import BagReader  # noqa: E402
from calib_rig.topics import TOPIC_DIAGNOSTICS, TOPIC_MOTOR, TOPIC_TABLE  # noqa: E402

QUANTILES = (50, 90, 99, 100)
STATE_RUNNING = 1


def _running_intervals(bag: BagReader) -> list[tuple[int, int]]:
    """(start, end) stamps in ns of the motor node's RUNNING stretches."""
    intervals, start = [], None
    for message in bag.raw_messages([bag.resolve(TOPIC_MOTOR)]):
        stamp, state, _ = motor_fields(message.data)
        if state == STATE_RUNNING and start is None:
            start = stamp
        elif state != STATE_RUNNING and start is not None:
            intervals.append((start, stamp))
            start = None
    return intervals


def view_ages(bag_dir: Path) -> dict[str, np.ndarray]:
    with BagReader(bag_dir) as bag:
        running = _running_intervals(bag)
        starts = np.array([a for a, _ in running], dtype=np.int64)
        ends = np.array([b for _, b in running], dtype=np.int64)
        path = []
        for message in bag.raw_messages([bag.resolve(TOPIC_TABLE)]):
            stamp = stamp_ns(message.data)
            k = np.searchsorted(starts, stamp, side='right') - 1
            if k >= 0 and stamp <= ends[k]:
                path.append(message.timestamp_ns - stamp)
        per_second, run_max = [], []
        for message in bag.messages([TOPIC_DIAGNOSTICS]):
            for status in message.msg.status:
                if not status.name.endswith('motor_command'):
                    continue
                values = {kv.key: kv.value for kv in status.values}
                if 'encoder_view_age_max_ms' in values:
                    per_second.append(float(values['encoder_view_age_max_ms']))
                    run_max.append(float(values['encoder_view_age_run_max_ms']))
    seconds = np.array(per_second)
    return {'encoder path': np.array(path) / 1e6, 'view age, max of each second': seconds[seconds > 0],
            'view age, run max': np.array(run_max[-1:])}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('runs', nargs='+', type=Path, help='run folders (each with its bag/)')
    args = parser.parse_args(argv)
    for run in args.runs:
        print(f'{run}:')
        for name, values in view_ages(run / 'bag').items():
            if not len(values):
                print(f'  {name}: none in the bag')
                continue
            quantiles = ' / '.join(f'{np.percentile(values, q):.1f}' for q in QUANTILES)
            print(f'  {name:30s} p50 / p90 / p99 / max ms: {quantiles}  ({len(values)} values)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
