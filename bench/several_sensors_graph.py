#!/usr/bin/env python3
"""Benchmark: the node graph with N sensors at the simulator's rate (issue 14, item 4).

    source .install/env.sh
    python bench/several_sensors_graph.py                     # N = 1, 2, 4 at 819.2 Hz, 1 rep each, short plan
    python bench/several_sensors_graph.py --sensors 4 --reps 3 --rate-hz 200
    python bench/several_sensors_graph.py --write-results     # also append the section to bench/RESULTS.md

Each run is the operator's cell runner (``python -m calib_rig.cell --sensors N``) on the short
plan, in a ROS domain of its own (graph_rates.claim_domain) with localhost discovery. While it
runs, every process in the run's pids.yaml is sampled from /proc (utime + stime) every 0.5 s; the
CPU of a process is its CPU seconds from the plan's start (the motor node's log says the first leg
runs) to its end (plan complete) over that time, in % of one core: the steady graph, without the
start-up imports and the final estimates. Samples lost are each sensor's counts from its calibration.yaml:
``estimator.rejected.imu_samples_lost_in_legs`` (IMU counter gaps inside the legs: what the
graph dropped) and ``leg_samples_without_reference``. The machine's steal time is said beside it.
Everything the script starts is ended by its pid.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from graph_rates import claim_domain, cpu_seconds, end_pid, machine_busy_s, machine_facts  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PLAN = REPO / 'config' / 'plans' / 'short.yaml'
RESULTS = REPO / 'bench' / 'RESULTS.md'
SECTION = '## Several sensors on one table: the graph at N x the IMU rate'
RESULT_OUTCOMES = (0, 10, 11, 12)   # a run that ended with results counts, whatever the verdicts


def run_once(*, n_sensors: int, rate_hz: float, rep: int, out_dir: Path, timeout_s: float, seed: int) -> dict:
    run_dir = out_dir / f'n{n_sensors}_{rate_hz:g}Hz_r{rep}'
    domain, claim = claim_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    argv = [sys.executable, '-m', 'calib_rig.cell', '--plan', str(PLAN), '--sensors', str(n_sensors),
            '--imu-rate-hz', str(rate_hz), '--seed', str(seed), '--out', str(run_dir), '--quiet',
            '--namespace', f'/bench_{domain}']
    started = time.monotonic()
    busy0 = machine_busy_s()
    cell = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    cpu: dict[str, float] = {}
    marks: dict[str, tuple[float, dict[str, float]]] = {}   # 'start'/'end' of the plan: (time, cpu then)
    motor_log = run_dir / 'logs' / 'motor_command.log'
    try:
        while cell.poll() is None:
            if time.monotonic() - started > timeout_s:
                raise TimeoutError(f'{run_dir.name}: no end within {timeout_s:g} s')
            pids_file = run_dir / 'pids.yaml'
            pids = yaml.safe_load(pids_file.read_text()) if pids_file.is_file() else {}
            for name, pid in {**(pids or {}), 'runner': cell.pid}.items():
                seconds = cpu_seconds(int(pid))
                if seconds is not None:
                    cpu[name] = seconds
            log = motor_log.read_text(errors='replace') if motor_log.is_file() else ''
            for mark, text in (('start', ') running'), ('end', 'plan complete')):
                if mark not in marks and text in log:
                    marks[mark] = (time.monotonic(), dict(cpu))
            time.sleep(0.5)
        out, err = cell.communicate(timeout=30)
    finally:
        end_pid(cell.pid, domain)
        claim.close()
    wall_s = time.monotonic() - started
    busy1 = machine_busy_s()
    record: dict = {'n_sensors': n_sensors, 'rate_hz': rate_hz, 'rep': rep, 'exit': cell.returncode,
                    'wall_s': wall_s, 'run_dir': str(run_dir),
                    'machine_busy_cores': (busy1[0] - busy0[0]) / wall_s, 'steal_cores': (busy1[1] - busy0[1]) / wall_s}
    if cell.returncode not in RESULT_OUTCOMES:
        record['error'] = err.decode(errors='replace').strip().splitlines()[-1:] or ['?']
        return record
    if set(marks) != {'start', 'end'}:
        record['error'] = ['the motor log never showed the plan start and end']
        return record
    (t0, cpu0), (t1, cpu1) = marks['start'], marks['end']
    record['plan_span_s'] = t1 - t0
    record['cpu_pct'] = {name: 100.0 * (cpu1[name] - cpu0.get(name, cpu1[name])) / (t1 - t0)
                         for name in sorted(cpu1)}
    record['cpu_total_pct'] = sum(record['cpu_pct'].values())
    summary = yaml.safe_load((run_dir / 'summary.yaml').read_text()) if n_sensors > 1 else None
    folders = [run_dir / 'sensors' / s['id'] for s in summary['sensors']] if summary else [run_dir]
    lost = {}
    for folder in folders:
        document = yaml.safe_load((folder / 'calibration.yaml').read_text())
        rejected = (document.get('estimator') or {}).get('rejected') or {}
        lost[folder.name if summary else 'sensor_1'] = {
            'imu_samples_lost_in_legs': int(rejected.get('imu_samples_lost_in_legs', 0)),
            'leg_samples_without_reference': int(rejected.get('leg_samples_without_reference', 0)),
            'n_pairs': int((document.get('estimator') or {}).get('n_pairs', 0)),
            'verdict': (document.get('verdict') or {}).get('overall', '?')}
    record['sensors'] = lost
    record['lost_total'] = sum(v['imu_samples_lost_in_legs'] + v['leg_samples_without_reference']
                               for v in lost.values())
    return record


def _group(cpu_pct: dict[str, float]) -> dict[str, float]:
    """CPU % summed by node kind (estimator@sensor_2 is an estimator)."""
    out: dict[str, float] = {}
    for name, value in cpu_pct.items():
        kind = name.split('@')[0]
        out[kind] = out.get(kind, 0.0) + value
    return out


def markdown(records: list[dict], *, command: str, facts: dict) -> str:
    lines = [SECTION, '', f'Measured {datetime.now():%Y-%m-%d %H:%M} on {facts.get("cpu", "?")} '
             f'({facts.get("nproc", "?")} cores, load before {facts.get("loadavg", "?")}). Reproduce: `{command}`.', '',
             'The operator\'s runner with `--sensors N` on the short plan; CPU is each process\'s utime + stime from '
             'the plan\'s start to its end in % of one core (per node kind, summed over the sensors; the runner is '
             'in the graph total), lost the IMU samples missing inside the legs plus leg samples without a '
             'reference, summed over the sensors; machine busy and steal over the whole run.', '',
             '| N | rate | rep | exit | wall s | lost | pairs per sensor | graph CPU % | machine busy (cores) | '
             'steal | imu_driver | reference_model | estimator | simulator | encoder | motor | recorder | gateway |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    for r in records:
        if 'cpu_pct' not in r:
            lines.append(f'| {r["n_sensors"]} | {r["rate_hz"]:g} | {r["rep"]} | {r["exit"]} | {r["wall_s"]:.0f} | '
                         f'failed: {" ".join(r.get("error", []))[:80]} | | | | | | | | | | | | |')
            continue
        g = _group(r['cpu_pct'])
        pairs = '/'.join(str(v['n_pairs']) for v in r['sensors'].values())
        lines.append(
            f'| {r["n_sensors"]} | {r["rate_hz"]:g} | {r["rep"]} | {r["exit"]} | {r["wall_s"]:.0f} | {r["lost_total"]} '
            f'| {pairs} | {r["cpu_total_pct"]:.0f} | {r["machine_busy_cores"]:.2f} | {r["steal_cores"]:.2f} | '
            + ' | '.join(f'{g.get(k, 0.0):.0f}' for k in ('imu_driver', 'reference_model', 'estimator', 'simulator',
                                                          'encoder', 'motor_command', 'recorder', 'gateway')) + ' |')
    by_n: dict[int, list[dict]] = {}
    for r in records:
        if 'cpu_pct' in r:
            by_n.setdefault(r['n_sensors'], []).append(r)
    if by_n:
        lines += ['', 'Medians by N: ' + '; '.join(
            f'N = {n}: graph {statistics.median(x["cpu_total_pct"] for x in rs):.0f} % of a core, '
            f'lost {statistics.median(x["lost_total"] for x in rs):g}' for n, rs in sorted(by_n.items())) + '.']
    return '\n'.join(lines) + '\n'


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sensors', type=int, nargs='+', default=[1, 2, 4])
    parser.add_argument('--rate-hz', type=float, default=819.2)
    parser.add_argument('--reps', type=int, default=1)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--timeout-s', type=float, default=400.0)
    parser.add_argument('--out', type=Path, default=None)
    parser.add_argument('--write-results', action='store_true')
    args = parser.parse_args(argv)
    out_dir = args.out or Path(f'/tmp/several_sensors_graph-{datetime.now():%Y%m%d-%H%M%S}')
    out_dir.mkdir(parents=True, exist_ok=True)
    facts = machine_facts()
    records = []
    for rep in range(args.reps):
        for n in args.sensors:
            record = run_once(n_sensors=n, rate_hz=args.rate_hz, rep=rep, out_dir=out_dir, timeout_s=args.timeout_s,
                              seed=args.seed)
            records.append(record)
            print(yaml.safe_dump(record, sort_keys=False), flush=True)
    command = 'python bench/several_sensors_graph.py ' + ' '.join(argv if argv is not None else sys.argv[1:])
    section = markdown(records, command=command.strip(), facts=facts)
    (out_dir / 'section.md').write_text(section)
    print(section)
    if args.write_results:
        with RESULTS.open('a') as stream:
            stream.write('\n' + section)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
