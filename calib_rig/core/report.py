"""The human report of a run: report.md (Table 4.2 style) and PNG plots.

    write_report(out_dir=..., calibration=..., spec=..., plan=..., series=..., crb=...)

writes ``report.md`` and, when the time series are given, ``inputs.png``
(reference input vs measured output per axis), ``convergence.png`` (each
estimate with its ±1σ band, truth dashed in simulation) and
``innovations.png`` (y = z − H x⁻ with ±2√S). Matplotlib is used through its
object API on the Agg canvas: no display, no global pyplot state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from calib_rig.core.crb import CrbPrediction
from calib_rig.core.estimator import BatchHistory
from calib_rig.core.parameters import PARAMETER_NAMES, PARAMETER_UNITS, SIGN_CONVENTION
from calib_rig.core.plan import Plan
from calib_rig.core.results import CORRECTION_EQUATION, CalibrationResult
from calib_rig.core.spec import SensorSpec

_MAX_PLOT_POINTS = 20_000


@dataclass(frozen=True, kw_only=True, eq=False)
class RunSeries:
    """What the plots need: the paired samples and, optionally, the filter's history."""

    time_s: npt.NDArray[np.float64]          # (N,)
    reference_mps2: npt.NDArray[np.float64]  # (N, 3)
    measured_mps2: npt.NDArray[np.float64]   # (N, 3)
    history: BatchHistory | None = None   # indices refer to the N samples above


def _fmt(value: float | None, digits: int = 6) -> str:
    return '—' if value is None else f'{value:.{digits}g}'


def _markdown(calibration: CalibrationResult, spec: SensorSpec, plan: Plan | None, crb: CrbPrediction | None,
              plots: Sequence[str]) -> str:
    lines = [f'# Calibration report: {calibration.sensor}', '']
    if plan is not None:
        lines += [f'Plan **{plan.name}**: {len(plan.legs)} leg(s), {plan.duration_s:.1f} s, radius {plan.radius_m} m.',
                  '']
        lines += ['| leg | φ (deg) | ψ (deg) | θ (deg) | duration (s) |', '|---|---|---|---|---|']
        lines += [f'| {leg.name} | {leg.mounting.phi_deg:.4g} | {leg.mounting.psi_deg:.4g} | '
                  f'{leg.mounting.theta_deg:.4g} | {leg.duration_s:.1f} |' for leg in plan.legs]
        lines.append('')
    lines += [f'**Verdict: {calibration.verdict.upper()}** against the {spec.name} specification '
              f'(2σ interval rule; see calibration.yaml).', '',
              f'Model: `{SIGN_CONVENTION}`', '']
    sim = calibration.simulation
    header = '| parameter | unit | value | 1σ | spec | verdict |'
    rule = '|---|---|---|---|---|---|'
    if crb is not None:
        header, rule = header + ' predicted 1σ |', rule + '---|'
    if sim is not None:
        header, rule = header + ' truth | error | error/σ |', rule + '---|---|---|'
    lines += [header, rule]
    for k, p in enumerate(calibration.parameters):
        verdict = calibration.parameter_verdicts.get(p.name, {})
        nominal, limit = verdict.get('nominal', spec.nominal()[k]), verdict.get('limit', spec.limits()[k])
        row = (f'| {p.name} | {PARAMETER_UNITS[p.name]} | {_fmt(p.value)} | {_fmt(p.sigma, 3)} | '
               f'{nominal:g} ± {limit:g} | {verdict.get("verdict", "—")} |')
        if crb is not None:
            row += f' {crb.sigma[k]:.3g} |'
        if sim is not None:
            error = sim['error'][p.name]
            row += f' {sim["truth"][p.name]:.6g} | {_fmt(error["error"], 3)} | {_fmt(error["error_over_sigma"], 3)} |'
        lines.append(row)
    lines.append('')
    obs = calibration.observability
    lines += ['## Observability', '',
              f'Rank {obs.get("rank")} of {obs.get("n_parameters", 12)} (relative tolerance {obs.get("rank_rtol")}), '
              f'condition number {_fmt(obs.get("condition_number"), 4)}.', '']
    if obs.get('unobservable_directions'):
        lines += ['The data cannot distinguish x from x + t·d for these directions d; the parameters they involve '
                  'are reported as null:', '']
        lines += [f'- `{d}`' for d in obs['unobservable_directions']]
        lines.append('')
    if obs.get('advice'):
        lines += ['Advice:', ''] + [f'- {a}' for a in obs['advice']] + ['']
    lines += ['## Correction', '']
    if calibration.correction is not None:
        c = calibration.correction
        lines += [f'Apply to a raw reading z (m/s²): **{CORRECTION_EQUATION}**', '', '```',
                  'M^-1 =', *('  [' + ', '.join(f'{v: .9f}' for v in row) + ']' for row in c.m_inverse),
                  'beta (m/s^2) = [' + ', '.join(f'{v: .6f}' for v in c.beta_mps2) + ']', '```', '']
    else:
        lines += ['No correction: not all 12 parameters are determined by this run.', '']
    est = calibration.estimator
    if est:
        lines += ['## Estimator', '',
                  f'{est.get("n_samples_used")} samples used, {est.get("n_saturated")} saturated and rejected; '
                  f'noise σ {", ".join(f"{s:.4g}" for s in est.get("noise_sigma_mps2", []))} m/s².', '']
    if plots:
        lines += ['## Plots', ''] + [f'![{name}]({name})' for name in plots] + ['']
    return '\n'.join(lines)


