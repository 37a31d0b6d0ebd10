#!/usr/bin/env python3
"""Estimator accuracy: is the reported 1σ honest, is it the best possible, and how short can a run be?

Every run goes through the real simulated pipeline (calib_rig.sim.offline):
plan → the motor command node's commands → SimulatedRig fast mode (table
dynamics with the speed loop's lag, 19-bit encoder, 14-bit IMU with injected
errors and noise) → the encoder fit of the input-acceleration model at each
IMU stamp → pairs → core.calibration.calibrate (static-hold noise estimate,
12-state filter, observability). Over many seeds and several truth files it
measures, per plan and truth:

- coverage: the fraction of parameters with |error| ≤ 1σ and ≤ 2σ (68.3 % and
  95.4 % if σ is honest) and the mean of (error/σ)² (1 if honest);
- σ / CRB: each reported 1σ over the Cramér–Rao bound crb.predict gives on the
  plan's idealised trajectory, with the noise σ the estimator measured (so the
  ratio isolates the real table motion and the lost samples) and with the
  truth's σ (which adds the noise estimate's own scatter);
- diagnostics of what could bias the estimate: the noise estimate over the
  truth's σ per axis, and the errors-in-variables shift (the estimate with the
  encoder-fit reference minus the estimate with the true input, same pairs,
  same R) in units of σ;
- the shortest plan (crb.shortest_plan, by holds and by speed) whose every
  1σ reaches a tenth of its spec tolerance, and the sim runs of the shortened
  plans: do their realised σ meet the target?

    .venv/bin/python bench/estimator_accuracy.py            # ~10 min on 2 cores; writes bench/RESULTS.md
    .venv/bin/python bench/estimator_accuracy.py --quick    # ~1 min, prints only

The section '## Estimator accuracy' of bench/RESULTS.md is replaced (or
appended); the rest of the file is left as it is, re-read just before writing.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import math
import multiprocessing
import os
import platform
import resource
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import scipy

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from calib_rig.core.calibration import calibrate  # noqa: E402
from calib_rig.core.cell_config import build_cell_config  # noqa: E402
from calib_rig.core.crb import predict, shortest_plan  # noqa: E402
from calib_rig.core.node_params import DEFAULT_PARAMS_FILE, load_node_params  # noqa: E402
from calib_rig.core.parameters import N_PARAMETERS, PARAMETER_NAMES, SensorTruth, load_truth, nominal_state  # noqa: E402
from calib_rig.core.plan import Plan  # noqa: E402
from calib_rig.core.spec import load_spec  # noqa: E402
from calib_rig.sim.config import load_rig_config  # noqa: E402
from calib_rig.sim.offline import ReferenceCache, run_offline  # noqa: E402
from calib_rig.sim.sensors import imu_noise_sigma_mps2  # noqa: E402

SPEC_FILE = REPO / 'config' / 'sensors' / 'adis16400.yaml'
RIG_FILE = REPO / 'config' / 'rig' / 'sim_rig.yaml'
TRUTH_DIR = REPO / 'config' / 'truth'
PLAN_DIR = REPO / 'config' / 'plans'
RESULTS = REPO / 'bench' / 'RESULTS.md'
SECTION = '## Estimator accuracy'
TARGET_FRACTION = 0.1            # target 1σ = a tenth of each spec tolerance
FAST_RATE_HZ = 819.2             # the ADIS16400's full rate
RANDOM_TRUTH_SEED = 20260508
N_RANDOM_TRUTHS = 3
NOISELESS = 'noiseless'


# --------------------------------------------------------------------------- the cases

def random_truths(spec, *, n: int, seed: int) -> dict[str, SensorTruth]:
    """Errors uniform within ±2× the spec limits; noise density log-uniform in ½…2× the datasheet's."""
    rng = np.random.default_rng(seed)
    out = {}
    for k in range(n):
        state = nominal_state() + rng.uniform(-2.0, 2.0, N_PARAMETERS) * spec.limits()
        density = spec.noise_density_mps2_per_sqrt_hz * 2.0 ** rng.uniform(-1.0, 1.0)
        out[f'random_{chr(ord("a") + k)}'] = SensorTruth(state=state, noise_density_mps2_per_sqrt_hz=float(density),
                                                         bandwidth_hz=spec.bandwidth_hz)
    return out


@dataclasses.dataclass(frozen=True)
class Case:
    """A plan as run: the plan, the IMU rate of the rig, and where it came from."""

    key: str
    plan: Plan
    rate_hz: float
    origin: str


