"""What one message and one wakeup cost in rclpy over Fast DDS shared memory, on this machine.

    source .install/env.sh && python bench/dds_costs.py [--seconds 8] [--write-results]

The node graph's CPU at 819.2 Hz (bench/graph_rates.py) is mostly per-message and per-wakeup cost,
not computation. This measures the pieces in isolation, each in fresh processes on a domain of its
own, the cell's private transport (FASTDDS_BUILTIN_TRANSPORTS=SHM):

- *wakeup*: the CPU of an otherwise idle node that spins a SingleThreadedExecutor, with nothing
  else, with an executor timer at 50 / 100 Hz, or with a thread that sleeps to a 50 / 200 Hz grid
  instead (nodes.common.SteadyLoop's way), % of one core;
- *publish*: the CPU of ``Publisher.publish(bytes)`` of a serialized sensor_msgs/Imu, µs a message,
  in bursts of 4 every 4.9 ms (819.2 Hz, the simulator's tick) with 0, 1 and 3 subscriber processes;
- *take*: the subscribers' CPU per message of ``take_message(..., raw=True)`` read every 5 ms
  until empty (PolledInputs' way, the empty take included), µs a message; and their whole process's
  CPU (the middleware's listener thread included) as % of one core at 819.2 Hz.

Thread CPU (time.thread_time) for publish and take, process CPU (os.times) for the rest. --write-results
replaces the section '## rclpy / Fast DDS costs per message and per wakeup' in bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
RESULTS = REPO / 'bench' / 'RESULTS.md'
HEADING = '## rclpy / Fast DDS costs per message and per wakeup'
RATE_HZ = 819.2
BURST = 4                      # the simulator writes 4 IMU samples a tick at 819.2 Hz
READ_PERIOD_S = 0.005          # PolledInputs' period in the reference model and the estimator


def _process_cpu_s() -> float:
    t = os.times()
    return t.user + t.system


def _node(name: str):
    import rclpy
    from rclpy.node import Node
    rclpy.init()
    return Node(name)


def wakeup(mode: str, hz: float, seconds: float) -> dict:
    """One idle node's CPU: executor only, an executor timer at ``hz``, or a sleeping thread at ``hz``."""
    from rclpy.executors import SingleThreadedExecutor
    node = _node('wakeup')
    if mode == 'timer':
        node.create_timer(1.0 / hz, lambda: None)
    elif mode == 'thread':
        def grid() -> None:
            stop, next_s = threading.Event(), time.monotonic()
            while True:
                next_s += 1.0 / hz
                stop.wait(max(0.0, next_s - time.monotonic()))
        threading.Thread(target=grid, daemon=True).start()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    start, cpu = time.monotonic(), _process_cpu_s()
    while time.monotonic() - start < seconds:
        executor.spin_once(timeout_sec=0.2)
    return {'cpu_pct': 100.0 * (_process_cpu_s() - cpu) / (time.monotonic() - start)}


def _imu_qos():
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=4096, reliability=ReliabilityPolicy.BEST_EFFORT)


def subscriber(seconds: float) -> None:
    """Takes everything every READ_PERIOD_S until SIGINT; prints its take CPU and process CPU."""
    from sensor_msgs.msg import Imu
    node = _node('reader')
    sub = node.create_subscription(Imu, 'bench_imu', lambda _m: None, _imu_qos(), raw=True)
    taken, take_cpu_s = 0, 0.0
    stop: list[int] = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    first_s, cpu0 = None, 0.0
    while not stop:
        time.sleep(READ_PERIOD_S)
        t0 = time.thread_time()
        n = 0
        while sub.handle.take_message(Imu, True) is not None:
            n += 1
        if n and first_s is None:   # the stream began: from here on, the empty takes of the polls count too
            first_s, cpu0 = time.monotonic(), _process_cpu_s()
        if first_s is not None:
            take_cpu_s += time.thread_time() - t0
        taken += n
    span_s = time.monotonic() - (first_s or time.monotonic())
    print(json.dumps({'taken': taken, 'take_us': 1e6 * take_cpu_s / max(taken, 1),
                      'process_cpu_pct': 100.0 * (_process_cpu_s() - cpu0) / max(span_s, 1e-9)}), flush=True)


