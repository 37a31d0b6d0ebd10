#!/usr/bin/env python3
"""Benchmark of the whole node graph at IMU rates of 100, 400 and 819.2 Hz (issue 4, item 6).

    source .install/env.sh
    python bench/graph_rates.py                       # 3 rates x 3 repetitions, short plan, ~10 min
    python bench/graph_rates.py --rates 819.2 --reps 1 --half-window-s 0.02 0.01 0.005
    python bench/graph_rates.py --write-results       # also append the section to bench/RESULTS.md

Each run is the operator's cell runner (``python -m calib_rig.cell``) on the
short plan, under a ROS_DOMAIN_ID of its own (an flock claim in the same folder the
test suite uses, so a concurrent pytest never shares it) and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, with a copy of config/cell.yaml in which
``estimator.error_state_every_n`` as ``--error-state-every-n`` gives it (default 1: an
ErrorState for every batch the estimator takes, so each batch's latency is seen; the cell
ships 10) and ``reference_model.half_window_s`` as given. The CPU figures say the host's
steal beside them (/proc/stat): a shared VM whose cores wait for the host runs everything late.

Beside it runs a probe (this file with ``--probe``, a process of its own) that
subscribes to ``calibration/error_state``, ``motor/state`` and ``/diagnostics``:

- latency: per ErrorState, the rmw receive time (message info) minus header.stamp,
  which is the IMU sample's stamp; the rmw source time (when the estimator
  published) splits it into pipeline and transport;
- CPU: utime+stime of every pid in the run's pids.yaml (plus the cell runner and
  the probe) from /proc/<pid>/stat at the first RUNNING motor state and at DONE;
- the last diagnostics of every node (the IMU driver's counter statistics, the
  reference model's skip counts).

After the run: message counts per topic and the IMU stamps from the bag
(calib_rig.bag.reader), the estimator's pair counts from calibration.yaml.
Everything the script starts is ended by its pid, also on failure or Ctrl-C.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import signal
import statistics
import struct
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import yaml

from calib_rig.bag.evidence import pairs_made  # noqa: E402
from calib_rig.process import apply_environment, claim_ros_domain, private_environment  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PYTHON = sys.executable
DEFAULT_PLAN = REPO / 'config' / 'plans' / 'short.yaml'
DEFAULT_PARAMS = REPO / 'config' / 'cell.yaml'
NAMESPACE = '/bench'
CLK_TCK = os.sysconf('SC_CLK_TCK')
STATE_RUNNING, STATE_DONE = 1, 3
# A run that ended with a result counts, whatever the verdict: the graph is measured, not the sensor (the
# default truth sits near a limit, so an honest run may say INCONCLUSIVE). Aborted or failed runs do not.
RESULT_OUTCOMES = (0, 10, 11, 12)    # calib_rig.cell.outcomes.Outcome: PASS, FAIL, INCONCLUSIVE, NOT_OBSERVABLE


# ---------------------------------------------------------------------------------------- /proc
def cpu_seconds(pid: int) -> float | None:
    """utime + stime of a process (all its threads), s; None when it is gone."""
    try:
        text = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return None
    fields = text[text.rindex(')') + 2:].split()  # after "pid (comm) ": field 3 (state) is index 0
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def machine_busy_s() -> tuple[float, float]:
    """CPU seconds the whole machine spent busy (all cores; /proc/stat minus idle and iowait), and of
    those the steal: time this virtual machine's cores were runnable but the host ran something else."""
    values = [int(v) for v in Path('/proc/stat').read_text().splitlines()[0].split()[1:]]
    return (sum(values[:8]) - values[3] - values[4]) / CLK_TCK, values[7] / CLK_TCK


def cpu_snapshot(pids: dict[str, int]) -> dict:
    busy_s, steal_s = machine_busy_s()
    return {'wall_s': time.monotonic(), 'cpu_s': {name: cpu_seconds(pid) for name, pid in pids.items()},
            'machine_busy_s': busy_s, 'machine_steal_s': steal_s}


def error_state_header(data: bytes) -> tuple[int, int]:
    """(header.stamp in ns, samples_used) straight from ErrorState's CDR bytes (little-endian).

    Deserializing all 180 float64 of an ErrorState in Python costs the probe more CPU than
    the two fields it needs; the layout: 4-byte encapsulation, int32 sec, uint32 nanosec,
    frame_id (uint32 length with its NUL, bytes), then 8-aligned float64[12+12+144+3+9]
    and uint64 samples_used. test-checked below against rclpy's serializer (see _self_check).
    """
    sec, nanosec, length = struct.unpack_from('<iII', data, 4)
    offset = (12 + length + 7) // 8 * 8 + 180 * 8
    (samples_used,) = struct.unpack_from('<Q', data, 4 + offset)
    return sec * 1_000_000_000 + nanosec, samples_used


def _self_check() -> None:
    from rclpy.serialization import serialize_message

    from calib_rig_msgs.msg import ErrorState

    for frame_id in ('', 'imu_link', 'abcdefgh1'):
        msg = ErrorState()
        msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 1_797_184_175, 123_456_789, frame_id
        msg.samples_used = 987_654_321
        assert error_state_header(serialize_message(msg)) == (1_797_184_175_123_456_789, 987_654_321), frame_id


def machine_facts() -> dict:
    load = Path('/proc/loadavg').read_text().split()[:3]
    model = next((line.split(':', 1)[1].strip() for line in Path('/proc/cpuinfo').read_text().splitlines()
                  if line.startswith('model name')), platform.processor())
    return {'nproc': os.cpu_count(), 'loadavg': ' '.join(load), 'cpu': model, 'kernel': platform.release(),
            'python': platform.python_version()}