def build_cases(spec, rig_config, *, quick: bool) -> tuple[dict[str, Case], list[dict]]:
    # The runner's checks: each plan against this spec's range and config/cell.yaml's table limits.
    load = lambda name: build_cell_config(  # noqa: E731
        plan_file=PLAN_DIR / f'{name}.yaml', sensor_spec_file=SPEC_FILE, params_file=DEFAULT_PARAMS_FILE,
        simulated=False).plan
    base_rate = rig_config.imu.sample_rate_hz
    cases = {name: Case(name, load(name), base_rate, f'config/plans/{name}.yaml')
             for name in ('default', 'short', 'fast')}
    target = TARGET_FRACTION * spec.limits()
    shortest = []
    for name in ('default', 'short', 'fast'):
        for knob, rate in (('holds', base_rate), ('speed', base_rate), ('speed', FAST_RATE_HZ)):
            sp = shortest_plan(cases[name].plan, rate_hz=rate, noise_sigma_mps2=spec.noise_sigma_mps2,
                               target_sigma=target, knob=knob)
            shortest.append({'plan': name, 'knob': knob, 'rate_hz': rate, 'result': sp})
    # The shortened plans verified in the sim: default by speed at the cell's rate, fast by speed at 819.2 Hz.
    for entry in shortest:
        if (entry['plan'], entry['knob'], entry['rate_hz']) in (('default', 'speed', base_rate),
                                                                ('fast', 'speed', FAST_RATE_HZ)):
            sp = entry['result']
            key = f'{entry["plan"]}@{entry["rate_hz"]:g}Hz→speed×{sp.factor:.3f}'
            plan = dataclasses.replace(sp.plan, name=key)
            cases[key] = Case(key, plan, entry['rate_hz'],
                              f'crb.shortest_plan({entry["plan"]}, knob=speed, rate {entry["rate_hz"]:g} Hz)')
            entry['verified_as'] = key
    del quick
    return cases, shortest


def case_seed_offset(plan_index: int, truth_index: int) -> int:
    """Run k of plan i and truth j uses seed first_seed + k + 10000 i + 1000 j."""
    return 10_000 * plan_index + 1_000 * truth_index


# --------------------------------------------------------------------------- one run (in a worker)

_W: dict = {}


def _init_worker(spec, rig_config, cases, truths) -> None:
    _W.update(spec=spec, rig_config=rig_config, cases=cases, truths=truths, caches={})


def _run_one(task: tuple[str, str, int]) -> dict:
    case_key, truth_key, seed = task
    spec, cases, truths = _W['spec'], _W['cases'], _W['truths']
    case, truth = cases[case_key], truths[truth_key]
    rig_config = _W['rig_config']
    config = dataclasses.replace(rig_config, imu=dataclasses.replace(rig_config.imu, sample_rate_hz=case.rate_hz))
    cache = _W['caches'].setdefault(case_key, ReferenceCache())
    t0 = time.perf_counter()
    try:
        run = run_offline(case.plan, config=config, truth=truth, seed=seed, cache=cache)
        outcome = run.calibrate(spec=spec, plan=case.plan)
        # Errors in variables: the same pairs and R, with the true input instead of the encoder-fit reference.
        true_ref = dataclasses.replace(run.samples, reference_mps2=run.true_input_mps2)
        ideal = calibrate(true_ref, spec=spec, plan=None, noise_model='static').estimate
    except Exception as exc:  # a failed run is a result too: counted and shown
        return {'case': case_key, 'truth': truth_key, 'seed': seed, 'error': f'{type(exc).__name__}: {exc}'}
    est = outcome.estimate
    sigma_hat = est.noise_sigma_mps2
    crb_hat = predict(case.plan, rate_hz=case.rate_hz, noise_sigma_mps2=sigma_hat).sigma
    return {
        'case': case_key, 'truth': truth_key, 'seed': seed, 'error': None,
        'state': est.state, 'sigma': est.sigma, 'truth_state': truth.state,
        'observable': np.array([p.observable for p in outcome.calibration.parameters]),
        'rank': int(outcome.calibration.observability['rank']),
        'noise_sigma': sigma_hat, 'crb_sigma_hat': crb_hat,
        'eiv_shift': (est.state - ideal.state) / est.sigma,
        'n_pairs': len(run.samples), 'n_rest': int(np.count_nonzero(run.samples.at_rest)),
        'skipped': sum(run.skipped.values()), 'n_saturated': int(est.n_saturated),
        'data_time_s': run.data_time_s, 'total_time_s': run.total_time_s,
        'top_omega': float(run.samples.table_omega_rad_s.max()),
        'seconds': time.perf_counter() - t0,
    }