def publisher(readers: int, seconds: float) -> dict:
    """publish(bytes) of a serialized Imu at 819.2 Hz in bursts of 4, with ``readers`` subscriber processes."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu
    procs = [subprocess.Popen([sys.executable, __file__, '--role', 'subscriber', '--seconds', str(seconds)],
                              stdout=subprocess.PIPE, env=os.environ.copy()) for _ in range(readers)]
    try:
        node = _node('writer')
        pub = node.create_publisher(Imu, 'bench_imu', _imu_qos())
        msg = Imu()
        msg.header.frame_id = 'imu_link'
        raw = serialize_message(msg)
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < readers and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)
        n = int(seconds * RATE_HZ) // BURST * BURST
        tick_s = BURST / RATE_HZ
        cpu_s, next_s = 0.0, time.monotonic()
        for _ in range(0, n, BURST):
            t0 = time.thread_time()
            for _k in range(BURST):
                pub.publish(raw)
            cpu_s += time.thread_time() - t0
            next_s += tick_s
            time.sleep(max(0.0, next_s - time.monotonic()))
        time.sleep(0.5)
        reports = []
        for proc in procs:
            proc.send_signal(signal.SIGINT)
        for proc in procs:
            out, _ = proc.communicate(timeout=30)
            reports.append(json.loads(out.decode().strip().splitlines()[-1]))
        return {'publish_us': 1e6 * cpu_s / n, 'published': n, 'readers': reports}
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def _child(args: list[str], domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), FASTDDS_BUILTIN_TRANSPORTS='SHM')
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, env=env, timeout=300, check=True)
    return json.loads(out.stdout.decode().strip().splitlines()[-1])


def measure(seconds: float, repeats: int) -> str:
    sys.path.insert(0, str(REPO))
    from calib_rig.process import claim_ros_domain
    domain, handle = claim_ros_domain()
    try:
        wake_rows = []
        for mode, hz in (('none', 0.0), ('timer', 50.0), ('timer', 100.0), ('thread', 50.0), ('thread', 200.0)):
            runs = [_child(['--role', 'wakeup', '--mode', mode, '--hz', str(hz), '--seconds', str(seconds)], domain)
                    for _ in range(repeats)]
            wake_rows.append((mode, hz, statistics.median(r['cpu_pct'] for r in runs)))
        pub_rows = []
        for readers in (0, 1, 3):
            runs = [_child(['--role', 'publisher', '--readers', str(readers), '--seconds', str(seconds)], domain)
                    for _ in range(repeats)]
            takes = [r['take_us'] for run in runs for r in run['readers']]
            procs = [r['process_cpu_pct'] for run in runs for r in run['readers']]
            lost = sum(run['published'] - r['taken'] for run in runs for r in run['readers'])
            pub_rows.append((readers, statistics.median(r['publish_us'] for r in runs),
                             statistics.median(takes) if takes else None, statistics.median(procs) if procs else None,
                             lost))
    finally:
        handle.close()
    load = os.getloadavg()
    lines = [HEADING, '',
             f'Command: `python bench/dds_costs.py --seconds {seconds:g} --repeats {repeats}` '
             f'({time.strftime("%Y-%m-%d")}; 2 CPUs; load average {load[0]:.1f} at the end). Medians of {repeats} '
             'runs, fresh processes each, Fast DDS shared memory only (the private domain\'s transport).', '',
             '| idle node spinning a SingleThreadedExecutor, plus | CPU, % of one core |', '|---|---|']
    names = {'none': 'nothing', 'timer': 'an executor timer at {:g} Hz',
             'thread': 'a thread sleeping to a {:g} Hz grid'}
    lines += [f'| {names[mode].format(hz)} | {pct:.1f} |' for mode, hz, pct in wake_rows]
    lines += ['', f'| subscriber processes | publish(bytes), µs CPU a message | take, µs CPU a message '
              f'(read every {READ_PERIOD_S * 1e3:g} ms until empty) | a subscriber process at {RATE_HZ} Hz, '
              '% of one core | messages not taken |', '|---|---|---|---|---|']
    for readers, pub_us, take_us, proc_pct, lost in pub_rows:
        lines.append(f'| {readers} | {pub_us:.0f} | {"–" if take_us is None else f"{take_us:.0f}"} | '
                     f'{"–" if proc_pct is None else f"{proc_pct:.1f}"} | {lost if readers else "–"} |')
    cpu = {(mode, hz): pct for mode, hz, pct in wake_rows}
    publish = {readers: pub_us for readers, pub_us, *_ in pub_rows}
    takes = [take_us for _, _, take_us, _, _ in pub_rows if take_us is not None]
    timer_ms = 10.0 * (cpu[('timer', 100.0)] - cpu[('none', 0.0)]) / 100.0
    thread_us = 1e4 * (cpu[('thread', 200.0)] - cpu[('none', 0.0)]) / 200.0
    lines += ['', f'What it says: a message costs its writer {publish[0]:.0f} µs with no reader and '
              f'{(publish[3] - publish[0]) / 3:.0f} µs more per matched reader, and each reader '
              f'{min(takes):.0f}-{max(takes):.0f} µs to take it, besides the middleware\'s listener thread: at '
              f'{RATE_HZ:g} Hz one reader of one stream costs its process ~{min(p for *_, p, _ in pub_rows if p):.0f} '
              f'% of a core. An executor timer costs {timer_ms:.2f} ms of CPU a wakeup (rclpy rebuilds its wait set '
              f'in Python), a thread sleeping to a grid {thread_us:.0f} µs. Hence the polls on threads '
              '(nodes.common.SteadyLoop) and readers only where they are needed (the gateway\'s on-demand streams, '
              'newest-only reads).', '']
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=8.0, help='each measurement this long')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--write-results', action='store_true', help=f'write the section into {RESULTS}')
    parser.add_argument('--role', choices=('wakeup', 'publisher', 'subscriber'), help=argparse.SUPPRESS)
    parser.add_argument('--mode', default='none', help=argparse.SUPPRESS)
    parser.add_argument('--hz', type=float, default=0.0, help=argparse.SUPPRESS)
    parser.add_argument('--readers', type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == 'wakeup':
        print(json.dumps(wakeup(args.mode, args.hz, args.seconds)))
        return 0
    if args.role == 'publisher':
        print(json.dumps(publisher(args.readers, args.seconds)))
        return 0
    if args.role == 'subscriber':
        subscriber(args.seconds)
        return 0
    section = measure(args.seconds, args.repeats)
    print(section)
    if args.write_results:
        sys.path.insert(0, str(HERE))
        from graph_rates import write_results
        write_results(section, RESULTS)
        print(f'written to {RESULTS}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
