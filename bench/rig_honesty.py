#!/usr/bin/env python3
"""Honest on an imperfect rig: coverage with the rig's errors drawn, the extended model against the 12-state one.

Issue 11, item 5. Per plan and seed, offline through the real simulated pipeline (calib_rig.sim.offline:
the motor command's plan, the table's dynamics, the 19-bit encoder, the IMU, the cell's own encoder fit):

- the rig's errors drawn uniformly within the stated tolerances: radius ±1 mm, every lever-arm
  component ±3 mm, the block's three angles ±0.05°, the spin axis tilted up to 0.0015 rad at a random
  azimuth, the IMU's time offset ±5 ms and clock ±200 ppm, the true g anywhere in 9.780 … 9.832 m/s²;
- the sensor's truth drawn within ±1× its spec tolerances, its noise density within ×/÷ 2;
- the cell told the same tolerances (its rig file) and a site: ``surveyed``, g from a normal-gravity
  formula (the true g plus an anomaly drawn with σ 0.0005 m/s², stated as u = 0.0005), or
  ``unsurveyed`` (9.80665 with u = 0.026, the shipped config/site.yaml);
- each run calibrated twice from the same pairs: the 12-state model (σ) and the extended one (u_c).

Printed and written to bench/RESULTS.md: per plan and model, 2σ coverage (|e| ≤ 2u, 95.4 % if honest),
mean (e/u)² (1 if honest; a conservative u gives less), the largest |mean e/u| in standard errors,
and the median u over spec/10 per parameter group. The tilt is a term of the extended model, estimated
when the plan separates it (core.rig_model.TRY_ORDER), else a type-B term of its tolerance.

    .venv/bin/python bench/rig_honesty.py --seeds 50            # both plans, ~25 min on 2 cores
    .venv/bin/python bench/rig_honesty.py --seeds 3 --no-write  # a look
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import multiprocessing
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

from calib_rig.core.parameters import N_PARAMETERS, PARAMETER_NAMES, SensorTruth, nominal_state  # noqa: E402
from calib_rig.core.plan import load_plan  # noqa: E402
from calib_rig.core.rig_model import RigDescription  # noqa: E402
from calib_rig.core.site import Site  # noqa: E402
from calib_rig.core.spec import load_spec  # noqa: E402
from calib_rig.sim.config import LeverArmsConfig, load_rig_config  # noqa: E402
from calib_rig.sim.offline import run_offline  # noqa: E402

RESULTS = REPO / 'bench' / 'RESULTS.md'
SECTION = '## Rig honesty: coverage with the rig errors drawn (offline)'
SPEC_FILE = REPO / 'config' / 'sensors' / 'adis16400.yaml'
SIM_RIG_FILE = REPO / 'config' / 'rig' / 'sim_rig.yaml'
PLANS = {name: REPO / 'config' / 'plans' / f'{name}.yaml' for name in ('default', 'rig', 'rig_fast')}
# The tolerances the rig errors are drawn within (issue 11, item 5), as half-widths of rectangles.
RADIUS_M = 0.001
LEVER_ARM_M = 0.003
BLOCK_ANGLE_RAD = math.radians(0.05)
TILT_MAX_RAD = 0.0015
TIME_OFFSET_S = 0.005
CLOCK_PPM = 200.0
G_RANGE_MPS2 = (9.780, 9.832)
ENCODER_RATE = 1e-4            # the cell's tolerance; the simulated encoder has no scale error
# What the cell is told: the same tolerances (its rig file).
CELL_RIG = RigDescription(half_width={
    'radius_error_m': RADIUS_M, **{f'lever_arm_{i}{c}_m': LEVER_ARM_M for i in 'xyz' for c in 'xyz'},
    'time_offset_s': TIME_OFFSET_S, 'clock_error_ppm': CLOCK_PPM,
    **{f'block_angle_{k}_rad': BLOCK_ANGLE_RAD for k in 'xyz'}, 'tilt_x_rad': TILT_MAX_RAD,
    'tilt_y_rad': TILT_MAX_RAD, 'encoder_rate': ENCODER_RATE},
    source='bench/rig_honesty.py (the drawn tolerances)')
NORMAL_GRAVITY_U_MPS2 = 0.0005
UNSURVEYED = Site(gravity_mps2=9.80665, gravity_uncertainty_mps2=0.026, how='unsurveyed (config/site.yaml)')
GROUPS = {'misalign': slice(0, 6), 'scale': slice(6, 9), 'bias': slice(9, 12)}


IMPERFECTIONS = ('radius', 'lever_arms', 'block', 'tilt', 'time_offset', 'clock', 'gravity')


def draw(seed: int, *, spec, base_rig, site_mode: str, leave_out: tuple[str, ...] = ()):
    """The seed's rig (true values), sensor truth and the site the cell is told.

    ``leave_out``: imperfections (IMPERFECTIONS) drawn but not applied, to see what each does; the
    draws are the same, so a run with one left out differs from the full one by that one alone.
    """
    rng = np.random.default_rng(seed)
    u = lambda half, n=None: rng.uniform(-half, half, n)  # noqa: E731
    on = {name: name not in leave_out for name in IMPERFECTIONS}
    arms = u(LEVER_ARM_M, (3, 3)) * on['lever_arms']
    radius = float(u(RADIUS_M)) * on['radius']
    block = tuple(float(v) * on['block'] for v in u(BLOCK_ANGLE_RAD, 3))
    tilt, azimuth = float(rng.uniform(0.0, TILT_MAX_RAD)) * on['tilt'], float(rng.uniform(0.0, 2.0 * math.pi))
    geometry = replace(base_rig.geometry, radius_error_m=radius,
                       lever_arms_m=LeverArmsConfig(x=tuple(arms[0]), y=tuple(arms[1]), z=tuple(arms[2])),
                       block_angle_error_rad=block, tilt_rad=tilt, tilt_azimuth_rad=azimuth)
    imu = replace(base_rig.imu, time_offset_s=float(u(TIME_OFFSET_S)) * on['time_offset'],
                  clock_error_ppm=float(u(CLOCK_PPM)) * on['clock'])
    g_true = float(rng.uniform(*G_RANGE_MPS2)) if on['gravity'] else base_rig.site.gravity_mps2
    rig = replace(base_rig, geometry=geometry, imu=imu, site=replace(base_rig.site, gravity_mps2=g_true))
    state = nominal_state() + rng.uniform(-1.0, 1.0, N_PARAMETERS) * spec.limits()
    density = spec.noise_density_mps2_per_sqrt_hz * 2.0 ** rng.uniform(-1.0, 1.0)
    truth = SensorTruth(state=state, noise_density_mps2_per_sqrt_hz=density, bandwidth_hz=spec.bandwidth_hz)
    if site_mode == 'surveyed':
        site = Site(gravity_mps2=g_true + float(rng.normal(0.0, NORMAL_GRAVITY_U_MPS2)),
                    gravity_uncertainty_mps2=NORMAL_GRAVITY_U_MPS2, how='normal gravity (drawn anomaly)')
    else:
        site = UNSURVEYED
    return rig, truth, site


def one_run(job: tuple[str, int, str, float, tuple[str, ...]]) -> dict:
    plan_name, seed, site_mode, rate_hz, leave_out = job
    spec = load_spec(SPEC_FILE)
    plan = load_plan(PLANS[plan_name])
    base = load_rig_config(SIM_RIG_FILE)
    base = replace(base, imu=replace(base.imu, sample_rate_hz=rate_hz))
    rig, truth, site = draw(seed, spec=spec, base_rig=base, site_mode=site_mode, leave_out=leave_out)
    started = time.perf_counter()
    run = run_offline(plan, config=rig, truth=truth, seed=seed, gravity_mps2=site.gravity_mps2)
    twelve = run.calibrate(spec=spec, plan=plan)
    extended = run.calibrate(spec=spec, plan=plan, rig=CELL_RIG, site=site)
    assert extended.extended is not None
    e12 = twelve.estimate.state - truth.state
    ext = extended.extended
    e_ext = ext.sensor_state - truth.state
    return {'plan': plan_name, 'seed': seed, 'site': site_mode, 'rate_hz': rate_hz,
            'e12': e12.tolist(), 's12': twelve.estimate.sigma.tolist(),
            'e_ext': e_ext.tolist(), 'u_a': ext.statistical_sigma[:N_PARAMETERS].tolist(),
            'u_c': ext.combined_sigma[:N_PARAMETERS].tolist(),
            'verdict12': twelve.calibration.verdict, 'verdict_ext': extended.calibration.verdict,
            'seconds': time.perf_counter() - started}


def _stats(errors: np.ndarray, sigmas: np.ndarray) -> dict:
    z = errors / sigmas
    mean = z.mean(axis=0)
    se = z.std(axis=0, ddof=1) / math.sqrt(len(z)) if len(z) > 1 else np.full(z.shape[1], math.nan)
    worst = int(np.nanargmax(np.abs(mean / se))) if len(z) > 1 else 0
    per_param_2s = (np.abs(z) <= 2.0).mean(axis=0)
    return {'cov1': float((np.abs(z) <= 1.0).mean()), 'cov2': float((np.abs(z) <= 2.0).mean()),
            'chi2': float((z ** 2).mean()), 'worst_name': PARAMETER_NAMES[worst],
            'worst_t': float(mean[worst] / se[worst]) if len(z) > 1 else math.nan,
            'min_param_cov2': float(per_param_2s.min()), 'min_param_name': PARAMETER_NAMES[int(per_param_2s.argmin())],
            'max_abs_z': float(np.abs(z).max())}


def summarise(rows: list[dict]) -> list[str]:
    spec = load_spec(SPEC_FILE)
    target = spec.limits() / 10.0
    lines = ['| plan | rate | site | runs | model | 2σ coverage | 1σ | mean (e/u)² | worst param 2σ cov | '
             'largest mean e/u | max abs e/u | median u / (spec/10): misalign, scale, bias | verdicts |',
             '|---|---:|---|---:|---|---:|---:|---:|---|---|---:|---|---|']
    keys = sorted({(r['plan'], r['rate_hz'], r['site']) for r in rows})
    for plan, rate, site in keys:
        group = [r for r in rows if (r['plan'], r['rate_hz'], r['site']) == (plan, rate, site)]
        for model, e_key, s_key, v_key in (('12-state', 'e12', 's12', 'verdict12'),
                                           ('extended', 'e_ext', 'u_c', 'verdict_ext')):
            errors = np.array([r[e_key] for r in group])
            sigmas = np.array([r[s_key] for r in group])
            st = _stats(errors, sigmas)
            median_ratio = np.median(sigmas / target, axis=0)
            ratios = ', '.join(f'{np.max(median_ratio[sl]):.2g}' for sl in GROUPS.values())
            verdicts = {}
            for r in group:
                verdicts[r[v_key]] = verdicts.get(r[v_key], 0) + 1
            lines.append(f'| {plan} | {rate:g} Hz | {site} | {len(group)} | {model} | {100 * st["cov2"]:.1f} % | '
                         f'{100 * st["cov1"]:.1f} % | {st["chi2"]:.3g} | {st["min_param_name"]} '
                         f'{100 * st["min_param_cov2"]:.0f} % | {st["worst_name"]} {st["worst_t"]:+.1f} s.e. | '
                         f'{st["max_abs_z"]:.3g} | {ratios} | '
                         + ', '.join(f'{k} {v}' for k, v in sorted(verdicts.items())) + ' |')
    return lines


def per_parameter_lines(rows: list[dict]) -> list[str]:
    lines = ['| plan | ' + ' | '.join(PARAMETER_NAMES) + ' |', '|---|' + '---:|' * N_PARAMETERS]
    for plan in sorted({r['plan'] for r in rows}):
        group = [r for r in rows if r['plan'] == plan]
        z = np.array([r['e_ext'] for r in group]) / np.array([r['u_c'] for r in group])
        lines.append(f'| {plan} | ' + ' | '.join(f'{v:.2f}' for v in (z ** 2).mean(axis=0)) + ' |')
    return lines


def _git_head() -> str:
    try:
        return subprocess.run(['git', '-C', str(REPO), 'rev-parse', '--short', 'HEAD'], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'


def write_section(text: str, path: Path) -> None:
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
    p.add_argument('--seeds', type=int, default=50, help='seeds per plan and site (default 50)')
    p.add_argument('--first-seed', type=int, default=1000)
    p.add_argument('--plans', nargs='+', default=['default', 'rig'], choices=list(PLANS))
    p.add_argument('--sites', nargs='+', default=['surveyed'], choices=['surveyed', 'unsurveyed'])
    p.add_argument('--rate-hz', type=float, default=None,
                   help="the simulated IMU rate (default: the simulator's rig file's)")
    p.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument('--no-write', action='store_true', help='print, do not write bench/RESULTS.md')
    p.add_argument('--leave-out', nargs='+', default=[], choices=IMPERFECTIONS,
                   help='draw these imperfections but do not apply them (what each does); implies --no-write')
    p.add_argument('--rows', type=Path, default=None, help='also write every run\'s errors and u here (JSON)')
    args = p.parse_args(argv)
    if args.seeds < 2:
        p.error('--seeds must be at least 2 (a mean needs its standard error)')
    leave_out = tuple(args.leave_out)
    if args.rate_hz is None:
        args.rate_hz = load_rig_config(SIM_RIG_FILE).imu.sample_rate_hz
    jobs = [(plan, args.first_seed + k, site, args.rate_hz, leave_out)
            for plan in args.plans for site in args.sites for k in range(args.seeds)]
    started = time.perf_counter()
    with multiprocessing.get_context('spawn').Pool(args.jobs) as pool:
        rows = []
        for k, row in enumerate(pool.imap_unordered(one_run, jobs), 1):
            rows.append(row)
            print(f'[{k}/{len(jobs)}] {row["plan"]} seed {row["seed"]} {row["site"]}: 12-state max |e|/σ '
                  f'{np.max(np.abs(np.array(row["e12"]) / row["s12"])):.1f}, extended max |e|/u_c '
                  f'{np.max(np.abs(np.array(row["e_ext"]) / row["u_c"])):.2f} ({row["seconds"]:.0f} s)', flush=True)
    wall = time.perf_counter() - started
    command = 'python bench/rig_honesty.py ' + shlex.join(argv if argv is not None else sys.argv[1:])
    if args.rows is not None:
        args.rows.write_text(json.dumps(rows))
    table = summarise(rows)
    per_parameter = per_parameter_lines(rows)
    text = '\n'.join([
        SECTION, '',
        f'Measured {dt.date.today().isoformat()} at {_git_head()}, `{command.strip()}`, {wall / 60:.1f} min wall on '
        f'{os.cpu_count()} cores. Seeds {args.first_seed}…{args.first_seed + args.seeds - 1}; rig errors drawn '
        f'uniformly: radius ±{RADIUS_M * 1e3:g} mm, lever arms ±{LEVER_ARM_M * 1e3:g} mm per component, block '
        f'angles ±{math.degrees(BLOCK_ANGLE_RAD):g}°, tilt 0…{TILT_MAX_RAD:g} rad, time offset '
        f'±{TIME_OFFSET_S * 1e3:g} ms, clock ±{CLOCK_PPM:g} ppm, g {G_RANGE_MPS2[0]}…{G_RANGE_MPS2[1]} m/s²; the '
        'cell told the same tolerances; the sensor truth within ±1× spec. u is σ for the 12-state model and '
        'u_c for the extended one; honest: 2σ coverage 95.4 %, mean (e/u)² 1.', '',
        *table, '', 'Mean (e/u)² per parameter, extended model:', '', *per_parameter, ''])
    if leave_out:
        text = text.replace(SECTION, f'{SECTION} (left out: {", ".join(leave_out)})', 1)
    print(text)
    if not args.no_write and not leave_out:
        write_section(text, RESULTS)
    return 0


if __name__ == '__main__':
    sys.exit(main())