# --------------------------------------------------------------------------- statistics

def _stack(rows, key):
    return np.array([r[key] for r in rows])


def summarise(rows: list[dict], *, case: Case, truth: SensorTruth, spec) -> dict:
    ok = [r for r in rows if r['error'] is None]
    out = {'runs': len(rows), 'failed': len(rows) - len(ok), 'errors': sorted({r['error'] for r in rows if r['error']})}
    if not ok:
        return out
    state, sigma, true = _stack(ok, 'state'), _stack(ok, 'sigma'), _stack(ok, 'truth_state')
    z = (state - true) / sigma                                                  # (runs, 12)
    sigma_true = imu_noise_sigma_mps2(truth)
    crb_true = predict(case.plan, rate_hz=case.rate_hz, noise_sigma_mps2=sigma_true).sigma if sigma_true > 0 else None
    target = TARGET_FRACTION * spec.limits()
    worst_over_target = (sigma / target).max(axis=1)
    out.update({
        'rank12': float(np.mean(_stack(ok, 'rank') == N_PARAMETERS)),
        'all_observable': float(np.mean(_stack(ok, 'observable').all(axis=1))),
        'cover1': float(np.mean(np.abs(z) <= 1.0)), 'cover2': float(np.mean(np.abs(z) <= 2.0)),
        'chi2': float(np.mean(z ** 2)), 'z': z,
        'chi2_per_param': np.mean(z ** 2, axis=0), 'cover2_per_param': np.mean(np.abs(z) <= 2.0, axis=0),
        'mean_z_per_param': np.mean(z, axis=0),
        'ratio_hat': sigma / _stack(ok, 'crb_sigma_hat'),
        'ratio_true': sigma / crb_true if crb_true is not None else None,
        'noise_ratio': _stack(ok, 'noise_sigma') / sigma_true if sigma_true > 0 else None,
        'noise_sigma': _stack(ok, 'noise_sigma'), 'sigma_true': sigma_true,
        'eiv': _stack(ok, 'eiv_shift'),
        'worst_over_target': worst_over_target, 'meets_target': float(np.mean(worst_over_target <= 1.0)),
        'abs_error_over_tol': np.abs(state - true) / spec.limits(),
        'data_time_s': float(np.median(_stack(ok, 'data_time_s'))),
        'total_time_s': float(np.median(_stack(ok, 'total_time_s'))),
        'n_pairs': float(np.median(_stack(ok, 'n_pairs'))), 'n_rest': float(np.median(_stack(ok, 'n_rest'))),
        'top_omega': float(np.median(_stack(ok, 'top_omega'))),
        'skipped': int(np.sum(_stack(ok, 'skipped'))), 'saturated': int(np.sum(_stack(ok, 'n_saturated'))),
        'crb_samples': predict(case.plan, rate_hz=case.rate_hz, noise_sigma_mps2=1.0).n_samples,
        'seconds': float(np.sum(_stack(ok, 'seconds'))),
    })
    return out


def _mmm(values) -> str:
    v = np.asarray(values, dtype=float).ravel()
    return f'{v.min():.3f} / {np.median(v):.3f} / {v.max():.3f}'


def _pct(x: float) -> str:
    return f'{100.0 * x:.1f} %'


# --------------------------------------------------------------------------- the report

def machine_facts(*, load_before, load_after, cpu_s) -> list[str]:
    cpu = platform.processor() or ''
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass

    def git(*args):
        try:
            done = subprocess.run(['git', '-C', str(REPO), *args], capture_output=True, text=True, timeout=10)
            return done.stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ''

    commit = git('rev-parse', '--short', 'HEAD') or 'unknown'
    dirty = ' with uncommitted or untracked changes' if git('status', '--porcelain') else ''
    return [f'CPU: {cpu}, {os.cpu_count()} logical cores; {platform.platform()}; 1-min load average '
            f'{load_before:.1f} at the start, {load_after:.1f} at the end; {cpu_s / 60:.1f} min of CPU in all '
            f'(what an otherwise idle machine would take divided among the workers)',
            f'Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}',
            f'repository at {commit}{dirty}']


