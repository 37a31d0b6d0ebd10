#!/usr/bin/env python3
"""Where the latency IMU stamp → ErrorState builds up in a run, from its bag's reception stamps.

    source .install/env.sh && python bench/latency_stages.py RUN_DIR [...]

The recorder stamps each message with the time the DDS layer received it (nodes.recorder), so one
bag splits the path of a reference into stages, per reference:

- *decidable*: the reference for IMU stamp t needs its encoder window complete (the stream up to
  t + w − T_s/2: core.reference.window_complete_lead_s, w and T_s from the run's cell_config.yaml) and
  a motor state stamped at or after t; the later of the two arrivals (all encoder samples up to the
  completing one, the first such motor state), minus t. Of which *encoder* (the completing encoder
  sample alone) and how many references the motor state gated;
- *reference model stage*: the reference received − decidable;
- *estimator stage*: an ErrorState received − the reference with its stamp received.

The recorder's reception stands for every reader's (they hear the same writer at about the same
time). Percentiles in ms. A run folder (bench/graph_rates.py's or the runner's).
"""

from __future__ import annotations

import argparse
import struct
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib_rig.bag.fields import HEAD, imu_fields, table_fields  # noqa: E402
from calib_rig.bag.reader import BagReader  # noqa: E402
from calib_rig.core.cell_config import load_cell_config  # noqa: E402
from calib_rig.core.reference import window_complete_lead_s  # noqa: E402
from calib_rig.topics import TOPIC_ERROR_STATE, TOPIC_MOTOR, TOPIC_REFERENCE, TOPIC_TABLE  # noqa: E402

_STAMP = struct.Struct('<iI')


def _stamp_ns(data: bytes) -> int:
    sec, nsec, _ = HEAD.unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


def _bag_and_lead_of(run: Path) -> tuple[Path, float]:
    """The run's bag and its window-complete lead (s), from the run's own cell_config.yaml."""
    found = sorted(run.glob('**/cell_config.yaml'))
    if not found or not (found[0].parent / 'bag').is_dir():
        raise SystemExit(f'{run}: no run folder (cell_config.yaml beside a bag) in it')
    config = load_cell_config(found[0])
    sampling, _ = config.require_devices()
    lead_s = window_complete_lead_s(half_window_s=config.node('reference_model')['half_window_s'],
                                    sample_period_s=sampling.encoder_sample_period_s)
    return found[0].parent / 'bag', lead_s


def stages(bag_path: Path, *, lead_s: float) -> dict[str, np.ndarray | int]:
    encoder_stamp, encoder_rx, motor, references, error_states = [], [], [], {}, []
    with BagReader(bag_path) as bag:
        names = {bag.resolve(t): t for t in (TOPIC_TABLE, TOPIC_REFERENCE, TOPIC_ERROR_STATE, TOPIC_MOTOR)}
        for m in bag.raw_messages(list(names)):
            kind = names[m.topic]
            if kind == TOPIC_TABLE:
                encoder_stamp.append(table_fields(m.data)[0])
                encoder_rx.append(m.timestamp_ns)
            elif kind == TOPIC_REFERENCE:
                references[imu_fields(m.data)[0]] = m.timestamp_ns
            elif kind == TOPIC_MOTOR:
                motor.append((_stamp_ns(m.data), m.timestamp_ns))
            else:
                error_states.append((_stamp_ns(m.data), m.timestamp_ns))
    order = np.argsort(encoder_stamp)
    enc_stamp = np.asarray(encoder_stamp, dtype=np.int64)[order]
    enc_in = np.maximum.accumulate(np.asarray(encoder_rx, dtype=np.int64)[order])   # all up to i have arrived
    motor.sort()
    mot_stamp = np.array([s for s, _ in motor], dtype=np.int64)
    mot_in = np.maximum.accumulate(np.array([r for _, r in motor], dtype=np.int64))
    stamps = np.array(sorted(references), dtype=np.int64)
    received = np.array([references[s] for s in stamps], dtype=np.int64)
    i = np.searchsorted(enc_stamp, stamps + int(round(lead_s * 1e9)))
    j = np.searchsorted(mot_stamp, stamps)
    ok = (i < len(enc_stamp)) & (j < len(mot_stamp))
    encoder = enc_in[i[ok]]
    decidable = np.maximum(encoder, mot_in[j[ok]])
    est = np.array([r - references[s] for s, r in error_states if s in references], dtype=np.int64)
    return {'encoder': (encoder - stamps[ok]) / 1e6, 'decidable': (decidable - stamps[ok]) / 1e6,
            'motor_gated': int(np.count_nonzero(decidable > encoder)),
            'reference_model': (received[ok] - decidable) / 1e6, 'estimator': est / 1e6}


def _line(values: np.ndarray) -> str:
    if len(values) == 0:
        return 'none'
    p50, p90, p99 = np.percentile(values, [50, 90, 99])
    return f'{p50:.2f} / {p90:.2f} / {p99:.2f} (n {len(values)})'


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('runs', nargs='+', type=Path)
    args = parser.parse_args()
    print('| run | decidable − stamp p50 / p90 / p99 ms | of which the encoder | references the motor state gated '
          '| reference model stage | estimator stage |')
    print('|---|---|---|---|---|---|')
    for run in args.runs:
        bag, lead_s = _bag_and_lead_of(run.resolve())
        s = stages(bag, lead_s=lead_s)
        print(f'| {run} | {_line(s["decidable"])} | {_line(s["encoder"])} | {s["motor_gated"]} | '
              f'{_line(s["reference_model"])} | {_line(s["estimator"])} |')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
