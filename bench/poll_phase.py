#!/usr/bin/env python3
"""What the poll's phase lock (core.poll_phase) saves: the wait from a burst's arrival to the poll that reads it.

    source .install/env.sh && python bench/poll_phase.py [--seconds 8] [--repeats 3]

A publisher sends bursts of 4 serialized sensor_msgs/Imu every 4/819.2 s (the simulator's tick at
819.2 Hz, as the encoder driver and the reference model publish: a burst per read or per poll); a
nodes.common.PolledInputs at the nodes' 5 ms polls the topic, once on a free-running grid and once
with ``phase_lock=True``. Per poll that took something: the time since the newest burst was sent,
ms (monotonic clock, one process; the publisher on a thread of its own). The first second of each
run is left out (the lock settling). Each run in a ROS domain of its own (calib_rig.process.claim_ros_domain),
Fast DDS shared memory as in the cell.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib_rig.process import apply_environment, claim_ros_domain, private_environment  # noqa: E402

BURST_PERIOD_S = 4 / 819.2
BURST = 4
POLL_PERIOD_S = 0.005


def measure(*, lock: bool, seconds: float) -> list[float]:
    import rclpy
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu

    from calib_rig.nodes.common import SENSOR_QOS, PolledInputs

    rclpy.init()
    try:
        writer, reader = Node('poll_phase_writer'), Node('poll_phase_reader')
        publisher = writer.create_publisher(Imu, 'burst', SENSOR_QOS)
        inputs = PolledInputs(reader, period_s=POLL_PERIOD_S)
        inputs.add(Imu, 'burst', lambda batch: None, phase_lock=lock)
        data = serialize_message(Imu())
        sent_s: list[float] = []
        lags_s: list[float] = []
        stop = threading.Event()

        def send() -> None:
            start_s, k = time.monotonic(), 0
            while not stop.is_set():
                k += 1
                stop.wait(max(0.0, start_s + k * BURST_PERIOD_S - time.monotonic()))
                for _ in range(BURST):
                    publisher.publish(data)
                sent_s.append(time.monotonic())

        poll = inputs.poll

        def timed_poll() -> None:
            taken = inputs.taken
            poll()
            if inputs.taken > taken and sent_s:
                lags_s.append(time.monotonic() - sent_s[-1])

        assert inputs._loop is not None
        inputs._loop._work = timed_poll   # the nodes' loop, grid and shift; the bench only times each poll
        time.sleep(1.0)                   # discovery
        sender = threading.Thread(target=send, daemon=True)
        sender.start()
        inputs.start()
        time.sleep(seconds + 1.0)
        stop.set()
        inputs.stop()
        sender.join(1.0)
        settled = int(1.0 / POLL_PERIOD_S)
        return lags_s[settled:]
    finally:
        rclpy.try_shutdown()


def percentiles(values: list[float]) -> tuple[float, float, float]:
    """p50, p90, p99 in ms."""
    ordered = sorted(values)
    at = [ordered[min(len(ordered) - 1, int(q * len(ordered)))] * 1e3 for q in (0.5, 0.9, 0.99)]
    return at[0], at[1], at[2]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=8.0)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--child', choices=['free', 'locked'], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        lags = measure(lock=args.child == 'locked', seconds=args.seconds)
        print(' '.join(f'{v:.6f}' for v in lags))
        return 0
    import os
    import subprocess
    rows: dict[str, list[tuple[float, float, float]]] = {'free': [], 'locked': []}
    for _ in range(args.repeats):
        for mode in ('free', 'locked'):   # alternating: the machine's drift hits both alike
            domain, claim = claim_ros_domain()
            try:
                env = apply_environment(dict(os.environ, ROS_DOMAIN_ID=str(domain)), private_environment('shm'))
                done = subprocess.run([sys.executable, __file__, '--child', mode, '--seconds', str(args.seconds)],
                                      env=env, capture_output=True, text=True, timeout=args.seconds + 60)
            finally:
                claim.close()
            if done.returncode != 0:
                print(done.stderr, file=sys.stderr)
                return 1
            rows[mode].append(percentiles([float(v) for v in done.stdout.split()]))
    print(f'Command: `python bench/poll_phase.py --seconds {args.seconds:g} --repeats {args.repeats}`; medians of '
          f'{args.repeats} runs; load average at the end {" ".join(Path("/proc/loadavg").read_text().split()[:3])}.\n')
    print('| poll | burst arrival → poll p50, ms | p90 | p99 |')
    print('|---|---|---|---|')
    for mode, label in (('free', 'free-running 5 ms grid'), ('locked', 'phase-locked (core.poll_phase)')):
        p50, p90, p99 = (statistics.median(r[i] for r in rows[mode]) for i in range(3))
        print(f'| {label} | {p50:.2f} | {p90:.2f} | {p99:.2f} |')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