def render(*, args, argv, cases, truths, summaries, shortest, seeds, wall_s, spec, rig_config, machine) -> str:
    L = []
    add = L.append
    noisy = [t for t in truths if truths[t].noise_density_mps2_per_sqrt_hz > 0]
    add(SECTION)
    add('')
    now = dt.datetime.now(dt.UTC).isoformat(timespec='seconds')
    add(f'Written by `bench/estimator_accuracy.py` on {now}; '
        f'wall time {wall_s / 60:.1f} min with {args.jobs} worker process(es).')
    add('')
    add('```')
    add(' '.join(['.venv/bin/python', 'bench/estimator_accuracy.py', *map(shlex.quote, argv)]).strip())
    add('```')
    add('')
    for fact in machine:
        add(f'- {fact}')
    add(f'- seeds: {len(seeds)} runs per plan and noisy truth, run k of plan i and truth j (both counted from 0 in '
        f'the tables\' order) with seed {seeds[0]} + k + 10000 i + 1000 j, so every run is independent of every other; '
        f'`{NOISELESS}` has no noise to draw, so it runs once')
    nodes = load_node_params()
    add(f'- pipeline: `calib_rig.sim.offline.run_offline`: SimulatedRig fast mode driven by '
        f'`core.plan_runner.PlanRunner` (the motor command node\'s plan execution), the reference by '
        f'`core.reference.ReferenceModel` (the input-acceleration node\'s rules, encoder fit '
        f'±{nodes["reference_model"]["half_window_s"] * 1e3:g} ms), node settings from config/cell.yaml, IMU '
        f'{rig_config.imu.sample_rate_hz:g} Hz unless stated → `calibrate(noise_model="static")`; ramps limited to '
        f'{nodes["motor_command"]["max_alpha_rad_s2"]} rad/s² (the motor command node\'s limit)')
    add(f'- target 1σ: {TARGET_FRACTION:g} × tolerance = misalignment '
        f'{TARGET_FRACTION * spec.misalign_limit_rad:.2g} rad, '
        f'scale {TARGET_FRACTION * spec.scale_limit:.2g}, bias {TARGET_FRACTION * spec.bias_limit_mps2:.3g} m/s²; '
        f'CRB and shortest plans with the Appendix C σ = {spec.noise_sigma_mps2:.4f} m/s²')
    add('')
    add('Truth files: ' + ', '.join(f'`config/truth/{k}.yaml`' for k in truths if not k.startswith('random_'))
        + f'; and {sum(k.startswith("random_") for k in truths)} random ones from '
        f'`numpy.random.default_rng({RANDOM_TRUTH_SEED})` '
        '(errors uniform within ±2× the spec limits, noise density log-uniform in ½…2× the datasheet\'s):')
    add('')
    add('| truth | ' + ' | '.join(PARAMETER_NAMES) + ' | noise σ m/s² |')
    add('|---|' + '---:|' * (N_PARAMETERS + 1))
    for k, t in truths.items():
        if k.startswith('random_'):
            add(f'| {k} | ' + ' | '.join(f'{v:.4g}' for v in t.state) + f' | {imu_noise_sigma_mps2(t):.4f} |')
    add('')
    add('Plans (data time: inside legs, table running the plan; total: first leg start to last leg end, remounts '
        'included; both as realised in the sim, the table coming to rest after each leg):')
    add('')
    add('| plan | from | IMU Hz | legs | data s | total s | top ω planned / realised rad/s | pairs (CRB samples) '
        '| pairs at rest |')
    add('|---|---|---:|---:|---:|---:|---:|---:|---:|')
    for key, case in cases.items():
        s = summaries.get((key, 'default')) or next(
            (v for (c, _), v in summaries.items() if c == key and 'data_time_s' in v), {})
        if 'data_time_s' not in s:
            continue
        add(f'| {key} | {case.origin} | {case.rate_hz:g} | {len(case.plan.legs)} | {s["data_time_s"]:.1f} | '
            f'{s["total_time_s"]:.1f} | {case.plan.max_abs_omega_rad_s:.2f} / {s["top_omega"]:.2f} | '
            f'{s["n_pairs"]:.0f} ({s["crb_samples"]}) | {s["n_rest"]:.0f} |')
    add('')

    add('### Coverage and efficiency, per plan and truth')
    add('')
    add('Coverage: fraction of the 12 × runs parameters with |error| ≤ kσ (honest: 68.3 % and 95.4 %; with 600 '
        'values the 2σ fraction has a Monte Carlo SE of ~0.9 %). (e/σ)²: mean over parameters and runs (honest: 1; '
        'SE ~0.06 for 600). σ/CRB: reported 1σ over crb.predict on the plan\'s idealised trajectory, '
        'min / median / max over runs × parameters, with the noise σ the run measured (σ̂) and with the truth\'s σ. '
        'σ̂/σ: the static-hold noise estimate over the truth\'s σ (mean ± sd over runs × axes). EIV: max over runs and '
        'parameters of |estimate(encoder-fit reference) − estimate(true input)| / σ. '
        'Target: fraction of runs whose every '
        '1σ ≤ the target.')
    add('')
    add('| plan | truth | runs | rank 12 | 1σ cover | 2σ cover | (e/σ)² | σ/CRB(σ̂) | σ/CRB(σ_true) | σ̂/σ | EIV max '
        '| meets target |')
    add('|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|')
    for key in cases:
        for tk in truths:
            s = summaries.get((key, tk))
            if s is None:
                continue
            if 'cover2' not in s:
                add(f'| {key} | {tk} | {s["runs"]} | failed: {"; ".join(s["errors"])[:200]} |')
                continue
            fail = f' ({s["failed"]} failed)' if s['failed'] else ''
            nr = s['noise_ratio']
            noise = f'{nr.mean():.3f} ± {nr.std():.3f}' if nr is not None else f'σ̂ = {s["noise_sigma"].mean():.4f}'
            add(f'| {key} | {tk} | {s["runs"]}{fail} | {_pct(s["rank12"])} | {_pct(s["cover1"])} | '
                f'{_pct(s["cover2"])} | '
                f'{s["chi2"]:.3g} | {_mmm(s["ratio_hat"])} | '
                f'{_mmm(s["ratio_true"]) if s["ratio_true"] is not None else "–"} | {noise} | '
                f'{np.abs(s["eiv"]).max():.3g} | {_pct(s["meets_target"])} |')
    add('')
    add('Pooled over the noisy truths, per plan:')
    add('')
    add('| plan | runs | 1σ cover | 2σ cover | (e/σ)² | σ/CRB(σ̂) | σ/CRB(σ_true) | σ̂/σ |')
    add('|---|---:|---:|---:|---:|---:|---:|---:|')
    pooled = {}
    for key in cases:
        parts = [summaries[(key, tk)] for tk in noisy if (key, tk) in summaries and 'z' in summaries[(key, tk)]]
        if not parts:
            continue
        z = np.vstack([p['z'] for p in parts])
        rh = np.vstack([p['ratio_hat'] for p in parts])
        rt = np.vstack([p['ratio_true'] for p in parts])
        nr = np.vstack([p['noise_ratio'] for p in parts])
        pooled[key] = z
        add(f'| {key} | {len(z)} | {_pct(np.mean(np.abs(z) <= 1))} | {_pct(np.mean(np.abs(z) <= 2))} | '
            f'{np.mean(z ** 2):.3f} | {_mmm(rh)} | {_mmm(rt)} | {nr.mean():.3f} ± {nr.std():.3f} |')
    add('')
    add('Per parameter, pooled over the noisy truths: mean (e/σ)² (honest: 1, SE ≈ √(2/n)), then mean e/σ (honest: 0, '
        'SE ≈ 1/√n) — a bias would show in the second:')
    add('')
    add('| plan | n | ' + ' | '.join(PARAMETER_NAMES) + ' |')
    add('|---|---:|' + '---:|' * N_PARAMETERS)
    for key, z in pooled.items():
        add(f'| {key} (e/σ)² | {len(z)} | ' + ' | '.join(f'{v:.2f}' for v in np.mean(z ** 2, axis=0)) + ' |')
        add(f'| {key} mean e/σ | {len(z)} | ' + ' | '.join(f'{v:+.2f}' for v in np.mean(z, axis=0)) + ' |')
    add('')
    if any((k, NOISELESS) in summaries for k in cases):
        add(f'`{NOISELESS}` (no noise: every reading is the 14-bit quantised M a − β). '
            'The static holds then measure only '
            'the quantisation that happens to flicker at rest, so σ̂ is far below the quantisation error the moving '
            'samples carry (LSB 0.0327 m/s², ±LSB/2 systematic while the input is constant): e/σ is meaningless. '
            'The absolute errors stay far inside the tolerances:')
        zero = [key for key in cases if (key, NOISELESS) in summaries and 'noise_sigma' in summaries[(key, NOISELESS)]
                and summaries[(key, NOISELESS)]['noise_sigma'].min() < 1e-6]
        if zero:
            add('')
            add(f'On {", ".join(zero)} every rest reading of an axis was the same count, σ̂ came out as ~1e-13 m/s² '
                'and `calibrate` went on with it (R ≈ 0): it reported σ some 1e12 times too small instead of refusing. '
                'A stuck axis on a real cell would do the same (see the report to the lead).')
        add('')
        add('| plan | σ̂ m/s² (x, y, z) | max abs(e)/σ | max abs(error) / tolerance '
            '| max abs(error) / σ of the default truth\'s runs |')
        add('|---|---|---:|---:|---:|')
        for key in cases:
            s = summaries.get((key, NOISELESS))
            if s is None or 'z' not in s:
                continue
            add(f'| {key} | {", ".join(f"{v:.4f}" for v in s["noise_sigma"][0])} | {np.abs(s["z"]).max():.1f} | '
                f'{s["abs_error_over_tol"].max():.4f} | {s.get("error_over_default_sigma", "–")} |')
        add('')

    realised = {}
    for key in cases:
        parts = [summaries[(key, tk)] for tk in truths
                 if (key, tk) in summaries and 'z' in summaries[(key, tk)]
                 and abs(truths[tk].noise_density_mps2_per_sqrt_hz - spec.noise_density_mps2_per_sqrt_hz) < 1e-4]
        if parts:
            realised[key] = np.concatenate([p['worst_over_target'] for p in parts])

    add('### Shortest plan reaching the target (crb.shortest_plan)')
    add('')
    add('Factor: the holds (static ones kept ≥ 2 s, shortest_plan\'s default) or every speed scaled by it; '
        'data = total − remounts. Reached: the CRB meets the target at the factor found.')
    add('')
    add('| plan | knob | IMU Hz | factor | top ω rad/s | data s | total s | reached | worst CRB σ/target '
        '| verified in the sim as |')
    add('|---|---|---:|---:|---:|---:|---:|---|---:|---|')
    for entry in shortest:
        sp = entry['result']
        ratio = (sp.prediction.sigma / (TARGET_FRACTION * spec.limits())).max()
        data = sp.plan.duration_s - sp.plan.remount_s * (len(sp.plan.legs) - 1)
        add(f'| {entry["plan"]} | {entry["knob"]} | {entry["rate_hz"]:g} | {sp.factor:.3f} | '
            f'{sp.plan.max_abs_omega_rad_s:.2f} | {data:.1f} | '
            f'{sp.plan.duration_s:.1f} | {"yes" if sp.reached else "no"} | '
            f'{ratio:.3f} | {entry.get("verified_as", "")} |')
    add('')
    add('Realised 1σ of the sim runs against the target (worst parameter per run, truths with the datasheet noise):')
    add('')
    add('| plan | runs | worst σ/target median | max | runs meeting the target |')
    add('|---|---:|---:|---:|---:|')
    for key, w in realised.items():
        add(f'| {key} | {len(w)} | {np.median(w):.3f} | {w.max():.3f} | {_pct(np.mean(w <= 1.0))} |')
    add('')
    L.extend(findings(pooled=pooled, summaries=summaries, cases=cases, truths=truths, noisy=noisy,
                      shortest=shortest, realised=realised, rate_hz=rig_config.imu.sample_rate_hz,
                      target=TARGET_FRACTION * spec.limits()))
    return '\n'.join(L) + '\n'