def _decimate(n: int) -> slice:
    return slice(None, None, max(1, n // _MAX_PLOT_POINTS))


def plot_inputs(series: RunSeries, path: Path) -> Path:
    fig = Figure(figsize=(10, 7), constrained_layout=True)
    FigureCanvasAgg(fig)
    step = _decimate(len(series.time_s))
    for i, axis in enumerate('xyz'):
        ax = fig.add_subplot(3, 1, i + 1)
        ax.plot(series.time_s[step], series.measured_mps2[step, i], lw=0.5, color='tab:orange', label='measured z')
        ax.plot(series.time_s[step], series.reference_mps2[step, i], lw=1.0, color='tab:blue', label='reference a')
        ax.set_ylabel(f'{axis} (m/s²)')
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(loc='upper right')
    ax.set_xlabel('time (s)')
    fig.suptitle('Sensor-frame input and measured output')
    fig.savefig(path, dpi=110)
    return path


def plot_convergence(series: RunSeries, path: Path, *, truth: Sequence[float] | None = None) -> Path:
    history = series.history
    assert history is not None, 'plot_convergence needs the filter history (RunSeries.history)'
    t = series.time_s[history.sample_index]
    fig = Figure(figsize=(13, 9), constrained_layout=True)
    FigureCanvasAgg(fig)
    for k, name in enumerate(PARAMETER_NAMES):
        ax = fig.add_subplot(4, 3, k + 1)
        x, s = history.state[:, k], history.sigma[:, k]
        ax.fill_between(t, x - s, x + s, color='tab:blue', alpha=0.25, lw=0)
        ax.plot(t, x, color='tab:blue', lw=1.0)
        if truth is not None:
            ax.axhline(truth[k], color='k', ls='--', lw=0.8)
        # Zoom on the converged part: the prior band is 10³ times wider.
        span = 25.0 * s[-1] + (abs(truth[k] - x[-1]) * 1.5 if truth is not None else 0.0)
        ax.set_ylim(x[-1] - span, x[-1] + span)
        ax.set_title(f'{name} ({PARAMETER_UNITS[name]})', fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle('Estimates with ±1σ' + (' (truth dashed)' if truth is not None else ''))
    fig.savefig(path, dpi=100)
    return path


def plot_innovations(series: RunSeries, path: Path) -> Path:
    history = series.history
    assert history is not None, 'plot_innovations needs the filter history (RunSeries.history)'
    t = series.time_s[history.innovation_sample_index]
    fig = Figure(figsize=(10, 7), constrained_layout=True)
    FigureCanvasAgg(fig)
    for i, axis in enumerate('xyz'):
        ax = fig.add_subplot(3, 1, i + 1)
        band = 2.0 * history.innovation_sigma_mps2[:, i]
        ax.fill_between(t, -band, band, color='tab:gray', alpha=0.3, lw=0, label='±2√S')
        ax.plot(t, history.innovation_mps2[:, i], '.', ms=1.5, color='tab:red', label='innovation')
        ax.set_ylabel(f'{axis} (m/s²)')
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(loc='upper right')
    ax.set_xlabel('time (s)')
    fig.suptitle('Innovations y = z − H x⁻')
    fig.savefig(path, dpi=110)
    return path


def write_report(*, out_dir: str | Path, calibration: CalibrationResult, spec: SensorSpec, plan: Plan | None = None,
                 series: RunSeries | None = None, crb: CrbPrediction | None = None) -> Path:
    """report.md plus the plots the data allow; returns the path of report.md."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plots: list[str] = []
    if series is not None:
        plots.append(plot_inputs(series, out / 'inputs.png').name)
        if series.history is not None and len(series.history.sample_index):
            truth = None
            if calibration.simulation is not None:
                truth = [calibration.simulation['truth'][n] for n in PARAMETER_NAMES]
            plots.append(plot_convergence(series, out / 'convergence.png', truth=truth).name)
            plots.append(plot_innovations(series, out / 'innovations.png').name)
    path = out / 'report.md'
    path.write_text(_markdown(calibration, spec, plan, crb, plots))
    return path