# ---------------------------------------------------------------------------------------- probe
def probe_main(args) -> int:
    """The separate subscriber process: ErrorState latency, CPU snapshots, last diagnostics."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from calib_rig_msgs.msg import ErrorState, MotorState

    stop = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.append(1))
    run_dir, out = Path(args.run_dir), Path(args.probe_out)
    pid_file = Path(args.cell_pid_file)
    rclpy.init(args=None, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node('bench_probe', namespace=args.namespace)
    # Deep, reliable: the probe must not be where ErrorStates are lost (it counts the gaps it sees).
    reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    es = {'stamp_ns': [], 'received_ns': [], 'source_ns': [], 'callback_ns': [], 'samples_used': []}
    diagnostics: dict[str, dict] = {}
    state = {'running_at': None, 'done_at': None, 'transitions': [], 'last': None,
             'cpu_start': None, 'cpu_end': None, 'diag_at_done': None}

    def pids() -> dict[str, int]:
        found = {}
        for _ in range(40):
            if (run_dir / 'pids.yaml').is_file():
                found = {k: int(v) for k, v in (yaml.safe_load((run_dir / 'pids.yaml').read_text()) or {}).items()}
                break
            time.sleep(0.05)
        if pid_file.is_file():
            found['cell_runner'] = int(pid_file.read_text())
        found['probe'] = os.getpid()
        return found

    def on_error_state(data, info):
        now = time.time_ns()
        stamp, used = error_state_header(data)
        es['stamp_ns'].append(stamp)
        es['received_ns'].append(int(info['received_timestamp']))
        es['source_ns'].append(int(info['source_timestamp']))
        es['callback_ns'].append(now)
        es['samples_used'].append(used)

    def on_motor(msg):
        key = (int(msg.state), int(msg.leg_index))
        if key != state['last']:
            state['last'] = key
            state['transitions'].append({'state': key[0], 'leg': key[1], 'wall_ns': time.time_ns(),
                                         'stamp_ns': msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec})
        if msg.state == STATE_RUNNING and state['cpu_start'] is None:
            state['pids'] = pids()
            state['cpu_start'] = cpu_snapshot(state['pids'])
        if msg.state == STATE_DONE and state['cpu_end'] is None and state['cpu_start'] is not None:
            state['cpu_end'] = cpu_snapshot(state['pids'])
            state['diag_at_done'] = json.loads(json.dumps(diagnostics))

    def on_diagnostics(msg):
        for status in msg.status:
            diagnostics[status.name] = {'message': status.message,
                                        'values': {kv.key: kv.value for kv in status.values}}

    _self_check()
    node.create_subscription(ErrorState, 'calibration/error_state', on_error_state, reliable, raw=True)
    node.create_subscription(MotorState, 'motor/state', on_motor, reliable)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, reliable)
    ready = out.with_suffix('.ready')
    ready.write_text('ok')
    # Not the EventsExecutor of the nodes: in rclpy 7.1.6 it cannot hand a callback the message
    # info, and the rmw's receive and source stamps are what the probe is for.
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop:
            executor.spin_once(timeout_sec=0.05)
    finally:
        result = {'error_state': es, 'diagnostics': diagnostics, **{k: v for k, v in state.items() if k != 'last'}}
        tmp = out.with_suffix('.tmp')
        tmp.write_text(json.dumps(result))
        os.replace(tmp, out)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# ---------------------------------------------------------------------------------------- processes
def claim_domain():
    """The test suite's domain claim (calib_rig.process.claim_ros_domain), spread by pid."""
    return claim_ros_domain(seed=os.getpid() * 7)


def _ours(pid: int, domain: int) -> bool:
    """True if pid is alive and runs in our ROS domain (guards against a recycled pid)."""
    try:
        environ = Path(f'/proc/{pid}/environ').read_bytes().split(b'\0')
    except OSError:
        return False
    return f'ROS_DOMAIN_ID={domain}'.encode() in environ