def findings(*, pooled, summaries, cases, truths, noisy, shortest, realised, rate_hz, target) -> list[str]:
    """The numbers against the aims, computed (so a re-run keeps the text true)."""
    L = ['### Against the aims', '']
    cover2 = {k: float(np.mean(np.abs(z) <= 2)) for k, z in pooled.items()}
    chi2 = {k: float(np.mean(z ** 2)) for k, z in pooled.items()}
    n = min(len(z) for z in pooled.values()) * N_PARAMETERS
    se = math.sqrt(0.954 * 0.046 / n)
    L.append(f'- Calibrated uncertainty (aim ~95 %): 2σ coverage per plan, pooled over the {len(noisy)} noisy truths, '
             f'{_pct(min(cover2.values()))} … {_pct(max(cover2.values()))} (binomial SE {100 * se:.1f} % each, '
             f'counting the 12 parameters of a run as independent); '
             f'mean (e/σ)² {min(chi2.values()):.3f} … {max(chi2.values()):.3f} (aim 1, SE ≈ {math.sqrt(2 / n):.3f}).')
    parts = [s for (k, t), s in summaries.items() if t in noisy and 'ratio_hat' in s]
    hat = np.concatenate([s['ratio_hat'].ravel() for s in parts])
    true = np.concatenate([s['ratio_true'].ravel() for s in parts])
    L.append(f'- Efficiency (aim σ/CRB within 5 %): with the run\'s own σ̂, σ/CRB spans '
             f'{hat.min():.3f} … {hat.max():.3f} '
             f'over every run and parameter; the excess over 1 is the real table against the idealised one (the speed '
             f'loop lags a ramp by α·τ = 0.24 rad/s, so a short ramp peaks below its planned top speed — see the plans '
             f'table). Against the truth\'s σ the ratio spans {true.min():.3f} … {true.max():.3f}, '
             f'{_pct(np.mean(np.abs(true - 1) <= 0.05))} of values within 5 %: the rest is the static-hold noise '
             f'estimate\'s own scatter (sd ≈ 1/√(2 N_rest) per axis), largest for the plans with the least '
             f'time at rest.')
    eiv = max(np.abs(s['eiv']).max() for s in parts)
    eiv_mean = max(np.abs(s['eiv'].mean(axis=0)).max() for s in parts)
    noise = np.concatenate([s['noise_ratio'].ravel() for s in parts])
    worst_bias = max(((k, PARAMETER_NAMES[int(np.argmax(np.abs(z.mean(axis=0))))], float(np.abs(z.mean(axis=0)).max()),
                       float(np.abs(z.mean(axis=0)).max() * math.sqrt(len(z)))) for k, z in pooled.items()),
                     key=lambda item: item[3])
    t_bias = np.concatenate([np.abs(z.mean(axis=0)) * math.sqrt(len(z)) for z in pooled.values()])
    L.append(f'- Bias sources checked: errors in variables (the encoder-fit reference instead of the true input; '
             f'the same reference error in every run of a plan, so a bias, not noise) move estimates by '
             f'{eiv_mean:.3f} σ on average at most, {eiv:.3f} σ in the worst run; the static-hold noise estimate '
             f'averages {noise.mean():.4f} × the true σ (sd {noise.std():.3f}). Mean e/σ per parameter: '
             f'{np.count_nonzero(t_bias > 2)} of {len(t_bias)} parameter-plan pairs beyond 2 SE '
             f'({0.046 * len(t_bias):.1f} expected by chance), the largest {worst_bias[2]:.3f} '
             f'({worst_bias[1]} in {worst_bias[0]}, {worst_bias[3]:.1f} SE).')
    for entry in shortest:
        sp = entry['result']
        entry['data_s'] = sp.plan.duration_s - sp.plan.remount_s * (len(sp.plan.legs) - 1)
    at_rate = [e for e in shortest if e['rate_hz'] == rate_hz and e['result'].reached]
    fastest = min(at_rate, key=lambda e: e['data_s'])
    fastest_819 = min((e for e in shortest if e['rate_hz'] == FAST_RATE_HZ and e['result'].reached),
                      key=lambda e: e['data_s'])
    L.append(f'- Duration (aim: every 1σ ≤ a tenth of its tolerance in under 20 s of data): at {rate_hz:g} Hz the '
             f'shortest plan found is {fastest["plan"]} by {fastest["knob"]}, {fastest["data_s"]:.1f} s of data '
             f'({fastest["result"].plan.duration_s:.1f} s with the remount); at {FAST_RATE_HZ:g} Hz '
             f'{fastest_819["plan"]} by {fastest_819["knob"]}, {fastest_819["data_s"]:.1f} s '
             f'({fastest_819["result"].plan.duration_s:.1f} s). The thesis used 20–25 s of data for a result with '
             f'three unobservable directions.')
    for entry in shortest:
        key = entry.get('verified_as')
        if key and key in realised:
            w = realised[key]
            crb_worst = (entry['result'].prediction.sigma / target).max()
            L.append(f'- Verified in the sim: {key} (CRB worst σ/target {crb_worst:.3f}) '
                     f'realises a worst σ/target of {np.median(w):.3f} in the median run; {_pct(np.mean(w <= 1))} of '
                     f'runs meet the target.')
    L.append('')
    return L


