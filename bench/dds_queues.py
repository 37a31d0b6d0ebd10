#!/usr/bin/env python3
"""What a reader left unscheduled loses on the private domain, by Fast DDS profile (config/dds/private_shm.xml).

    source .install/env.sh && python bench/dds_queues.py [--stops-ms 400 1000 1500] [--reps 2] [--write-results]

A writer process publishes ``--streams`` sensor_msgs/Imu streams (best effort, nodes.common.SENSOR_QOS)
at 819.2 Hz, ``--count`` samples each, numbered in ``header.frame_id``, once both readers have matched.
Two reader processes (best effort, depth 4096, as the recorder's and the estimator's readers) count
what they got: one is stopped (SIGSTOP) for the stop's length every stop + 1 s while the writer
publishes, the other is never stopped. Each case runs on shared memory only, once with Fast DDS's
builtin queues (``FASTDDS_BUILTIN_TRANSPORTS=SHM`` alone: 512 descriptors a port, 512 KiB a segment)
and once with the private profile (``calib_rig.process.private_environment('shm')``). Per case: the %
of the samples sent that each reader lacks.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from calib_rig.process import (  # noqa: E402
    DDS_PROFILES_ENV,
    apply_environment,
    claim_ros_domain,
    private_environment,
    remove_shared_memory_ports,
)

RESULTS = REPO / 'bench' / 'RESULTS.md'
RATE_HZ = 819.2
READER_DEPTH = 4096
PROFILES = ('builtin', 'private')


def _writer(streams: int, count: int) -> None:
    import rclpy
    from sensor_msgs.msg import Imu

    from calib_rig.nodes.common import SENSOR_QOS
    rclpy.init()
    node = rclpy.create_node('dds_queues_writer')
    publishers = [node.create_publisher(Imu, f'stream_{k}', SENSOR_QOS) for k in range(streams)]
    while min(p.get_subscription_count() for p in publishers) < 2:
        time.sleep(0.05)
    time.sleep(0.5)
    print('publishing', flush=True)
    msg = Imu()
    start = time.monotonic()
    for i in range(count):
        msg.header.frame_id = str(i)
        for publisher in publishers:
            publisher.publish(msg)
        delay = start + (i + 1) / RATE_HZ - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    print('done', flush=True)
    time.sleep(3.0)   # the last samples still on their way to a reader just continued
    node.destroy_node()
    rclpy.shutdown()


def _reader(streams: int) -> None:
    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=READER_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.VOLATILE)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node('dds_queues_reader')
    received = [0] * streams
    for k in range(streams):
        node.create_subscription(Imu, f'stream_{k}', lambda _msg, k=k: received.__setitem__(k, received[k] + 1), qos)
    while not stop:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps(received), flush=True)
    node.destroy_node()
    rclpy.shutdown()


def run_case(*, profile: str, stop_ms: float, streams: int, count: int, domain: int) -> dict:
    overrides = private_environment('shm') if profile == 'private' else {**private_environment('shm'),
                                                                         DDS_PROFILES_ENV: None}
    env = apply_environment(dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1'), overrides)
    remove_shared_memory_ports(domain)   # a case's ports are made anew, with its own queues
    me = [sys.executable, __file__]
    readers = [subprocess.Popen([*me, '--role', 'reader', '--streams', str(streams)], env=env,
                                stdout=subprocess.PIPE, text=True) for _ in range(2)]
    writer = subprocess.Popen([*me, '--role', 'writer', '--streams', str(streams), '--count', str(count)], env=env,
                              stdout=subprocess.PIPE, text=True)
    stops = 0
    try:
        assert writer.stdout is not None
        assert writer.stdout.readline().strip() == 'publishing', 'the writer did not start'
        end = time.monotonic() + count / RATE_HZ
        while time.monotonic() + stop_ms / 1000 < end:
            time.sleep(1.0)
            os.kill(readers[0].pid, signal.SIGSTOP)
            try:
                time.sleep(stop_ms / 1000)
            finally:
                os.kill(readers[0].pid, signal.SIGCONT)
            stops += 1
        writer.wait(timeout=count / RATE_HZ + 60)
        counts = []
        for reader in readers:
            reader.send_signal(signal.SIGINT)
            out, _ = reader.communicate(timeout=30)
            counts.append(json.loads(out.strip().splitlines()[-1]))
    finally:
        for proc in (*readers, writer):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    sent = streams * count
    return {'profile': profile, 'stop_ms': stop_ms, 'stops': stops, 'sent': sent,
            'stopped_lacks_pct': round(100.0 * (sent - sum(counts[0])) / sent, 2),
            'other_lacks_pct': round(100.0 * (sent - sum(counts[1])) / sent, 2)}


def markdown(records: list[dict], *, command: str, streams: int, count: int) -> str:
    load = ' '.join(f'{x:.2f}' for x in os.getloadavg())
    heading = 'Private domain DDS queues: what a stopped reader loses'
    lines = [f'## {heading} (bench/dds_queues.py, {datetime.now():%Y-%m-%d %H:%M})', '',
             f'Reproduce: `{command}`. Load before: {load}. {streams} Imu streams at {RATE_HZ} Hz, '
             f'{count} samples each; one reader stopped (SIGSTOP) for the stop every stop + 1 s, the other never; '
             '% of the samples sent each lacks.', '',
             '| profile | stop ms | stops | stopped reader lacks % | other reader lacks % |', '|---|---|---|---|---|']
    for r in records:
        lines.append(f"| {r['profile']} | {r['stop_ms']:g} | {r['stops']} | {r['stopped_lacks_pct']} | "
                     f"{r['other_lacks_pct']} |")
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--role', choices=('writer', 'reader'), help=argparse.SUPPRESS)
    parser.add_argument('--streams', type=int, default=3)
    parser.add_argument('--count', type=int, default=16384, help='samples a stream (16384: 20 s)')
    parser.add_argument('--stops-ms', type=float, nargs='+', default=[400.0, 1000.0, 1500.0])
    parser.add_argument('--reps', type=int, default=1)
    parser.add_argument('--write-results', action='store_true', help=f'append the section to {RESULTS}')
    args = parser.parse_args(argv)
    if args.role == 'writer':
        _writer(args.streams, args.count)
        return 0
    if args.role == 'reader':
        _reader(args.streams)
        return 0
    domain, handle = claim_ros_domain()
    try:
        records = []
        for _ in range(args.reps):
            for stop_ms in args.stops_ms:
                for profile in PROFILES:
                    record = run_case(profile=profile, stop_ms=stop_ms, streams=args.streams, count=args.count,
                                      domain=domain)
                    print(record, flush=True)
                    records.append(record)
    finally:
        handle.close()
    command = 'python bench/dds_queues.py ' + ' '.join(argv if argv is not None else sys.argv[1:])
    section = markdown(records, command=command.strip(), streams=args.streams, count=args.count)
    print(section)
    if args.write_results:
        with RESULTS.open('a') as stream:
            stream.write('\n' + section)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
