#!/usr/bin/env python3
"""Live honesty: is the live cell's 1σ right, run after run? (issue 11, item 6)

    source .install/env.sh
    python bench/live_honesty.py --runs 20 --out /tmp/lh          # ~3 min a run on the default plan
    python bench/live_honesty.py --from-runs /tmp/lh --restamp    # analyse again, and replay with true stamps
    python bench/live_honesty.py --from-runs /tmp/lh --write-results

Each run is the operator's cell runner (``python -m calib_rig.cell``, simulated, ideal rig unless
``--sim-rig``) with a truth drawn for it (errors uniform within ±1× the spec's limits, noise
density log-uniform in ½…2× the datasheet's; seeded), under a ROS_DOMAIN_ID of its own. Then, over
all runs and parameters: mean (e/σ)² (honest: 1), 2σ coverage, and per parameter the mean e/σ with
its standard error (a systematic error shows as a mean beyond 3 standard errors); and per run how
far the live stamps are from the samples' true times (bench/live_stamps.py). ``--restamp`` also
replays each bag with true stamps, which says how much of each error the stamps made.
``--draw-rig`` draws each run's rig errors as bench/rig_honesty.py does (radius, lever arms, block,
tilt, IMU timing, g), tells the cell their tolerances and a surveyed site, and runs it with
``--rig-terms``: the errors are then over the combined u_c of the run's uncertainty budget.
Without it the runs are ``--no-rig-terms``: the 12-state σ on the ideal rig.
Everything this script starts is ended by its pid, also on failure or Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import live_stamps  # noqa: E402
import rig_honesty  # noqa: E402
from calib_rig.core.cell_config import load_cell_config  # noqa: E402
from calib_rig.core.parameters import N_PARAMETERS, PARAMETER_NAMES, nominal_state  # noqa: E402
from calib_rig.core.results import read_calibration  # noqa: E402
from calib_rig.core.spec import load_spec  # noqa: E402
from calib_rig.process import claim_ros_domain  # noqa: E402
from calib_rig.sim.config import load_rig_config  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DEFAULT_PLAN = REPO / 'config' / 'plans' / 'default.yaml'
DEFAULT_SPEC = REPO / 'config' / 'sensors' / 'adis16400.yaml'
RESULTS = REPO / 'bench' / 'RESULTS.md'


def truth_document(spec, rng: np.random.Generator) -> dict:
    state = nominal_state() + rng.uniform(-1.0, 1.0, N_PARAMETERS) * spec.limits()
    density = spec.noise_density_mps2_per_sqrt_hz * 2.0 ** rng.uniform(-1.0, 1.0)
    return {'description': 'drawn by bench/live_honesty.py',
            'parameters': {name: float(v) for name, v in zip(PARAMETER_NAMES, state)},
            'noise': {'density_mps2_per_sqrt_hz': float(density), 'bandwidth_hz': float(spec.bandwidth_hz)}}


def _what_ran(rows: list[dict]) -> str:
    """The plan and IMU rate the runs used, from their own configuration (not this invocation's options)."""
    seen = set()
    for row in rows:
        path = Path(row['run']) / 'cell_config.yaml'
        if path.is_file():
            config = load_cell_config(path)
            rate = config.sampling.imu_rate_hz if config.sampling is not None else math.nan
            seen.add(f'plan {config.plan.name}, IMU {rate:g} Hz')
    return '; '.join(sorted(seen)) or 'no run configuration found'


def run_cell(run_dir: Path, *, truth_file: Path, seed: int, plan: Path, sim_rig: Path | None,
             imu_rate_hz: float | None, timeout_s: float, extra: tuple[str, ...] = ()) -> dict:
    domain, claim = claim_ros_domain(seed=os.getpid() * 13 + seed)
    argv = [sys.executable, '-m', 'calib_rig.cell', '--plan', str(plan), '--truth', str(truth_file),
            '--seed', str(seed), '--out', str(run_dir), '--quiet', *extra]
    if sim_rig is not None:
        argv += ['--rig', str(sim_rig)]
    if imu_rate_hz is not None:
        argv += ['--imu-rate-hz', f'{imu_rate_hz:g}']
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1', MPLBACKEND='Agg')
    t0 = time.monotonic()
    log = open(run_dir.with_suffix('.log'), 'wb')
    cell = subprocess.Popen(argv, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        exit_code = cell.wait(timeout=timeout_s)
    except BaseException:
        # The runner brings the table to rest and ends its nodes on SIGINT (its Ctrl-C).
        os.killpg(cell.pid, signal.SIGINT)
        try:
            cell.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(cell.pid, signal.SIGKILL)
            cell.wait()
        raise
    finally:
        log.close()
        claim.close()
    return {'run': str(run_dir), 'seed': seed, 'exit': exit_code, 'wall_s': time.monotonic() - t0,
            'load_after': Path('/proc/loadavg').read_text().split()[0]}


def errors_in_sigma(run_dir: Path) -> dict[str, float]:
    """(live − truth) / u per determined parameter, u the combined u_c where the run estimated the rig
    terms (its uncertainty section), else σ; empty without a result."""
    if not (run_dir / 'calibration.yaml').is_file():
        return {}
    result = read_calibration(run_dir / 'calibration.yaml')
    truth = yaml.safe_load((run_dir.parent / f'{run_dir.name}.truth.yaml').read_text())['parameters']
    budget = (result.uncertainty or {}).get('parameters') or {}
    return {p.name: (p.value - truth[p.name]) / (budget[p.name]['combined'] if p.name in budget else p.sigma)
            for p in result.parameters if p.value is not None and p.sigma}


def drawn_rig_files(work: Path, index: int, seed: int) -> tuple[Path, Path]:
    """The run's simulated rig and site files, its rig errors drawn as bench/rig_honesty.py draws them."""
    spec = load_spec(DEFAULT_SPEC)
    drawn, _, site = rig_honesty.draw(seed, spec=spec, base_rig=load_rig_config(live_stamps.DEFAULT_SIM_RIG),
                                      site_mode='surveyed')
    g, imu = drawn.geometry, drawn.imu
    document = {'imu': {'time_offset_s': imu.time_offset_s, 'clock_error_ppm': imu.clock_error_ppm},
                'geometry': {'radius_error_m': g.radius_error_m, 'tilt_rad': g.tilt_rad,
                             'tilt_azimuth_rad': g.tilt_azimuth_rad,
                             'lever_arms_m': {axis: [float(v) for v in row]
                                              for axis, row in zip('xyz', g.lever_arms_m.as_rows())},
                             'block_angle_error_rad': [float(v) for v in g.block_angle_error_rad]},
                'site': {'gravity_mps2': drawn.site.gravity_mps2}}
    sim_rig = work / f'run_{index:02d}.sim_rig.yaml'
    sim_rig.write_text(yaml.safe_dump(document, sort_keys=False))
    site_file = work / f'run_{index:02d}.site.yaml'
    site_file.write_text(yaml.safe_dump({'description': site.how, 'gravity_mps2': site.gravity_mps2,
                                         'gravity_uncertainty_mps2': site.gravity_uncertainty_mps2}))
    return sim_rig, site_file


def cell_rig_file(work: Path) -> Path:
    """The rig file the cell is told: the tolerances the errors are drawn within."""
    h = rig_honesty.CELL_RIG.half_width
    tolerances = {'radius_error_m': h['radius_error_m'], 'lever_arm_m': h['lever_arm_xx_m'],
                  'time_offset_s': h['time_offset_s'], 'clock_error_ppm': h['clock_error_ppm'],
                  'block_angle_rad': h['block_angle_x_rad'], 'tilt_rad': h['tilt_x_rad'],
                  'encoder_rate': h['encoder_rate']}
    path = work / 'cell_rig.yaml'
    path.write_text(yaml.safe_dump({'description': 'bench/live_honesty.py --draw-rig: the drawn tolerances',
                                    'tolerances': tolerances}))
    return path


def summary(rows: list[dict]) -> list[str]:
    errors = [r['e_sigma'] for r in rows if r.get('e_sigma')]
    lines = []
    if not errors:
        return ['no run gave a result']
    values = np.array([v for e in errors for v in e.values()])
    lines.append(f'- {len(errors)} runs with a result of {len(rows)}; over {len(values)} values: mean (e/σ)² '
                 f'{np.mean(values ** 2):.2f} (honest: 1 ± {math.sqrt(2 / len(values)):.2f}), 2σ coverage '
                 f'{np.mean(np.abs(values) < 2) * 100:.1f} %, 1σ coverage {np.mean(np.abs(values) < 1) * 100:.1f} %')
    lines.append('')
    lines.append('| parameter | mean e/σ | standard error | mean / s.e. | (e/σ)² |')
    lines.append('|---|---|---|---|---|')
    for name in PARAMETER_NAMES:
        v = np.array([e[name] for e in errors if name in e])
        if len(v) < 2:
            continue
        se = v.std(ddof=1) / math.sqrt(len(v))
        flag = ' **beyond 3 s.e.**' if abs(v.mean()) > 3 * se else ''
        lines.append(f'| {name} | {v.mean():+.2f} | {se:.2f} | {v.mean() / se:+.1f}{flag} | {np.mean(v ** 2):.2f} |')
    return lines


def stamp_lines(rows: list[dict]) -> list[str]:
    stamped = [r for r in rows if r.get('stamps')]
    if not stamped:
        return []
    out = ['', 'Live stamps minus the samples\' true times (bench/live_stamps.py), per run, ms: '
           'median [p1, p99].', '',
           '| run | IMU | encoder | IMU − encoder (RUNNING legs) |', '|---|---|---|---|']
    for r in stamped:
        s = r['stamps']
        out.append(f'| {Path(r["run"]).name} | ' + ' | '.join(
            f'{s[k]["median_ms"]:+.3f} [{s[k]["p01_ms"]:+.3f}, {s[k]["p99_ms"]:+.3f}]'
            for k in ('imu', 'encoder', 'relative_running')) + ' |')
    rel = np.array([r['stamps']['relative_running']['median_ms'] for r in stamped])
    out.append(f'\nMedian IMU − encoder over runs: {np.median(rel):+.3f} ms '
               f'(min {rel.min():+.3f}, max {rel.max():+.3f}).')
    return out


def restamp_lines(rows: list[dict]) -> list[str]:
    effects = [r['restamp'] for r in rows if r.get('restamp')]
    if not effects:
        return []
    lines = ['', 'What the stamps did: (live − replay of the same bag with true stamps) / σ, over runs.', '',
             '| parameter | mean | min | max |', '|---|---|---|---|']
    for name in PARAMETER_NAMES:
        v = np.array([e[name] for e in effects if name in e])
        lines.append(f'| {name} | {v.mean():+.3f} | {v.min():+.3f} | {v.max():+.3f} |')
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=20)
    parser.add_argument('--out', type=Path, default=None, help='work folder (new)')
    parser.add_argument('--from-runs', type=Path, default=None, help='analyse the runs in this work folder again')
    parser.add_argument('--plan', type=Path, default=DEFAULT_PLAN)
    parser.add_argument('--sim-rig', type=Path, default=None, help='the simulated rig (default: the ideal one)')
    parser.add_argument('--draw-rig', action='store_true',
                        help='each run\'s rig errors drawn as bench/rig_honesty.py draws them, the cell told their '
                             'tolerances and a surveyed site, and run with --rig-terms (errors over u_c)')
    parser.add_argument('--imu-rate-hz', type=float, default=None)
    parser.add_argument('--first-seed', type=int, default=100)
    parser.add_argument('--timeout-s', type=float, default=900.0)
    parser.add_argument('--restamp', action='store_true', help='also replay each bag with true stamps')
    parser.add_argument('--write-results', action='store_true', help=f'append the section to {RESULTS}')
    args = parser.parse_args(argv)
    spec = load_spec(DEFAULT_SPEC)
    rig = load_rig_config(args.sim_rig or live_stamps.DEFAULT_SIM_RIG)
    if args.from_runs is not None:
        work = args.from_runs
        rows = json.loads((work / 'runs.json').read_text())
    else:
        if args.out is None or args.out.exists():
            parser.error('--out must name a new folder')
        work = args.out
        work.mkdir(parents=True)
        rng = np.random.default_rng(args.first_seed)
        rows = []
        for i in range(args.runs):
            seed = args.first_seed + i
            run_dir = work / f'run_{i:02d}'
            truth_file = work / f'run_{i:02d}.truth.yaml'
            truth_file.write_text(yaml.safe_dump(truth_document(spec, rng), sort_keys=False))
            # Without --draw-rig the measurement is of the 12-state σ on the ideal rig (RESULTS.md), which
            # the cell's default (rig terms estimated, the verdict on u_c) no longer gives unasked.
            sim_rig, extra = args.sim_rig, ('--no-rig-terms',)
            if args.draw_rig:
                sim_rig, site_file = drawn_rig_files(work, i, seed)
                extra = ('--rig-terms', '--rig-tolerances', str(cell_rig_file(work)), '--site', str(site_file))
            row = run_cell(run_dir, truth_file=truth_file, seed=seed, plan=args.plan, sim_rig=sim_rig,
                           imu_rate_hz=args.imu_rate_hz, timeout_s=args.timeout_s, extra=extra)
            row['sim_rig'] = str(sim_rig) if sim_rig is not None else None
            rows.append(row)
            (work / 'runs.json').write_text(json.dumps(rows, indent=1))
            print(f'run {i}: exit {row["exit"]} in {row["wall_s"]:.0f} s', flush=True)
    for row in rows:
        run_dir = Path(row['run'])
        row['e_sigma'] = errors_in_sigma(run_dir)
        run_rig = load_rig_config(row['sim_rig']) if row.get('sim_rig') else rig
        try:
            row['stamps'] = {k: vars(v) for k, v in vars(live_stamps.run_stamps(run_dir, run_rig)).items()
                             if isinstance(v, live_stamps.Spread)}
        except live_stamps.StampsError as exc:
            row['stamps'] = None
            print(f'{run_dir.name}: {exc}', file=sys.stderr)
        if args.restamp and row['e_sigma']:
            restamp_dir = work / 'restamp' / run_dir.name
            if not (restamp_dir / 'effect.json').exists():
                restamp_dir.mkdir(parents=True, exist_ok=True)
                for old in restamp_dir.glob('*'):
                    subprocess.run(['rm', '-rf', str(old)], check=True)
                try:
                    effect = live_stamps.restamp_effect(run_dir, run_rig, restamp_dir)
                except live_stamps.StampsError as exc:   # that run's effect is unknown; the others still count
                    print(f'{run_dir.name}: no restamp effect: {exc}', file=sys.stderr)
                    row['restamp'] = None
                    continue
                (restamp_dir / 'effect.json').write_text(json.dumps(effect.stamps_sigma))
            row['restamp'] = json.loads((restamp_dir / 'effect.json').read_text())
    (work / 'analysis.json').write_text(json.dumps(rows, indent=1))
    exits: dict[int, int] = {}
    for r in rows:
        exits[r.get('exit', -1)] = exits.get(r.get('exit', -1), 0) + 1
    lines = summary(rows) + stamp_lines(rows) + restamp_lines(rows)
    lines.insert(0, f'- exit codes: {", ".join(f"{code}: {n}" for code, n in sorted(exits.items()))}; '
                    f'{_what_ran(rows)}; wall per run median '
                    f'{np.median([r.get("wall_s", math.nan) for r in rows]):.0f} s')
    text = '\n'.join(lines)
    print(text)
    if args.write_results:
        head = (f'\n## Live honesty (bench/live_honesty.py, {datetime.now().strftime("%Y-%m-%d %H:%M")})\n\n'
                f'Command: `python bench/live_honesty.py --runs {len(rows)} --out {work}` then '
                f'`--from-runs {work}{" --restamp" if args.restamp else ""} --write-results`.\n\n')
        with RESULTS.open('a') as f:
            f.write(head + text + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