def write_section(path: Path, text: str) -> None:
    """Replace this script's section in ``path`` (or append it); everything else is kept as read just now."""
    current = path.read_text() if path.exists() else '# Benchmarks\n'
    lines = current.splitlines(keepends=True)
    start = next((i for i, line in enumerate(lines) if line.rstrip('\n') == SECTION), None)
    if start is None:
        new = current.rstrip('\n') + '\n\n' + text
    else:
        end = next((j for j in range(start + 1, len(lines)) if lines[j].startswith('## ')), len(lines))
        tail = ''.join(lines[end:])
        new = ''.join(lines[:start]) + text + ('\n' + tail if tail else '')
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    tmp.write_text(new)
    os.replace(tmp, path)


# --------------------------------------------------------------------------- main

def _cpu_s() -> float:
    """User + system CPU of this process and its finished children (the pool's workers)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seeds', type=int, default=50, help='seeds per plan and noisy truth (default 50)')
    p.add_argument('--first-seed', type=int, default=1)
    p.add_argument('--quick', action='store_true', help='3 seeds, two truths: about a minute; prints, writes nothing')
    p.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1), help='worker processes (default 2)')
    p.add_argument('--results', type=Path, default=RESULTS, help='the Markdown file to write the section into')
    p.add_argument('--no-write', action='store_true', help='print the section instead of writing it')
    args = p.parse_args(argv)
    n_seeds = 3 if args.quick else args.seeds
    seeds = list(range(args.first_seed, args.first_seed + n_seeds))

    spec = load_spec(SPEC_FILE)
    rig_config = load_rig_config(RIG_FILE)
    truths = {path.stem: load_truth(path) for path in sorted(TRUTH_DIR.glob('*.yaml'))}
    truths.update(random_truths(spec, n=N_RANDOM_TRUTHS, seed=RANDOM_TRUTH_SEED))
    if args.quick:
        truths = {k: truths[k] for k in ('default', NOISELESS, 'random_a')}
    cases, shortest = build_cases(spec, rig_config, quick=args.quick)

    tasks = []
    for i, key in enumerate(cases):
        for j, (tk, truth) in enumerate(truths.items()):
            # Seeds of their own per plan and truth, so that pooled rows are independent runs.
            offset = case_seed_offset(i, j)
            for seed in (seeds if truth.noise_density_mps2_per_sqrt_hz > 0 else seeds[:1]):
                tasks.append((key, tk, seed + offset))
    print(f'{len(tasks)} runs: {len(cases)} plans × {len(truths)} truths × {len(seeds)} seeds, {args.jobs} workers',
          file=sys.stderr)
    t0 = time.perf_counter()
    load_before = os.getloadavg()[0]
    cpu0 = _cpu_s()
    rows = []
    init = (spec, rig_config, cases, truths)
    if args.jobs > 1:
        with multiprocessing.get_context('fork').Pool(args.jobs, initializer=_init_worker, initargs=init) as pool:
            # Tasks of one plan together, so each worker's reference cache is hit.
            for i, row in enumerate(pool.imap_unordered(_run_one, tasks, chunksize=4)):
                rows.append(row)
                if (i + 1) % 50 == 0:
                    print(f'  {i + 1}/{len(tasks)} runs, {time.perf_counter() - t0:.0f} s', file=sys.stderr)
    else:
        _init_worker(*init)
        rows = [_run_one(task) for task in tasks]
    wall_s = time.perf_counter() - t0
    machine = machine_facts(load_before=load_before, load_after=os.getloadavg()[0], cpu_s=_cpu_s() - cpu0)

    summaries = {}
    for key, case in cases.items():
        for tk, truth in truths.items():
            group = [r for r in rows if r['case'] == key and r['truth'] == tk]
            if group:
                summaries[(key, tk)] = summarise(group, case=case, truth=truth, spec=spec)
    # The noiseless runs' absolute errors in units of the default truth's σ (same plan): the quantisation floor.
    for key in cases:
        s, ref = summaries.get((key, NOISELESS)), summaries.get((key, 'default'))
        if s and ref and 'z' in s and 'z' in ref:
            ok = [r for r in rows if r['case'] == key and r['truth'] == 'default' and r['error'] is None]
            sigma_default = np.median(_stack(ok, 'sigma'), axis=0)
            noiseless_rows = [r for r in rows if r['case'] == key and r['truth'] == NOISELESS and r['error'] is None]
            err = np.abs(_stack(noiseless_rows, 'state') - _stack(noiseless_rows, 'truth_state'))
            s['error_over_default_sigma'] = f'{(err / sigma_default).max():.2f}'
    text = render(args=args, argv=argv, cases=cases, truths=truths, summaries=summaries, shortest=shortest,
                  seeds=seeds, wall_s=wall_s, spec=spec, rig_config=rig_config, machine=machine)
    failed = [r for r in rows if r['error']]
    for r in failed[:10]:
        print(f'FAILED {r["case"]} {r["truth"]} seed {r["seed"]}: {r["error"]}', file=sys.stderr)
    if args.quick or args.no_write:
        print(text)
    else:
        write_section(args.results, text)
        print(text)
        print(f'wrote the section "{SECTION}" of {args.results}', file=sys.stderr)
    return 1 if failed and len(failed) == len(rows) else 0


if __name__ == '__main__':
    sys.exit(main())