def end_pid(pid: int, domain: int, grace_s: float = 5.0) -> None:
    """SIGINT, then SIGTERM, then SIGKILL to this pid's process group (each child leads its own)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if not _ours(pid, domain):
            return
        try:
            os.killpg(pid, sig)
        except (ProcessLookupError, PermissionError):
            try:
                os.kill(pid, sig)
            except (ProcessLookupError, PermissionError):
                return
        deadline = time.monotonic() + grace_s
        while time.monotonic() < deadline and _ours(pid, domain):
            try:
                os.waitpid(pid, os.WNOHANG)  # reap our own children so they leave /proc
            except ChildProcessError:
                pass
            time.sleep(0.05)


def params_copy(base: Path, dest: Path, *, half_window_s: float, error_state_every_n: int) -> Path:
    params = yaml.safe_load(base.read_text())
    params['/**/estimator']['ros__parameters']['error_state_every_n'] = int(error_state_every_n)
    params['/**/reference_model']['ros__parameters']['half_window_s'] = float(half_window_s)
    dest.write_text(f'# bench/graph_rates.py: config/cell.yaml with an ErrorState every {error_state_every_n} updates\n'
                    + yaml.safe_dump(params, sort_keys=False))
    return dest


def run_once(*, rate_hz: float, half_window_s: float, rep: int, out_dir: Path, plan: Path, base_params: Path,
             seed: int, timeout_s: float, error_state_every_n: int = 1) -> dict:
    tag = f'{rate_hz:g}Hz_hw{half_window_s * 1e3:g}ms_r{rep}'
    run_dir = out_dir / tag
    probe_out = out_dir / f'{tag}.probe.json'
    cell_pid_file = out_dir / f'{tag}.cell.pid'
    params = params_copy(base_params, out_dir / f'{tag}.params.yaml', half_window_s=half_window_s,
                         error_state_every_n=error_state_every_n)
    domain, lock = claim_domain()
    factory_domain, factory_lock = claim_domain()   # the gateway's side: a domain of the run's own too
    # The probe measures inside the cell: it joins the cell's private domain (this run's claim) as a local
    # process, with the environment every cell node gets (shared memory; calib_rig.nodes.gateway).
    env = apply_environment(dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1', MPLBACKEND='Agg'),
                            private_environment('shm'))
    started: list[int] = []
    t0 = time.monotonic()
    record = {'tag': tag, 'rate_hz': rate_hz, 'half_window_s': half_window_s, 'rep': rep, 'domain': domain,
              'error_state_every_n': error_state_every_n,
              'run_dir': str(run_dir), 'load_before': Path('/proc/loadavg').read_text().split()[0]}
    try:
        with open(out_dir / f'{tag}.probe.log', 'wb') as log:
            probe = subprocess.Popen([PYTHON, str(Path(__file__).resolve()), '--probe', '--run-dir', str(run_dir),
                                      '--probe-out', str(probe_out), '--cell-pid-file', str(cell_pid_file),
                                      '--namespace', NAMESPACE], env=env, stdout=log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        started.append(probe.pid)
        deadline = time.monotonic() + 30
        while not probe_out.with_suffix('.ready').exists():
            if probe.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f'probe did not start; see {out_dir / (tag + ".probe.log")}')
            time.sleep(0.05)
        argv = [PYTHON, '-m', 'calib_rig.cell', '--plan', str(plan), '--out', str(run_dir), '--quiet',
                '--imu-rate-hz', f'{rate_hz:g}', '--params', str(params), '--seed', str(seed),
                '--namespace', NAMESPACE, '--private-domain', str(domain),
                '--factory-domain', str(factory_domain)]
        record['command'] = ' '.join(argv)
        with open(out_dir / f'{tag}.cell.log', 'wb') as log:
            cell = subprocess.Popen(argv, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
        started.append(cell.pid)
        cell_pid_file.write_text(str(cell.pid))
        try:
            record['cell_exit'] = cell.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            record['cell_exit'] = None
        record['wall_s'] = time.monotonic() - t0
    finally:
        # The cell runner ends its own children on SIGINT; anything left in pids.yaml is ended here.
        for pid in reversed(started):
            end_pid(pid, domain)
        pid_yaml = run_dir / 'pids.yaml'
        if pid_yaml.is_file():
            for pid in (yaml.safe_load(pid_yaml.read_text()) or {}).values():
                end_pid(int(pid), domain)
        lock.close()
        factory_lock.close()
    record['cell_log_tail'] = (out_dir / f'{tag}.cell.log').read_text(errors='replace').strip().splitlines()[-3:]
    record.update(analyse(run_dir, probe_out, rate_hz=rate_hz, half_window_s=half_window_s))
    (out_dir / f'{tag}.json').write_text(json.dumps(record, indent=1))
    return record


# ---------------------------------------------------------------------------------------- analysis
def _pct(values, q):
    if not values:
        return math.nan
    values = sorted(values)
    pos = (len(values) - 1) * q / 100.0
    lo, hi = math.floor(pos), math.ceil(pos)
    return values[lo] + (values[hi] - values[lo]) * (pos - lo)


def _latency(ms: list[float]) -> dict:
    return {'n': len(ms), 'p50_ms': _pct(ms, 50), 'p99_ms': _pct(ms, 99), 'max_ms': max(ms) if ms else math.nan}


def _num(text, default=0):
    try:
        return int(text)
    except (TypeError, ValueError):
        try:
            return float(text)
        except (TypeError, ValueError):
            return default


def analyse(run_dir: Path, probe_out: Path, *, rate_hz: float, half_window_s: float) -> dict:
    from calib_rig.bag.reader import BagReader

    out: dict = {}
    period_ns = 1e9 / rate_hz
    probe = json.loads(probe_out.read_text()) if probe_out.is_file() else {}
    calib_file = run_dir / 'calibration.yaml'
    calib = yaml.safe_load(calib_file.read_text()) if calib_file.is_file() else {}
    est = calib.get('estimator', {})
    # -------------------------------------------------------------- the bag
    bag_counts, imu_stamps, motor, recv = {}, [], [], {}
    try:
        with BagReader(run_dir / 'bag') as bag:
            bag_counts = {name.rsplit(NAMESPACE + '/', 1)[-1]: info.count for name, info in bag.topics.items()}
            for m in bag.messages(['imu/data_raw', 'motor/state']):
                stamp = m.msg.header.stamp.sec * 1_000_000_000 + m.msg.header.stamp.nanosec
                if m.topic.endswith('imu/data_raw'):
                    imu_stamps.append(stamp)
                else:
                    motor.append((stamp, int(m.msg.state)))
            for topic in ('imu/data_raw', 'imu/reference', 'table/state', 'calibration/error_state'):
                recv[topic] = [(m.timestamp_ns - (m.msg.header.stamp.sec * 1_000_000_000 + m.msg.header.stamp.nanosec))
                               * 1e-6 for m in bag.messages([topic])]
    except Exception as exc:  # noqa: BLE001 - a run without a readable bag is reported, not fatal
        out['bag_error'] = f'{type(exc).__name__}: {exc}'
    out['bag_counts'] = bag_counts
    # IMU counter steps from the stamps: stamp = offset + k/f_s, each step k' - k = round(Δstamp · f_s).
    # Step by step, not from the first stamp: the driver's offset may slew by up to 200 ppm
    # (devices.framing.SampleClock), which over a leg is a few samples at 819.2 Hz, and counting the
    # leg's samples from the first stamp then found up to 2 more in the bag than it had produced.
    gaps = {'imu_in_bag': len(imu_stamps)}
    if imu_stamps:
        steps = [max(round((b - a) / period_ns), 0) for a, b in zip(imu_stamps, imu_stamps[1:])]
        k = [0]
        for step in steps:
            k.append(k[-1] + step)
        gaps.update(imu_counter_range=k[-1] + 1, imu_missing_in_bag=sum(s - 1 for s in steps if s > 1),
                    imu_gap_events=sum(1 for s in steps if s > 1), imu_largest_gap=max([s - 1 for s in steps] + [0]),
                    imu_not_increasing=sum(1 for s in steps if s < 1))
        # The leg phase: stamps inside RUNNING intervals of the motor state (what gets a reference).
        # The probe's transitions, when it has them: it listens from before the motor node starts,
        # while the recorder, which discovers topics once a second, can miss the first motor states.
        transitions = [(t['stamp_ns'], t['state']) for t in probe.get('transitions', [])] or motor
        gaps['bag_first_motor_state_late_s'] = ((min(motor)[0] - min(transitions)[0]) * 1e-9
                                                if motor and transitions else None)
        intervals, start = [], None
        for stamp, st in sorted(transitions):
            if st == STATE_RUNNING and start is None:
                start = stamp
            elif st != STATE_RUNNING and start is not None:
                intervals.append((start, stamp))
                start = None
        produced = in_bag = 0
        for a, b in intervals:
            inside = [i for i, stamp in enumerate(imu_stamps) if a <= stamp <= b]
            in_bag += len(inside)
            if inside:
                first, last = inside[0], inside[-1]
                # The counters of the leg's first and last sample in the bag, and the samples the
                # bag misses before the first and after the last (stamp distance to the interval's ends).
                produced += (k[last] - k[first] + 1 + max(0, math.floor((imu_stamps[first] - a) / period_ns))
                             + max(0, math.floor((b - imu_stamps[last]) / period_ns)))
            else:
                produced += max(0, math.floor((b - a) / period_ns))
        gaps.update(legs_imu_produced=produced, legs_imu_in_bag=in_bag, legs_s=sum(b - a for a, b in intervals) * 1e-9)
    out['imu'] = gaps
    # -------------------------------------------------------------- diagnostics (last seen by the probe)
    diag = probe.get('diagnostics', {})

    def values(node):
        return next((d['values'] for name, d in diag.items() if name.endswith('/' + node)), {})

    drv, ref = values('imu_driver'), values('reference_model')
    out['driver'] = {k: _num(drv.get(k)) for k in ('published', 'samples', 'lost_frames', 'duplicate_frames',
                                                   'bad_checksum', 'truncated', 'bytes_discarded')}
    out['reference_model'] = {k: _num(ref.get(k)) for k in ('published', 'skipped_not_running', 'skipped_encoder_gap',
                                                            'skipped_waited_too_long', 'pending')}
    rejected = est.get('rejected', {})
    # Pairs made: those in the result and those it left out at the legs' ends (leg_end_guard_s).
    pairs = pairs_made(est) or 0
    refs = out['reference_model']['published'] or bag_counts.get('imu/reference', 0)
    out['estimator'] = {'n_pairs': pairs, 'n_samples_used': est.get('n_samples_used', 0),
                        'n_saturated': est.get('n_saturated', 0), **rejected,
                        # a reference whose IMU sample never reached the estimator
                        'lost_imu_at_estimator': rejected.get('unpaired_reference', 0),
                        # a reference published but neither paired nor unpaired there: it never reached the estimator
                        'lost_reference_at_estimator': max(0, refs - pairs - rejected.get('unpaired_reference', 0))}
    legs = gaps.get('legs_imu_produced', 0)
    # The reference model's "not running" count covers the whole run; outside the legs the bag has
    # imu_in_bag - legs_imu_in_bag samples: what is beyond that it judged "not running" inside a leg
    # (the leg's RUNNING motor state reached it after the sample's encoder window).
    outside_legs = gaps.get('imu_in_bag', 0) - gaps.get('legs_imu_in_bag', 0)
    # (An estimate: the bag can start recording a second after the reference model subscribed, so
    # it is clamped to what the legs are short of after the references and the no-coverage skips.)
    not_running_in_legs = max(0, min(out['reference_model']['skipped_not_running'] - outside_legs,
                                     legs - refs - out['reference_model']['skipped_encoder_gap']
                                     - out['reference_model']['skipped_waited_too_long']))
    ref_model_got = (refs + out['reference_model']['skipped_encoder_gap']
                     + out['reference_model']['skipped_waited_too_long'] + not_running_in_legs)
    out['loss'] = {
        'legs_produced': legs,
        'driver_lost_frames': out['driver']['lost_frames'],     # sim -> driver (pty overrun), whole run
        'bag_missing_whole_run': gaps.get('imu_missing_in_bag', 0),   # sim -> driver -> recorder, whole run
        'bag_missing_legs': legs - gaps.get('legs_imu_in_bag', 0),
        'ref_model_missing_legs': max(0, legs - ref_model_got),  # never reached the reference model
        'ref_model_no_coverage': out['reference_model']['skipped_encoder_gap']
                                 + out['reference_model']['skipped_waited_too_long'],
        'ref_model_not_running_in_legs': not_running_in_legs,
        'ref_model_not_running_outside_legs': min(outside_legs, out['reference_model']['skipped_not_running']),
        'estimator_lost_imu': out['estimator']['lost_imu_at_estimator'],
        'estimator_lost_reference': out['estimator']['lost_reference_at_estimator'],
        'pairs_short_of_legs': legs - pairs,
    }
    # -------------------------------------------------------------- latency
    es = probe.get('error_state', {})
    rx = [(r - s) * 1e-6 for r, s in zip(es.get('received_ns', []), es.get('stamp_ns', []))]
    pub = [(r - s) * 1e-6 for r, s in zip(es.get('source_ns', []), es.get('stamp_ns', []))]
    cb = [(r - s) * 1e-6 for r, s in zip(es.get('callback_ns', []), es.get('stamp_ns', []))]
    used = es.get('samples_used', [])
    # The floor: the wait for the encoder window after the stamp that the reference model needs by design.
    from calib_rig.core.cell_config import load_cell_config
    from calib_rig.core.reference import window_complete_lead_s
    sampling, _ = load_cell_config(run_dir / 'cell_config.yaml').require_devices()
    hw_ms = window_complete_lead_s(half_window_s=half_window_s,
                                   sample_period_s=sampling.encoder_sample_period_s) * 1e3
    out['latency'] = {'receive': _latency(rx), 'publish': _latency(pub), 'probe_callback': _latency(cb),
                      'receive_minus_floor': _latency([v - hw_ms for v in rx]),
                      'floor_ms': hw_ms,
                      'error_states_missed_by_probe': (used[-1] - used[0] + 1 - len(used)) if used else 0,
                      'bag': {topic: _latency(v) for topic, v in recv.items()}}
    # -------------------------------------------------------------- CPU
    start, end = probe.get('cpu_start'), probe.get('cpu_end')
    cpu = {}
    if start and end:
        wall = end['wall_s'] - start['wall_s']
        for name, c0 in start['cpu_s'].items():
            c1 = end['cpu_s'].get(name)
            cpu[name] = None if c0 is None or c1 is None else 100.0 * (c1 - c0) / wall
        cpu['_wall_s'] = wall
        # Everything else on the machine meanwhile (other sessions, tests, kernel threads): busy CPU minus
        # ours minus the steal (the host's: a shared VM's cores wait for it; runs before it was measured: 0).
        machine = 100.0 * (end['machine_busy_s'] - start['machine_busy_s']) / wall
        steal = 100.0 * (end.get('machine_steal_s', 0.0) - start.get('machine_steal_s', 0.0)) / wall
        cpu['_machine'] = machine
        cpu['_steal'] = steal
        cpu['_others'] = machine - steal - sum(v for k, v in cpu.items() if not k.startswith('_') and v)
    out['cpu_pct'] = cpu
    # -------------------------------------------------------------- calibration (for the half-window trade-off)
    params = calib.get('parameters', {})
    truth = (calib.get('simulation') or {}).get('truth', {})
    out['calibration'] = {'verdict': calib.get('verdict'), 'sigma': {n: p.get('sigma') for n, p in params.items()},
                          'error': {n: (p.get('value') - truth[n]) if p.get('value') is not None and n in truth
                                    else None for n, p in params.items()}}
    return out


# ---------------------------------------------------------------------------------------- reference noise
def reference_noise(half_windows_s: list[float], *, rate_hz: float = 819.2, seed: int = 1) -> dict:
    """RMS error of the reference acceleration against the simulator's truth, per half window.

    Offline, no ROS: the simulated rig runs a ramp 0 → 7 → 0 rad/s at 1 rad/s² (the short plan's
    legs), its 19-bit encoder frames go through core.reference.EncoderHistory as the reference
    model feeds them, and at each IMU instant a = T(αr, ω²r, g) is compared with the rig's
    true specific force. Samples within w of a ramp corner are included: they are real.
    """
    import numpy as np

    from calib_rig.core.kinematics import ENCODER_COUNTS_PER_REV
    from calib_rig.core.parameters import load_truth
    from calib_rig.core.reference import (
        EncoderHistory,
        NoCoverage,
        NotReady,
        reference_accel_sensor_mps2,
        unwrap_counts,
    )
    from calib_rig.sim.config import load_rig_config
    from calib_rig.sim.rig import SimulatedRig

    config = load_rig_config(REPO / 'config' / 'rig' / 'sim_rig.yaml')
    config = dataclasses.replace(config, imu=dataclasses.replace(config.imu, sample_rate_hz=rate_hz))
    truth = load_truth(REPO / 'config' / 'truth' / 'default.yaml')
    rig = SimulatedRig(config=config, truth=truth, seed=seed)
    schedule = _ramp_schedule()
    output, _ = rig.run(schedule, until_time_s=17.0)
    period = config.encoder.sample_period_s
    enc_t = np.array([f.sample_counter for f in output.encoder_frames]) * period
    counts, unwrapped = None, []
    for frame in output.encoder_frames:
        counts = unwrap_counts(counts, frame.position_counts, counts_per_rev=ENCODER_COUNTS_PER_REV)
        unwrapped.append(counts * 2 * math.pi / ENCODER_COUNTS_PER_REV)
    imu_t = output.imu_motion.time_s
    true_a = output.imu_specific_force_sensor_mps2
    transform = rig.transform
    result = {}
    for w in half_windows_s:
        hist = EncoderHistory(half_window_s=w, sample_period_s=period, history_s=20.0)
        for t, a in zip(enc_t, unwrapped):
            hist.append(float(t), a)
        err, err_alpha, err_omega = [], [], []
        for t, a_true, alpha, omega in zip(imu_t, true_a, output.imu_motion.alpha_rad_s2,
                                           output.imu_motion.omega_rad_s):
            if not 1.0 < t < 16.0:
                continue
            try:
                motion = hist.motion_at(float(t))
            except (NotReady, NoCoverage):
                continue
            ref = reference_accel_sensor_mps2(motion, transform=transform, radius_m=config.geometry.radius_m)
            err.append(ref - a_true)
            err_alpha.append(motion.alpha_rad_s2 - alpha)
            err_omega.append(motion.omega_rad_s - omega)
        e = np.array(err)
        result[w] = {'rms_accel_error_mps2': float(np.sqrt(np.mean(np.sum(e ** 2, axis=1)) / 3)),
                     'rms_alpha_error_rad_s2': float(np.sqrt(np.mean(np.square(err_alpha)))),
                     'rms_omega_error_rad_s': float(np.sqrt(np.mean(np.square(err_omega)))),
                     'n': len(e)}
    result['imu_noise_sigma_mps2'] = float(rig.imu_noise_sigma_mps2)
    return result


def _ramp_schedule():
    from calib_rig.devices.motor_protocol import MotorCommand, MotorCommandKind as K

    # Hold 2 s, ramp to 7 rad/s at 1 rad/s², back to 0, hold: the short plan's first leg.
    return [(0.0, MotorCommand(kind=K.ENABLE, sequence=1)),
            (0.0, MotorCommand(kind=K.SET_RAMP, sequence=2, value=1.0)),
            (2.0, MotorCommand(kind=K.SET_SPEED, sequence=3, value=7.0)),
            (9.0, MotorCommand(kind=K.SET_SPEED, sequence=4, value=0.0))]


# ---------------------------------------------------------------------------------------- report
def _median(values):
    values = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return statistics.median(values) if values else math.nan


def summarise(records: list[dict]) -> list[dict]:
    rows = []
    keys = sorted({(r['rate_hz'], r['half_window_s']) for r in records})
    for rate, hw in keys:
        group = [r for r in records if r['rate_hz'] == rate and r['half_window_s'] == hw]
        ok = [r for r in group if r.get('cell_exit') in RESULT_OUTCOMES]
        row = {'rate_hz': rate, 'half_window_ms': hw * 1e3, 'runs': len(group), 'completed': len(ok)}
        for name in ('legs_produced', 'driver_lost_frames', 'bag_missing_whole_run', 'bag_missing_legs',
                     'ref_model_missing_legs', 'ref_model_no_coverage', 'ref_model_not_running_in_legs',
                     'ref_model_not_running_outside_legs', 'estimator_lost_imu',
                     'estimator_lost_reference', 'pairs_short_of_legs'):
            row[name] = [r['loss'][name] for r in group]
        row['n_pairs'] = [r['estimator']['n_pairs'] for r in group]
        row['unpaired_measured'] = [r['estimator'].get('unpaired_measured') for r in group]
        row['not_running'] = [r['reference_model']['skipped_not_running'] for r in group]
        for part in ('receive', 'publish', 'receive_minus_floor'):
            for q in ('p50_ms', 'p99_ms', 'max_ms'):
                row[f'{part}_{q}'] = _median([r['latency'][part][q] for r in group])
        row['es_missed'] = [r['latency']['error_states_missed_by_probe'] for r in group]
        for topic in ('imu/data_raw', 'imu/reference'):
            for q in ('p50_ms', 'p99_ms'):
                row[f'bag_{topic}_{q}'] = _median([r['latency']['bag'].get(topic, {}).get(q) for r in group])
        names = sorted({n for r in group for n in r['cpu_pct'] if not n.startswith('_')})
        row['cpu'] = {n: _median([r['cpu_pct'].get(n) for r in group]) for n in names}
        row['cpu_total'] = _median([sum(v for k, v in r['cpu_pct'].items() if not k.startswith('_') and v)
                                    for r in group])
        row['cpu_graph'] = _median([sum(v for k, v in r['cpu_pct'].items() if not k.startswith('_') and v
                                        and k != 'probe') for r in group])
        row['cpu_others'] = _median([r['cpu_pct'].get('_others') for r in group])
        row['cpu_steal'] = _median([r['cpu_pct'].get('_steal') for r in group])
        row['load_before'] = [r['load_before'] for r in group]
        row['error_state_every_n'] = group[0].get('error_state_every_n', 1)
        row['bag_counts'] = {t: [r['bag_counts'].get(t) for r in group]
                             for t in sorted({t for r in group for t in r['bag_counts']})}
        for name in TRADE_OFF_PARAMETERS:
            row[f'sigma_{name}'] = _median([r['calibration']['sigma'].get(name) for r in group])
            row[f'err_{name}'] = _median([abs(r['calibration']['error'].get(name) or math.nan) for r in group])
        rows.append(row)
    return rows


TRADE_OFF_PARAMETERS = ('misalign_xy', 'scale_z', 'bias_z')


def _fmt_list(values):
    return '/'.join('?' if v is None else str(v) for v in values)


def markdown(rows: list[dict], *, facts: dict, command: str, noise: dict | None, out_dir: Path) -> str:
    lines = ['## Node graph at 100/400/819.2 Hz', '',
             f'Measured {datetime.now():%Y-%m-%d %H:%M} by `{command}` '
             f'(raw per-run JSON in `{out_dir}`, not committed).', '',
             f'Machine: nproc {facts["nproc"]}, {facts["cpu"]}, kernel {facts["kernel"]}, Python {facts["python"]}; '
             f'load average at start {facts["loadavg"]}, at end {facts.get("loadavg_end", "?")} '
             '(shared machine: other sessions\' runs and tests were competing for the 2 cores).', '',
             'Each cell: the short plan (2 legs x 17 s, 5 s remount), `error_state_every_n: '
             f'{_fmt_list(sorted({r.get("error_state_every_n", 1) for r in rows}))}`, '
             'one value per repetition (a/b/c) or the median over them.', '',
             '### Samples', '',
             'Per repetition (a/b/c). Columns, in the order a sample travels: *IMU in legs*: samples the '
             'simulator produced while a leg ran (the IMU counter range over the RUNNING intervals, from the '
             'stamps k/f_s); *driver lost*: counter gaps the IMU driver saw (simulator pty overrun), whole run; '
             '*bag missing*: counter gaps in the bag\'s imu/data_raw stamps (lost on the way to the recorder), '
             'whole run and legs only; *ref: not running, outside legs*: samples of the idle, remount and '
             'end phases, which get no reference by design (not lost); *ref: not running in legs*: leg '
             'samples the reference model judged idle because the leg\'s RUNNING state reached it late; '
             '*ref: no encoder coverage*: its encoder window had a gap (encoder messages it lost) or it '
             'waited too long; *ref: never received*: leg samples that never reached it; *estimator lost '
             'IMU*: references whose IMU sample never reached the estimator (the pairing waits for late '
             'samples: nothing expires); *estimator lost ref*: references published that never reached it; '
             '*pairs*: calibration.yaml estimator.n_pairs + rejected.leg_end_guard (pairs made); '
             '*legs − pairs*: the total shortfall.', '',
             '| rate Hz | hw ms | runs ok | IMU in legs | driver lost | bag missing (run) | bag missing (legs) '
             '| ref: not running, outside legs | ref: not running in legs | ref: no encoder coverage '
             '| ref: never received | estimator lost IMU | estimator lost ref | pairs | legs − pairs |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        lines.append(f'| {r["rate_hz"]:g} | {r["half_window_ms"]:g} | {r["completed"]}/{r["runs"]} '
                     f'| {_fmt_list(r["legs_produced"])} | {_fmt_list(r["driver_lost_frames"])} '
                     f'| {_fmt_list(r["bag_missing_whole_run"])} | {_fmt_list(r["bag_missing_legs"])} '
                     f'| {_fmt_list(r["ref_model_not_running_outside_legs"])} '
                     f'| {_fmt_list(r["ref_model_not_running_in_legs"])} | {_fmt_list(r["ref_model_no_coverage"])} '
                     f'| {_fmt_list(r["ref_model_missing_legs"])} '
                     f'| {_fmt_list(r["estimator_lost_imu"])} | {_fmt_list(r["estimator_lost_reference"])} '
                     f'| {_fmt_list(r["n_pairs"])} | {_fmt_list(r["pairs_short_of_legs"])} |')
    lines += ['', '### Messages in the bag per topic', '', '| rate Hz | hw ms | ' + ' | '.join(
        sorted({t for r in rows for t in r['bag_counts']})) + ' |']
    topics = sorted({t for r in rows for t in r['bag_counts']})
    lines.append('|---|---|' + '---|' * len(topics))
    for r in rows:
        lines.append(f'| {r["rate_hz"]:g} | {r["half_window_ms"]:g} | '
                     + ' | '.join(_fmt_list(r['bag_counts'].get(t, [])) for t in topics) + ' |')
    lines += ['', '### Latency, IMU stamp → ErrorState (median over runs of each run\'s percentile), ms', '',
              '*receive*: the probe\'s rmw receive time minus header.stamp (the IMU sample\'s stamp); '
              '*minus floor*: the same less half_window_s − T_s/2 (core.reference.window_complete_lead_s), '
              'the wait for encoder data after the stamp that '
              'the reference model needs by design; the rest is transport and queueing in the nodes. '
              '*published*: the estimator\'s publish time (rmw source stamp) minus header.stamp. '
              '*recorder imu / ref*: where the delay builds up, from the bag (recorder receive time minus '
              'stamp) for imu/data_raw and imu/reference.', '',
              '| rate Hz | hw ms (floor) | receive p50 | p99 | max | minus floor p50 | p99 | max '
              '| published p50 | p99 | recorder imu p50 | p99 | recorder ref p50 | p99 '
              '| ErrorStates the probe missed |',
              '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        lines.append(f'| {r["rate_hz"]:g} | {r["half_window_ms"]:g} | {r["receive_p50_ms"]:.1f} | '
                     f'{r["receive_p99_ms"]:.1f} | {r["receive_max_ms"]:.1f} | {r["receive_minus_floor_p50_ms"]:.1f} | '
                     f'{r["receive_minus_floor_p99_ms"]:.1f} | {r["receive_minus_floor_max_ms"]:.1f} | '
                     f'{r["publish_p50_ms"]:.1f} | {r["publish_p99_ms"]:.1f} | '
                     f'{r["bag_imu/data_raw_p50_ms"]:.1f} | {r["bag_imu/data_raw_p99_ms"]:.1f} | '
                     f'{r["bag_imu/reference_p50_ms"]:.1f} | {r["bag_imu/reference_p99_ms"]:.1f} | '
                     f'{_fmt_list(r["es_missed"])} |')
    names = sorted({n for r in rows for n in r['cpu']})
    lines += ['', '### CPU per process over the leg phase (first RUNNING → DONE), % of one core, median', '',
              '| rate Hz | hw ms | ' + ' | '.join(names) + ' | total (ours) | the graph (without the probe) '
              '| others on the machine | stolen by the host |',
              '|---|---|' + '---|' * (len(names) + 4)]
    for r in rows:
        lines.append(f'| {r["rate_hz"]:g} | {r["half_window_ms"]:g} | '
                     + ' | '.join(f'{r["cpu"].get(n, math.nan):.0f}' for n in names)
                     + f' | {r["cpu_total"]:.0f} | {r["cpu_graph"]:.0f} | {r["cpu_others"]:.0f} '
                     f'| {r["cpu_steal"]:.0f} |')
    # Headroom: the highest rate at which every repetition completed and lost nothing between the
    # driver and the estimator (no pair short of the legs' samples), and the CPU it took.
    clean = [r for r in rows if r['completed'] == r['runs'] and r['runs'] > 0
             and all(v == 0 for v in r['pairs_short_of_legs']) and all(v == 0 for v in r['bag_missing_legs'])]
    lines += ['', '### Headroom', '']
    if clean:
        best = max(clean, key=lambda r: r['rate_hz'])
        lines.append(f'The highest IMU rate measured with nothing lost in every repetition: '
                     f'**{best["rate_hz"]:g} Hz**, the graph taking {best["cpu_graph"]:.0f} % of one core '
                     f'over the legs ({best["cpu_total"]:.0f} % with the probe; others on the machine: '
                     f'{best["cpu_others"]:.0f} %, stolen by the host: {best["cpu_steal"]:.0f} %).')
    else:
        lines.append('No measured rate lost nothing in every repetition.')
    top = max((r['rate_hz'] for r in rows), default=None)
    trade = [r for r in rows if r['rate_hz'] == top]
    if len(trade) > 1:
        lines += ['', f'### Half window against latency and calibration at {top:g} Hz (medians)', '',
                  '| hw ms | receive p50 | p99 | minus floor p99 | pairs | '
                  + ' | '.join(f'σ {n} | abs error {n}' for n in TRADE_OFF_PARAMETERS) + ' |',
                  '|---|---|---|---|---|' + '---|---|' * len(TRADE_OFF_PARAMETERS)]
        for r in sorted(trade, key=lambda r: -r['half_window_ms']):
            lines.append(f'| {r["half_window_ms"]:g} | {r["receive_p50_ms"]:.1f} | {r["receive_p99_ms"]:.1f} | '
                         f'{r["receive_minus_floor_p99_ms"]:.1f} | {_fmt_list(r["n_pairs"])} | '
                         + ' | '.join(f'{r[f"sigma_{n}"]:.2g} | {r[f"err_{n}"]:.2g}' for n in TRADE_OFF_PARAMETERS)
                         + ' |')
    if noise:
        lines += ['', '### Reference noise against the half window (offline, simulator truth, 819.2 Hz, '
                  'ramp 0→7→0 rad/s at 1 rad/s²)', '',
                  f'IMU noise σ per sample: {noise["imu_noise_sigma_mps2"]:.3f} m/s².', '',
                  '| hw ms | RMS reference error m/s² (per axis) | RMS α error rad/s² | RMS ω error rad/s |',
                  '|---|---|---|---|']
        for w, v in noise.items():
            if isinstance(w, float):
                lines.append(f'| {w * 1e3:g} | {v["rms_accel_error_mps2"]:.4f} | {v["rms_alpha_error_rad_s2"]:.4f} '
                             f'| {v["rms_omega_error_rad_s"]:.5f} |')
    return '\n'.join(lines) + '\n'


def write_results(section: str, path: Path) -> None:
    """Replace our section (from its heading to the next '## ') or append it; other sections stay."""
    heading = section.splitlines()[0]
    text = path.read_text() if path.is_file() else '# Benchmarks\n\n'
    if heading in text:
        before, rest = text.split(heading, 1)
        nxt = rest.find('\n## ')
        after = rest[nxt + 1:] if nxt >= 0 else ''
        text = before + section + ('\n' + after if after else '')
    else:
        text = text.rstrip('\n') + '\n\n' + section
    path.write_text(text)


def report_again(out_dir: Path, *, write: bool) -> int:
    summary = json.loads((out_dir / 'summary.json').read_text())
    records = []
    for path in sorted(out_dir.glob('*Hz_hw*_r*.json')):
        if path.name.endswith('.probe.json'):
            continue
        record = json.loads(path.read_text())
        # Analysed again from the run folder and the probe's file: the analysis may have changed since.
        record.update(analyse(Path(record['run_dir']), out_dir / f'{record["tag"]}.probe.json',
                              rate_hz=record['rate_hz'], half_window_s=record['half_window_s']))
        records.append(record)
    noise = summary.get('noise')
    if noise:
        noise = {(float(k) if k != 'imu_noise_sigma_mps2' else k): v for k, v in noise.items()}
    section = markdown(summarise(records), facts=summary['facts'], command=summary['command'], noise=noise,
                       out_dir=out_dir)
    print(section)
    if write:
        write_results(section, REPO / 'bench' / 'RESULTS.md')
    return 0


# ---------------------------------------------------------------------------------------- main
def _raise_interrupt(*_):
    raise KeyboardInterrupt


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rates', type=float, nargs='+', default=[100.0, 400.0, 819.2])
    parser.add_argument('--reps', type=int, default=3)
    parser.add_argument('--half-window-s', type=float, nargs='+', default=[0.02],
                        help='reference_model.half_window_s values to run (default: the cell default 0.02)')
    parser.add_argument('--extra-half-window-s', type=float, nargs='*', default=[],
                        help='more half windows, run at the highest rate only (the latency-floor trade-off)')
    parser.add_argument('--plan', type=Path, default=DEFAULT_PLAN)
    parser.add_argument('--params', type=Path, default=DEFAULT_PARAMS)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--error-state-every-n', type=int, default=1,
                        help='the estimator\'s ErrorState period in updates (default 1: one per batch, every batch\'s '
                             'latency seen; config/cell.yaml ships 10)')
    parser.add_argument('--out', type=Path, default=None, help='folder for the runs (default: /tmp/graph_rates-<time>)')
    parser.add_argument('--timeout-s', type=float, default=180.0)
    parser.add_argument('--reference-noise', action='store_true', help='also the offline reference-noise table')
    parser.add_argument('--write-results', action='store_true', help='write the section into bench/RESULTS.md')
    parser.add_argument('--from-runs', type=Path, default=None,
                        help='no new runs: report the runs of an earlier --out folder again')
    parser.add_argument('--probe', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--run-dir', help=argparse.SUPPRESS)
    parser.add_argument('--probe-out', help=argparse.SUPPRESS)
    parser.add_argument('--cell-pid-file', help=argparse.SUPPRESS)
    parser.add_argument('--namespace', default=NAMESPACE, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.probe:
        return probe_main(args)
    if args.from_runs is not None:
        return report_again(args.from_runs.resolve(), write=args.write_results)
    out_dir = (args.out or Path(f'/tmp/graph_rates-{datetime.now():%Y%m%d-%H%M%S}')).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    command = 'python bench/graph_rates.py ' + ' '.join(sys.argv[1:] if argv is None else argv)
    facts = machine_facts()
    print(f'machine: {facts}; runs in {out_dir}', flush=True)
    records = []
    signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        # Interleave rates within a repetition so slow drifts of the shared machine's load hit all rates alike.
        legs = [(hw, rate) for hw in args.half_window_s for rate in args.rates]
        legs += [(hw, max(args.rates)) for hw in args.extra_half_window_s if hw not in args.half_window_s]
        for rep in range(args.reps):
            for hw, rate in legs:
                    rec = run_once(rate_hz=rate, half_window_s=hw, rep=rep, out_dir=out_dir, plan=args.plan.resolve(),
                                   base_params=args.params.resolve(), seed=args.seed + rep, timeout_s=args.timeout_s,
                                   error_state_every_n=args.error_state_every_n)
                    records.append(rec)
                    lat, loss = rec['latency']['receive'], rec['loss']
                    print(f'{rec["tag"]}: exit {rec.get("cell_exit")}, load {rec["load_before"]}, '
                          f'IMU in legs {loss["legs_produced"]}, pairs {rec["estimator"]["n_pairs"]}, '
                          f'bag missing {loss["bag_missing_whole_run"]}, est lost imu/ref '
                          f'{loss["estimator_lost_imu"]}/{loss["estimator_lost_reference"]}, '
                          f'latency p50/p99/max {lat["p50_ms"]:.1f}/{lat["p99_ms"]:.1f}/{lat["max_ms"]:.1f} ms, '
                          f'cpu {json.dumps({k: round(v) for k, v in rec["cpu_pct"].items() if v is not None})}',
                          flush=True)
    except KeyboardInterrupt:
        print('interrupted: reporting the runs done so far', file=sys.stderr)
    facts['loadavg_end'] = ' '.join(Path('/proc/loadavg').read_text().split()[:3])
    noise = (reference_noise(sorted(set(args.half_window_s) | set(args.extra_half_window_s) | {0.02}))
             if args.reference_noise else None)
    rows = summarise(records)
    (out_dir / 'summary.json').write_text(json.dumps({'facts': facts, 'rows': rows, 'noise': noise,
                                                      'command': command}, indent=1, default=str))
    section = markdown(rows, facts=facts, command=command, noise=noise, out_dir=out_dir)
    print(section)
    if args.write_results:
        write_results(section, REPO / 'bench' / 'RESULTS.md')
        print(f'written to {REPO / "bench" / "RESULTS.md"}')
    return 0 if records and all(r.get('cell_exit') in RESULT_OUTCOMES for r in records) else 1


if __name__ == '__main__':
    raise SystemExit(main())
