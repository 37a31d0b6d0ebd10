#!/usr/bin/env python3
"""Sensors per hour to spec/10 on all 12 with N sensors on one table (issue 14, item 4, offline half).

For N = 1..4 blocks at one radius (default the plan's, 0.45 m) and azimuths 2πk/N, the shortest plan by
speed (crb.scale_speeds, as `plan_tool PLAN --site SITE --shortest speed --rig-terms` finds for one)
such that EVERY block's combined u_c of the shared extended model (core.shared_rig: the tilt estimated
once from all blocks, g and the encoder's scale common type-B terms, each block's other rig terms its
own) is at most spec/10 on all 12. The speed limit is the tightest block's (the largest radius; one
sensor spec for all). The CRB of the plan's idealised trajectory at the simulated IMU's rate
(config/rig/sim_rig.yaml), the simulated lab's site (config/site_sim.yaml), the cell's rig tolerances
(config/rig/cell_rig.yaml).

Sensors per hour = N × 3600 / cycle, cycle = the plan's legs + its remounts + loading:

- between legs the table rests max(the plan's remount_s, N × remount time per block): the operator
  remounts every block at every remount (ASSUMPTION, default 60 s a block);
- once per cycle each block is loaded and unloaded (ASSUMPTION, default 60 s a block).

Printed and written to bench/RESULTS.md (a section at the end; replaced where it already is):

    .venv/bin/python bench/sensors_per_hour.py                 # rig and rig_fast, N = 1..4, ~3 min on 2 cores
    .venv/bin/python bench/sensors_per_hour.py --no-write --sensors 1 2 --plans rig_fast
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import os
import shlex
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from calib_rig.core.cell_config import build_cell_config, safe_omega_limit_rad_s  # noqa: E402
from calib_rig.core.estimator import PriorSigma  # noqa: E402
from calib_rig.core.node_params import DEFAULT_PARAMS_FILE  # noqa: E402
from calib_rig.core.parameters import PARAMETER_NAMES  # noqa: E402
from calib_rig.core.plan import Plan  # noqa: E402
from calib_rig.core.rig_model import DEFAULT_RIG_DESCRIPTION  # noqa: E402
from calib_rig.core.shared_rig import SharedShortest, evenly_spaced, shortest_shared_plan  # noqa: E402
from calib_rig.sim.config import load_rig_config  # noqa: E402

RESULTS = REPO / 'bench' / 'RESULTS.md'
SECTION = '## Sensors per hour: N sensors on one table, the tilt shared (CRB, offline)'
SPEC_FILE = REPO / 'config' / 'sensors' / 'adis16400.yaml'
SIM_RIG_FILE = REPO / 'config' / 'rig' / 'sim_rig.yaml'
SITE_FILE = REPO / 'config' / 'site_sim.yaml'
PLANS = REPO / 'config' / 'plans'
REMOUNT_S_PER_BLOCK = 60.0          # ASSUMPTION: one block remounted by the operator
LOAD_UNLOAD_S_PER_BLOCK = 60.0      # ASSUMPTION: one sensor put on its block and taken off, once per cycle


def cycle_s(plan: Plan, *, n_blocks: int, remount_s_per_block: float, load_unload_s_per_block: float) -> float:
    """The plan's legs, its remounts (every block remounted, the table resting at least the plan's remount_s)
    and one load/unload per block."""
    remounts = len(plan.legs) - 1
    legs_s = plan.duration_s - remounts * plan.remount_s
    return (legs_s + remounts * max(plan.remount_s, n_blocks * remount_s_per_block)
            + n_blocks * load_unload_s_per_block)


def one_case(plan_name: str, n_blocks: int, args: argparse.Namespace) -> dict:
    config = build_cell_config(plan_file=PLANS / f'{plan_name}.yaml', sensor_spec_file=args.sensor,
                               params_file=args.params, simulated=False, site_file=args.site,
                               rig_tolerances_file=args.rig_tolerances)
    assert config.rig_tolerances is not None
    plan, spec, site = config.plan, config.spec, config.site
    radius_m = args.radius_m if args.radius_m is not None else plan.radius_m
    blocks = evenly_spaced(n_blocks, radius_m=radius_m)
    # The tightest block sets the table's speed: the largest radius (a = ω² r) with the one spec's range.
    limit_rad_s = min(safe_omega_limit_rad_s(replace(plan, radius_m=b.radius_m), spec, config.limits,
                                             gravity_mps2=site.gravity_mps2) for b in blocks)
    target = args.target_fraction * spec.limits()
    started = time.perf_counter()
    found: SharedShortest = shortest_shared_plan(
        plan, blocks=blocks, rate_hz=args.rate_hz, noise_sigma_mps2=spec.noise_sigma_mps2, target_sigma=target,
        rig=config.rig_tolerances, gravity_uncertainty_mps2=site.gravity_uncertainty_mps2,
        max_speed_rad_s=limit_rad_s, prior_sigma=PriorSigma())
    seconds = time.perf_counter() - started
    shared = found.shared
    ratio, block, parameter = found.worst
    # What the sharing did at this plan: each block alone against shared (u_c of the 12, the tilt's σ).
    gains = np.array([1.0 - shared.sensor_combined(k) / shared.alone[k].combined_sigma[:12] for k in range(n_blocks)])
    gain_block, gain_param = np.unravel_index(int(np.argmax(gains)), gains.shape)
    alone_ratio = max(float(np.max(shared.alone[k].combined_sigma[:12] / target)) for k in range(n_blocks))
    tilt = shared.tilt_covariance(combined=False)
    tilt_alone = shared.alone_tilt_covariance(0, combined=False)
    z = PARAMETER_NAMES.index('scale_z')
    cycle = cycle_s(found.plan, n_blocks=n_blocks, remount_s_per_block=args.remount_s_per_block,
                    load_unload_s_per_block=args.load_unload_s_per_block)
    row = {'plan': plan_name, 'n': n_blocks, 'radius_m': radius_m, 'limit_rad_s': limit_rad_s,
           'reached': found.reached, 'factor': found.factor, 'top_rad_s': found.plan.max_abs_omega_rad_s,
           'plan_s': found.plan.duration_s, 'cycle_s': cycle, 'per_hour': n_blocks * 3600.0 / cycle,
           'plan_only_per_hour': n_blocks * 3600.0 / found.plan.duration_s,
           'worst': ratio, 'worst_param': PARAMETER_NAMES[parameter], 'worst_block': block,
           'alone_worst': alone_ratio, 'gain': float(gains[gain_block, gain_param]),
           'gain_param': PARAMETER_NAMES[gain_param],
           'tilt_urad': 1e6 * math.sqrt(np.trace(tilt) / 2) if tilt is not None else math.nan,
           'tilt_alone_urad': 1e6 * math.sqrt(np.trace(tilt_alone) / 2) if tilt_alone is not None else math.nan,
           'corr_scale_z_g': float(shared.correlation(0, 1, only='gravity_mps2')[z]) if n_blocks > 1 else math.nan,
           'corr_scale_z': float(shared.correlation(0, 1)[z]) if n_blocks > 1 else math.nan,
           'corr_12_encoder': (float(np.max(np.abs(shared.correlation(0, 1, only='encoder_rate'))))
                               if n_blocks > 1 else math.nan),
           'corr_radius_encoder': (float(shared.correlation(0, 1, names=['radius_error_m'], only='encoder_rate')[0])
                                   if n_blocks > 1 and 's0.radius_error_m' in shared.names else math.nan),
           'seconds': seconds, 'found_plan': found.plan}
    return row


def table(rows: list[dict]) -> list[str]:
    first = {r['plan']: r for r in rows if r['n'] == 1}
    lines = ['| plan | N | speed factor | top ω rad/s | plan s | cycle s | sensors/h | × N=1 | plan only: sensors/h | '
             'worst u_c/(spec/10) (block, parameter) | each alone at this plan | largest u_c gain from sharing | '
             'tilt σ shared / alone µrad |',
             '|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---|']
    for r in rows:
        base = first.get(r['plan'])
        times = f'{r["per_hour"] / base["per_hour"]:.2f}' if base else '–'
        reached = '' if r['reached'] else ' NOT reached'
        lines.append(f'| {r["plan"]} | {r["n"]} | {r["factor"]:.4g} | {r["top_rad_s"]:.3g} | {r["plan_s"]:.1f} | '
                     f'{r["cycle_s"]:.1f} | {r["per_hour"]:.2f} | {times} | {r["plan_only_per_hour"]:.1f} | '
                     f'{r["worst"]:.4f} (s{r["worst_block"]}, {r["worst_param"]}){reached} | {r["alone_worst"]:.4f} | '
                     f'{100 * r["gain"]:.1f} % ({r["gain_param"]}) | '
                     f'{r["tilt_urad"]:.1f} / {r["tilt_alone_urad"]:.1f} |')
    return lines


SWEEP_REMOUNT_S = (0.0, 20.0, 60.0, 120.0)


def sweep_lines(rows: list[dict], args: argparse.Namespace) -> list[str]:
    """Sensors/h of the same shortest plans for other remount times per block (the load/unload as given)."""
    lines = ['| plan | N | ' + ' | '.join(f'remount {t:g} s/block' for t in SWEEP_REMOUNT_S) + ' |',
             '|---|---:|' + '---:|' * len(SWEEP_REMOUNT_S)]
    for r in rows:
        cells = []
        for t in SWEEP_REMOUNT_S:
            cycle = cycle_s(r['found_plan'], n_blocks=r['n'], remount_s_per_block=t,
                            load_unload_s_per_block=args.load_unload_s_per_block)
            cells.append(f'{r["n"] * 3600.0 / cycle:.2f}')
        lines.append(f'| {r["plan"]} | {r["n"]} | ' + ' | '.join(cells) + ' |')
    return lines


def correlation_lines(rows: list[dict]) -> list[str]:
    lines = ['| plan | N | scale_z of blocks 0 and 1: correlation (of it g\'s part) | the encoder\'s scale: largest '
             'correlation of the 12 | of the radius estimates |', '|---|---:|---|---:|---:|']
    for r in rows:
        if r['n'] > 1:
            lines.append(f'| {r["plan"]} | {r["n"]} | {r["corr_scale_z"]:.3f} ({r["corr_scale_z_g"]:.3f}) | '
                         f'{r["corr_12_encoder"]:.1e} | {r["corr_radius_encoder"]:.3f} |')
    return lines


def _git_head() -> str:
    """The short commit, with ' + uncommitted changes' when the code measured (core, bench) differs from it."""
    try:
        head = subprocess.run(['git', '-C', str(REPO), 'rev-parse', '--short', 'HEAD'], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(['git', '-C', str(REPO), 'status', '--porcelain', '--', 'calib_rig/core',
                                'bench/sensors_per_hour.py'], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'
    return head + (' + uncommitted changes' if dirty.strip() else '')


def write_section(text: str, path: Path) -> None:
    """Replace the section where it is, or append it at the end of the file."""
    old = path.read_text() if path.exists() else ''
    if SECTION in old:
        start = old.index(SECTION)
        nxt = old.find('\n## ', start + len(SECTION))
        new = old[:start] + text + (old[nxt:] if nxt >= 0 else '\n')
    else:
        new = old.rstrip('\n') + '\n\n' + text + '\n'
    path.write_text(new)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--plans', nargs='+', default=['rig', 'rig_fast'], help='plans of config/plans/ (names)')
    p.add_argument('--sensors', nargs='+', type=int, default=[1, 2, 3, 4], help='numbers of blocks N (1..4)')
    p.add_argument('--radius-m', type=float, default=None, help="every block's radius (default: the plan's)")
    p.add_argument('--rate-hz', type=float, default=None, help="IMU rate (default: the simulator's rig file's)")
    p.add_argument('--sensor', type=Path, default=SPEC_FILE, help='sensor spec (default: ADIS16400)')
    p.add_argument('--params', type=Path, default=DEFAULT_PARAMS_FILE, help="the cell's params: the table's limits")
    p.add_argument('--site', type=Path, default=SITE_FILE, help='the site (default: the simulated lab, surveyed)')
    p.add_argument('--rig-tolerances', type=Path, default=DEFAULT_RIG_DESCRIPTION)
    p.add_argument('--target-fraction', type=float, default=0.1, help='target u_c as a fraction of the tolerance')
    p.add_argument('--remount-s-per-block', type=float, default=REMOUNT_S_PER_BLOCK,
                   help=f'ASSUMPTION: operator time to remount one block (default {REMOUNT_S_PER_BLOCK:g} s)')
    p.add_argument('--load-unload-s-per-block', type=float, default=LOAD_UNLOAD_S_PER_BLOCK,
                   help=f'ASSUMPTION: loading and unloading one sensor, once per cycle '
                        f'(default {LOAD_UNLOAD_S_PER_BLOCK:g} s)')
    p.add_argument('--no-write', action='store_true', help='print, do not write bench/RESULTS.md')
    args = p.parse_args(argv)
    if any(not 1 <= n <= 4 for n in args.sensors):
        p.error('--sensors: 1..4 blocks (issue 14)')
    if args.rate_hz is None:
        args.rate_hz = load_rig_config(SIM_RIG_FILE).imu.sample_rate_hz
    print(f'assumed: remount {args.remount_s_per_block:g} s per block at each remount, load/unload '
          f'{args.load_unload_s_per_block:g} s per block per cycle; IMU {args.rate_hz:g} Hz; site {args.site}',
          flush=True)
    started = time.perf_counter()
    rows = []
    for plan_name in args.plans:
        for n in sorted(args.sensors):
            row = one_case(plan_name, n, args)
            rows.append(row)
            print(f'{plan_name} N={n}: factor {row["factor"]:.4g} ({row["top_rad_s"]:.3g} rad/s of '
                  f'{row["limit_rad_s"]:.3g}), plan {row["plan_s"]:.1f} s, cycle {row["cycle_s"]:.1f} s, '
                  f'{row["per_hour"]:.2f} sensors/h; worst u_c/target {row["worst"]:.3f} ({row["worst_param"]}); '
                  f'tilt σ {row["tilt_urad"]:.1f} µrad (alone {row["tilt_alone_urad"]:.1f}); '
                  f'{row["seconds"]:.0f} s', flush=True)
    wall = time.perf_counter() - started
    command = 'python bench/sensors_per_hour.py ' + shlex.join(argv if argv is not None else sys.argv[1:])
    text = '\n'.join([
        SECTION, '',
        f'Measured {dt.date.today().isoformat()} at {_git_head()}, `{command.strip()}`, '
        f'{wall / 60:.1f} min wall on {os.cpu_count()} cores. The CRB of the plan\'s idealised trajectory at '
        f'{args.rate_hz:g} Hz ({args.sensor.name} noise), site {args.site.name}, rig tolerances '
        f'{args.rig_tolerances.name}; N blocks at r = {rows[0]["radius_m"]:g} m, azimuths 2πk/N; the shortest plan '
        'by speed (crb.scale_speeds) with every block\'s u_c ≤ spec/10 on all 12, the tilt estimated once from all '
        'blocks (core.shared_rig), g and the encoder\'s scale common type-B terms, each block\'s other rig terms its '
        f'own. ASSUMED operator times: {args.remount_s_per_block:g} s per block at each remount (the table rests '
        f'max(the plan\'s remount_s, N × that)), {args.load_unload_s_per_block:g} s per block to load and unload '
        'once per cycle; cycle = legs + remounts + loading, sensors/h = N × 3600 / cycle. "plan only": N × 3600 / the '
        'plan\'s duration (its own 5 s rests, no operator time). "largest u_c gain": the most any block\'s u_c of '
        'the 12 drops against the same block alone at the same plan. Tilt σ: √(trace/2) of the tilt\'s u_A, '
        'shared and block 0 alone.', '',
        *table(rows), '',
        f'The same plans, sensors/h for other remount times per block (load/unload {args.load_unload_s_per_block:g} s '
        'per block; 0: the plan\'s own 5 s rests):', '',
        *sweep_lines(rows, args), '',
        'Correlations between blocks 0 and 1 (combined covariance; the common type-B terms\' part in brackets):', '',
        *correlation_lines(rows), ''])
    print(text)
    if not args.no_write:
        write_section(text, RESULTS)
    return 0


if __name__ == '__main__':
    sys.exit(main())
