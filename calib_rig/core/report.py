"""The human report of a run: report.md (Table 4.2 style) and PNG plots.

    write_report(out_dir=..., calibration=..., spec=..., plan=..., series=..., crb=...)

writes ``report.md`` and, when the time series are given:

- ``inputs.png``: reference input a and measured output z per axis, each over a panel of
  z − a at the scale of the sensor's errors (0.1–0.4 m/s²) with the model's (M − I) a − β;
- ``residuals.png``: r = z − (M a − β) with the final estimate, per axis over time, ±1σ and
  ±3σ of the noise estimate and the mean over 0.5 s bins (structure there is a model error);
- ``residual_histogram.png``: r per axis against the expected normal N(0, σ²), linear and
  logarithmic (tails);
- ``convergence.png``: each estimate with its ±1σ band and the spec limits (nominal ±
  tolerance), truth dashed in simulation;
- ``innovations.png``: y = z − H x⁻ with ±2√S.

Saturated readings (an axis at or beyond the sensor's range) are left out of the residuals,
as the estimator leaves them out. Matplotlib is used through its object API on the Agg canvas:
no display, no global pyplot state.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from calib_rig.core.crb import CrbPrediction
from calib_rig.core.error_model import apply_errors
from calib_rig.core.estimator import BatchHistory, saturated_readings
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
              plots: Sequence[str], residual_lines: Sequence[str] = ()) -> str:
    lines = [f'# Calibration report: {calibration.sensor}', '']
    if plan is not None:
        lines += [f'Plan **{plan.name}**: {len(plan.legs)} leg(s), {plan.duration_s:.1f} s, radius {plan.radius_m} m.',
                  '']
        lines += ['| leg | φ (deg) | ψ (deg) | θ (deg) | duration (s) |', '|---|---|---|---|---|']
        lines += [f'| {leg.name} | {leg.mounting.phi_deg:.4g} | {leg.mounting.psi_deg:.4g} | '
                  f'{leg.mounting.theta_deg:.4g} | {leg.duration_s:.1f} |' for leg in plan.legs]
        lines.append('')
    budget = calibration.uncertainty
    rule_text = '2σ interval rule' if budget is None else 'value ± 2 u_c, u_c the combined uncertainty of the budget'
    lines += [f'**Verdict: {calibration.verdict.upper()}** against the {spec.name} specification '
              f'({rule_text}; see calibration.yaml).', '',
              f'Model: `{SIGN_CONVENTION}`', '']
    sim = calibration.simulation
    header = '| parameter | unit | value | 1σ | spec | verdict |'
    rule = '|---|---|---|---|---|---|'
    if budget is not None:
        header, rule = header + ' u_c | U (k = 2) |', rule + '---|---|'
    if crb is not None:
        header, rule = header + ' predicted 1σ |', rule + '---|'
    if sim is not None:
        header, rule = header + ' truth | error | error/σ |', rule + '---|---|---|'
        if budget is not None:
            header, rule = header + ' error/u_c |', rule + '---|'
    lines += [header, rule]
    for k, p in enumerate(calibration.parameters):
        verdict = calibration.parameter_verdicts.get(p.name, {})
        nominal, limit = verdict.get('nominal', spec.nominal()[k]), verdict.get('limit', spec.limits()[k])
        row = (f'| {p.name} | {PARAMETER_UNITS[p.name]} | {_fmt(p.value)} | {_fmt(p.sigma, 3)} | '
               f'{nominal:g} ± {limit:g} | {verdict.get("verdict", "—")} |')
        if budget is not None:
            entry = budget['parameters'][p.name]
            row += f' {entry["combined"]:.3g} | {entry["expanded"]:.3g} |'
        if crb is not None:
            row += f' {crb.sigma[k]:.3g} |'
        if sim is not None:
            error = sim['error'][p.name]
            row += f' {sim["truth"][p.name]:.6g} | {_fmt(error["error"], 3)} | {_fmt(error["error_over_sigma"], 3)} |'
            if budget is not None:
                row += f' {_fmt(error.get("error_over_combined"), 3)} |'
        lines.append(row)
    lines.append('')
    if budget is not None:
        lines += _budget_lines(calibration)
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
    if residual_lines:
        lines += residual_lines
    if plots:
        lines += ['## Plots', ''] + [f'![{name}]({name})' for name in plots] + ['']
    return '\n'.join(lines)


def _budget_lines(calibration: CalibrationResult) -> list[str]:
    """The uncertainty budget as a laboratory issues it: per parameter every contribution c_j u_j, u_c and U."""
    budget = calibration.uncertainty or {}
    terms: Mapping[str, Any] = budget.get('terms') or {}
    per_parameter: Mapping[str, Any] = budget.get('parameters') or {}
    k = float(budget.get('coverage_factor', 2.0))
    names = [n for n in PARAMETER_NAMES if n in per_parameter]
    lines = ['## Uncertainty budget', '',
             'GUM (JCGM 100:2008), inputs uncorrelated: u_c = √(u_A² + Σ (c_j u_j)²), U = k u_c with '
             f'k = {k:g}. u_A is the statistical 1σ of the estimate, marginal over the rig terms it estimated; '
             'each other row is one type-B input quantity ρ_j, its contribution |c_j| u_j with the sensitivity '
             'c_j = ∂(estimate)/∂ρ_j of the same least squares. Each column in its parameter\'s unit '
             f'({", ".join(f"{u}" for u in dict.fromkeys(PARAMETER_UNITS[n] for n in names))}).', '']
    lines += ['| contribution | ' + ' | '.join(names) + ' |', '|---|' + '---:|' * len(names)]
    lines.append('| statistical u_A | ' + ' | '.join(f'{per_parameter[n]["statistical"]:.2g}' for n in names) + ' |')
    for term in terms:
        lines.append(f'| {term} | ' + ' | '.join(f'{per_parameter[n]["type_b"][term]:.2g}' for n in names) + ' |')
    lines.append('| **combined u_c** | ' + ' | '.join(f'**{per_parameter[n]["combined"]:.2g}**' for n in names) + ' |')
    lines.append(f'| **expanded U (k = {k:g})** | '
                 + ' | '.join(f'**{per_parameter[n]["expanded"]:.2g}**' for n in names) + ' |')
    lines += ['', 'Type-B input quantities:', '', '| term | distribution | half-width a | u | unit | why |',
              '|---|---|---:|---:|---|---|']
    for term, entry in terms.items():
        half = entry.get('half_width')
        lines.append(f'| {term} | {entry["distribution"]} | {"—" if half is None else f"{half:.3g}"} | '
                     f'{entry["standard_uncertainty"]:.3g} | {entry.get("unit", "")} | {entry.get("why", "")} |')
    lines.append('')
    rig = calibration.rig
    if rig is not None:
        estimated = rig['estimated']
        determined = [n for n in estimated if rig['parameters'][n].get('observable')]
        weak = [n for n in estimated if n not in determined]
        lines += ['## Rig terms', '',
                  f'Estimated with the 12 (rank {rig["observability"]["rank"]} of '
                  f'{rig["observability"]["n_parameters"]}), each with its tolerance as its prior: '
                  f'{", ".join(estimated) or "none"}. Determined by this run (1σ 10x below the prior): '
                  f'{", ".join(determined) or "none"}. Not determined, so near 0 ± their prior, which u_A '
                  f'carries: {", ".join(weak) or "none"}. In the budget above with their tolerance (type-B): '
                  f'{", ".join(rig["type_b"]) or "none"}. Of these, no amount of this plan\'s data separates '
                  'from the sensor parameters: '
                  + (', '.join(name for name, ok in rig['observability'].get('separable_from_sensor', {}).items()
                               if not ok) or 'none')
                  + ' (a block angle about x or y needs the sensor placed in the block two ways, legs with '
                  'sensor_turned_180; g needs a surveyed site).',
                  '']
        sim = rig.get('simulation') or {}
        header = ('| rig term | unit | value | 1σ | prior 1σ | determined | u_c |'
                  + (' truth | error/u_c |' if sim else ''))
        lines += [header, '|---|---|---:|---:|---:|---|---:|' + ('---:|---:|' if sim else '')]
        for name in estimated:
            entry = rig['parameters'][name]
            row = (f'| {name} | {rig["units"].get(name, "")} | {entry["value"]:.4g} | {entry["sigma"]:.2g} | '
                   f'{entry.get("prior_sigma", float("nan")):.2g} | {"yes" if entry.get("observable") else "no"} | '
                   f'{entry["combined"]:.2g} |')
            if sim:
                truth = sim.get(name) or {}
                row += (f' {_fmt(truth.get("truth"), 4)} | {_fmt(truth.get("error_over_combined"), 3)} |')
            lines.append(row)
        lines.append('')
    return lines


def _decimate(n: int) -> slice:
    return slice(None, None, max(1, n // _MAX_PLOT_POINTS))


_AXES = 'xyz'
_MEASURED, _REFERENCE, _MODEL, _LIMIT = 'tab:orange', 'tab:blue', 'k', 'tab:red'
_TIME_LABEL = 'time since the first paired sample (s)'


def prediction_state(calibration: CalibrationResult, series: RunSeries) -> npt.NDArray[np.float64] | None:
    """The final estimate for z ≈ M a − β: the result's 12 values, or (some unobservable) the filter's last state.

    Along an unobservable direction the data do not change the prediction, so the filter's
    regularised last state predicts the data as well as any; None when neither is there.
    """
    if calibration.all_observable:
        return np.array([p.value for p in calibration.parameters], dtype=float)
    if series.history is not None and len(series.history.state):
        return np.asarray(series.history.state[-1], dtype=float)
    return None


def residuals_mps2(series: RunSeries, state: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """r = z − (M a − β) for every sample of the series, shape (N, 3)."""
    return series.measured_mps2 - apply_errors(np.asarray(state, dtype=float), series.reference_mps2)


def _usable(series: RunSeries, range_mps2: float | None) -> npt.NDArray[np.bool_]:
    """Samples the estimator would use: finite and not saturated."""
    finite = np.all(np.isfinite(series.measured_mps2), axis=1) & np.all(np.isfinite(series.reference_mps2), axis=1)
    keep: npt.NDArray[np.bool_] = finite & ~saturated_readings(series.measured_mps2, sensor_range_mps2=range_mps2)
    return keep


def _with_gaps(t: npt.NDArray[np.float64], *columns: npt.NDArray[np.float64]
               ) -> tuple[npt.NDArray[np.float64], ...]:
    """t and columns with a NaN row after each gap (a remount), so lines are not drawn across it."""
    if len(t) < 3:
        return (t, *columns)
    dt = np.diff(t)
    gap = max(20.0 * float(np.median(dt)), 0.2)
    breaks = np.flatnonzero(dt > gap) + 1
    return tuple(np.insert(np.asarray(c, dtype=float), breaks, np.nan, axis=0) for c in (t, *columns))


def _spread_limits(values: npt.NDArray[np.float64], centre: npt.NDArray[np.float64], *, k: float = 5.0,
                   floor: float = 0.1) -> tuple[float, float]:
    """y limits: the centre line's range ± k robust σ of the values about it, and 0, at least ±floor wide.

    The noise's own tails stay on the plot; only outliers beyond k σ go off it.
    """
    ok = np.isfinite(values) & np.isfinite(centre)
    if not ok.any():
        return -floor, floor
    spread = robust_sigma(values[ok] - centre[ok])
    lo = min(float(np.min(centre[ok])) - k * spread, 0.0)
    hi = max(float(np.max(centre[ok])) + k * spread, 0.0)
    if hi - lo < 2 * floor:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - floor, mid + floor
    return lo, hi


def robust_sigma(values: npt.NDArray[np.float64]) -> float:
    """1.4826 × the median absolute deviation: σ of the bulk, whatever a few outliers do."""
    if not len(values):
        return float('nan')
    return float(1.4826 * np.median(np.abs(values - np.median(values))))


def _noise_sigma(calibration: CalibrationResult) -> npt.NDArray[np.float64] | None:
    sigma = calibration.estimator.get('noise_sigma_mps2') if calibration.estimator else None
    if sigma is None or len(sigma) != 3:
        return None
    return np.asarray(sigma, dtype=float)


def plot_inputs(series: RunSeries, path: Path, *, state: npt.ArrayLike | None = None,
                range_mps2: float | None = None) -> Path:
    """Per axis: a and z over time, and under it z − a with the model's (M − I) a − β."""
    fig = Figure(figsize=(12, 11), constrained_layout=True)
    FigureCanvasAgg(fig)
    step = _decimate(len(series.time_s))
    t = series.time_s[step]
    z, a = series.measured_mps2[step], series.reference_mps2[step]
    keep = _usable(RunSeries(time_s=t, reference_mps2=a, measured_mps2=z), range_mps2)
    model = apply_errors(np.asarray(state, dtype=float), a) - a if state is not None else None
    grid = fig.add_gridspec(6, 1, height_ratios=[3.0, 1.6] * 3)
    first = None
    for i, axis in enumerate(_AXES):
        ax = fig.add_subplot(grid[2 * i], sharex=first)
        first = first or ax
        tg, zg, ag = _with_gaps(t, z[:, i], a[:, i])
        ax.plot(tg, zg, lw=0.5, color=_MEASURED, label='measured z')
        ax.plot(tg, ag, lw=1.0, color=_REFERENCE, label='reference a')
        ax.set_ylabel(f'{axis}: a, z (m/s²)')
        ax.grid(alpha=0.3)
        ax.tick_params(labelbottom=False)
        diff_ax = fig.add_subplot(grid[2 * i + 1], sharex=first)
        diff = np.where(keep, z[:, i] - a[:, i], np.nan)
        diff_ax.plot(t, diff, '.', ms=1.0, color=_MEASURED, alpha=0.35, label='z − a', rasterized=True)
        centre = np.zeros(len(t))
        if model is not None:
            tm, mm = _with_gaps(t, model[:, i])
            diff_ax.plot(tm, mm, lw=1.2, color=_MODEL, label='model (M − I) a − β')
            centre = model[:, i]
        diff_ax.axhline(0.0, color='tab:gray', lw=0.6)
        lo, hi = _spread_limits(diff, centre)
        diff_ax.set_ylim(lo, hi)
        _mark_off_plot(diff_ax, t, diff, lo, hi)
        diff_ax.set_ylabel(f'{axis}: z − a (m/s²)', fontsize=9)
        diff_ax.grid(alpha=0.3)
        if i < 2:
            diff_ax.tick_params(labelbottom=False)
        else:
            diff_ax.set_xlabel(_TIME_LABEL)
    _figure_legend(fig)
    fig.suptitle('Sensor-frame input a and measured output z; below each, z − a: the sensor errors the '
                 'calibration finds')
    fig.savefig(path, dpi=100)
    return path


def _mark_off_plot(ax: Axes, t: npt.NDArray[np.float64], values: npt.NDArray[np.float64], lo: float, hi: float
                   ) -> int:
    """Points beyond [lo, hi] drawn as red triangles on the edge they went past; how many."""
    above, below = values > hi, values < lo
    inset = 0.04 * (hi - lo)
    if above.any():
        ax.plot(t[above], np.full(int(above.sum()), hi - inset), '^', ms=5, color=_LIMIT, label='off the plot')
    if below.any():
        ax.plot(t[below], np.full(int(below.sum()), lo + inset), 'v', ms=5, color=_LIMIT,
                label=None if above.any() else 'off the plot')
    return int(above.sum() + below.sum())


def _figure_legend(fig: Figure) -> None:
    """One legend for all panels, below them (so it hides no data), each label once."""
    unique: dict[str, Artist] = {}
    for ax in fig.axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            unique.setdefault(label, handle)
    if unique:
        fig.legend(list(unique.values()), list(unique.keys()), loc='outside lower center', ncol=len(unique),
                   fontsize=8.5, markerscale=2.5, frameon=False)


def _binned_mean(t: npt.NDArray[np.float64], r: npt.NDArray[np.float64], width_s: float
                 ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    if not len(t) or not np.isfinite(t).any():
        return np.empty(0), np.empty(0)
    edges = np.arange(np.nanmin(t), np.nanmax(t) + width_s, width_s)
    if len(edges) < 2:
        edges = np.array([np.nanmin(t), np.nanmin(t) + width_s])
    counts, _ = np.histogram(t, bins=edges)
    sums, _ = np.histogram(t, bins=edges, weights=r)
    centres = 0.5 * (edges[:-1] + edges[1:])
    with np.errstate(invalid='ignore', divide='ignore'):
        mean = np.where(counts >= 5, sums / np.maximum(counts, 1), np.nan)
    return centres, mean


def plot_residuals(series: RunSeries, path: Path, *, state: npt.ArrayLike, noise_sigma_mps2: npt.ArrayLike | None,
                   range_mps2: float | None = None) -> Path:
    """r = z − (M a − β) per axis over time, with ±1σ/±3σ of the noise estimate and a 0.5 s running mean."""
    keep = _usable(series, range_mps2)
    t, r = series.time_s[keep], residuals_mps2(series, state)[keep]
    sigma = np.asarray(noise_sigma_mps2, dtype=float) if noise_sigma_mps2 is not None else None
    step = _decimate(len(t))
    fig = Figure(figsize=(12, 8.5), constrained_layout=True)
    FigureCanvasAgg(fig)
    first = None
    for i, axis in enumerate(_AXES):
        ax = fig.add_subplot(3, 1, i + 1, sharex=first)
        first = first or ax
        ax.plot(t[step], r[step, i], '.', ms=1.0, color='tab:purple', alpha=0.35, label='residual r',
                rasterized=True)
        centres, mean = _binned_mean(t, r[:, i], 0.5)
        ax.plot(centres, mean, lw=1.4, color=_MODEL, label='mean over 0.5 s')
        ax.axhline(0.0, color='tab:gray', lw=0.6)
        bulk = robust_sigma(r[:, i]) if len(r) else 0.0
        s_i = float(sigma[i]) if sigma is not None else bulk
        if sigma is not None:
            for k, style in ((1.0, ':'), (3.0, '--')):
                ax.axhline(k * s_i, color=_LIMIT, ls=style, lw=0.9, label=f'±{k:g}σ noise')
                ax.axhline(-k * s_i, color=_LIMIT, ls=style, lw=0.9)
        half = 5.0 * max(s_i, bulk, 1e-6)
        ax.set_ylim(-half, half)
        _mark_off_plot(ax, t, r[:, i], -half, half)
        ax.set_ylabel(f'{axis}: r (m/s²)')
        ax.grid(alpha=0.3)
        mean_all = float(np.mean(r[:, i])) if len(r) else float('nan')
        rms = float(np.sqrt(np.mean(r[:, i] ** 2))) if len(r) else float('nan')
        noise = f'noise σ {s_i:.4g}, ' if sigma is not None else ''
        off = int(np.count_nonzero(np.abs(r[:, i]) > half))
        ax.set_title(f'{axis}: mean {mean_all:+.2e}, RMS {rms:.4g}, robust σ {bulk:.4g} m/s² ({noise}'
                     f'{len(r)} samples, {off} beyond ±5σ: ▲▼)', fontsize=9)
        if i < 2:
            ax.tick_params(labelbottom=False)
        else:
            ax.set_xlabel(_TIME_LABEL)
    _figure_legend(fig)
    fig.suptitle('Residuals r = z − (M a − β) with the final estimate')
    fig.savefig(path, dpi=100)
    return path


def plot_residual_histogram(series: RunSeries, path: Path, *, state: npt.ArrayLike,
                            noise_sigma_mps2: npt.ArrayLike | None, range_mps2: float | None = None,
                            resolution_mps2: float = 0.0) -> Path:
    """Histogram of r per axis against N(0, σ²) of the noise estimate; linear above, logarithmic below.

    With the output's resolution (one LSB) given, the bins are whole LSBs wide, centred on 0: the
    readings are quantised, and narrower bins would alternate full and empty.
    """
    keep = _usable(series, range_mps2)
    r = residuals_mps2(series, state)[keep]
    fig = Figure(figsize=(13, 7.5), constrained_layout=True)
    FigureCanvasAgg(fig)
    for i, axis in enumerate(_AXES):
        values = r[:, i]
        spread = float(np.std(values)) if len(values) else 1.0
        bulk = robust_sigma(values) if len(values) else 1.0
        sigma = float(np.asarray(noise_sigma_mps2, dtype=float)[i]) if noise_sigma_mps2 is not None else bulk
        scale = max(sigma, bulk, 1e-9)
        width = resolution_mps2 * max(1, round(scale / (4.0 * resolution_mps2))) if resolution_mps2 > 0 else 0.0
        if width > 0:
            n_half = int(np.ceil(6.0 * scale / width))
            edges = (np.arange(-n_half, n_half + 2) - 0.5) * width
        else:
            edges = np.linspace(-6.0 * scale, 6.0 * scale, 121)
        grid = np.linspace(edges[0], edges[-1], 400)
        pdf = np.exp(-0.5 * (grid / sigma) ** 2) / (sigma * np.sqrt(2.0 * np.pi)) if sigma > 0 else 0.0 * grid
        outside = float(np.mean(np.abs(values) > 3.0 * sigma)) if len(values) and sigma > 0 else float('nan')
        counts, _ = np.histogram(values, bins=edges)
        density = counts / (max(len(values), 1) * np.diff(edges))   # per m/s², of all samples (some off the plot)
        for row, log in enumerate((False, True)):
            ax = fig.add_subplot(2, 3, row * 3 + i + 1)
            ax.stairs(density, edges, fill=True, color='tab:purple', alpha=0.55, label='residuals')
            ax.plot(grid, pdf, color=_MODEL, lw=1.3, label=f'N(0, σ²), σ = {sigma:.4g}')
            ax.set_xlim(edges[0], edges[-1])
            if log:
                ax.set_yscale('log')
                ax.set_ylim(bottom=0.5 / (max(len(values), 1) * (edges[1] - edges[0])))
            ax.grid(alpha=0.3)
            ax.set_xlabel(f'{axis}: r (m/s²)')
            ax.set_ylabel('density (1/(m/s²))' + (', log scale' if log else ''), fontsize=9)
            if not log:
                mean = float(np.mean(values)) if len(values) else float('nan')
                off = int(np.count_nonzero((values < edges[0]) | (values > edges[-1])))
                ax.set_title(f'{axis}: mean {mean:+.2e}, std {spread:.4g}, robust σ {bulk:.4g} m/s²\n'
                             f'beyond 3σ: {100 * outside:.2f} % (normal 0.27 %); {off} off the plot',
                             fontsize=9)
                ax.legend(loc='upper right', fontsize=7.5)
    fig.suptitle('Residual distribution per axis against the expected normal (σ from the noise estimate)')
    fig.savefig(path, dpi=100)
    return path


def plot_convergence(series: RunSeries, path: Path, *, truth: Sequence[float] | None = None,
                     nominal: Sequence[float] | None = None, limits: Sequence[float] | None = None) -> Path:
    """Each estimate with ±1σ over time; the spec limits (nominal ± tolerance) in red."""
    history = series.history
    assert history is not None, 'plot_convergence needs the filter history (RunSeries.history)'
    t = series.time_s[history.sample_index]
    fig = Figure(figsize=(14, 10), constrained_layout=True)
    FigureCanvasAgg(fig)
    for k, name in enumerate(PARAMETER_NAMES):
        ax = fig.add_subplot(4, 3, k + 1)
        x, s = history.state[:, k], history.sigma[:, k]
        ax.fill_between(t, x - s, x + s, color='tab:blue', alpha=0.25, lw=0, label='±1σ')
        ax.plot(t, x, color='tab:blue', lw=1.0, label='estimate')
        include = [x[-1] - 4.0 * s[-1], x[-1] + 4.0 * s[-1]]
        if truth is not None:
            ax.axhline(truth[k], color='k', ls='--', lw=0.8, label='truth')
            include.append(truth[k])
        if nominal is not None and limits is not None:
            lo, hi = nominal[k] - limits[k], nominal[k] + limits[k]
            ax.axhline(nominal[k], color=_LIMIT, ls=':', lw=0.8, label='nominal')
            ax.axhline(lo, color=_LIMIT, lw=1.2, label='spec limit')
            ax.axhline(hi, color=_LIMIT, lw=1.2)
            include += [lo, hi]
        else:
            # No limits: zoom on the converged part (the prior band is 10³ times wider).
            include += [x[-1] - 25.0 * s[-1], x[-1] + 25.0 * s[-1]]
        lo_y, hi_y = min(include), max(include)
        pad = 0.12 * (hi_y - lo_y) if hi_y > lo_y else max(abs(x[-1]), 1e-6) * 0.01
        ax.set_ylim(lo_y - pad, hi_y + pad)
        unit = PARAMETER_UNITS[name].replace('m/s^2', 'm/s²')
        final = f'{x[-1]:.6g} ± {2 * s[-1]:.2g} (2σ)'
        if limits is not None:
            final += f'; 2σ = {100 * 2 * s[-1] / limits[k]:.2g} % of tol.'
        ax.set_title(f'{name}: {final}', fontsize=8.5)
        ax.set_ylabel(f'{name} ({unit})', fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if k >= 9:
            ax.set_xlabel(_TIME_LABEL, fontsize=8)
        if k == 0:
            ax.legend(loc='upper right', fontsize=6.5, ncol=2)
    title = 'Estimates with ±1σ and the spec limits (nominal ± tolerance)'
    fig.suptitle(title + (', truth dashed' if truth is not None else ''))
    fig.savefig(path, dpi=100)
    return path


def plot_innovations(series: RunSeries, path: Path) -> Path:
    history = series.history
    assert history is not None, 'plot_innovations needs the filter history (RunSeries.history)'
    t = series.time_s[history.innovation_sample_index]
    fig = Figure(figsize=(10, 7), constrained_layout=True)
    FigureCanvasAgg(fig)
    for i, axis in enumerate(_AXES):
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


def _residual_table(series: RunSeries, state: npt.ArrayLike, noise_sigma: npt.NDArray[np.float64] | None,
                    range_mps2: float | None) -> list[str]:
    keep = _usable(series, range_mps2)
    r = residuals_mps2(series, state)[keep]
    if not len(r):
        return []
    lines = ['## Residuals', '',
             f'r = z − (M a − β) with the final estimate, over {len(r)} plotted samples (saturated ones left out).',
             '', '| axis | mean (m/s²) | RMS (m/s²) | robust σ (m/s²) | noise σ (m/s²) | RMS / noise σ | '
             'beyond 5 noise σ |', '|---|---|---|---|---|---|---|']
    for i, axis in enumerate(_AXES):
        rms = float(np.sqrt(np.mean(r[:, i] ** 2)))
        sigma = float(noise_sigma[i]) if noise_sigma is not None else None
        ratio = f'{rms / sigma:.3f}' if sigma else '—'
        beyond = str(int(np.count_nonzero(np.abs(r[:, i]) > 5.0 * sigma))) if sigma else '—'
        lines.append(f'| {axis} | {float(np.mean(r[:, i])):+.2e} | {rms:.4g} | {robust_sigma(r[:, i]):.4g} | '
                     f'{_fmt(sigma, 4)} | {ratio} | {beyond} |')
    lines += ['', 'Robust σ is 1.4826 × the median absolute deviation. RMS well above it, or samples beyond 5σ, '
              'are outliers (a mis-paired sample, a shock); a structure in the 0.5 s mean of residuals.png is '
              'a model error (timing, lever arm, a wrong mounting).']
    return lines + ['']


def write_report(*, out_dir: str | Path, calibration: CalibrationResult, spec: SensorSpec, plan: Plan | None = None,
                 series: RunSeries | None = None, crb: CrbPrediction | None = None) -> Path:
    """report.md plus the plots the data allow; returns the path of report.md."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plots: list[str] = []
    residual_lines: list[str] = []
    if series is not None and len(series.time_s):
        state = prediction_state(calibration, series)
        noise = _noise_sigma(calibration)
        plots.append(plot_inputs(series, out / 'inputs.png', state=state, range_mps2=spec.range_mps2).name)
        if state is not None:
            plots.append(plot_residuals(series, out / 'residuals.png', state=state, noise_sigma_mps2=noise,
                                        range_mps2=spec.range_mps2).name)
            plots.append(plot_residual_histogram(series, out / 'residual_histogram.png', state=state,
                                                 noise_sigma_mps2=noise, range_mps2=spec.range_mps2,
                                                 resolution_mps2=spec.resolution_mps2).name)
            residual_lines = _residual_table(series, state, noise, spec.range_mps2)
        if series.history is not None and len(series.history.sample_index):
            truth = None
            if calibration.simulation is not None:
                truth = [calibration.simulation['truth'][n] for n in PARAMETER_NAMES]
            nominal, limits = [], []
            for k, name in enumerate(PARAMETER_NAMES):
                verdict = calibration.parameter_verdicts.get(name, {})
                nominal.append(float(verdict.get('nominal', spec.nominal()[k])))
                limits.append(float(verdict.get('limit', spec.limits()[k])))
            plots.append(plot_convergence(series, out / 'convergence.png', truth=truth, nominal=nominal,
                                          limits=limits).name)
            plots.append(plot_innovations(series, out / 'innovations.png').name)
    path = out / 'report.md'
    path.write_text(_markdown(calibration, spec, plan, crb, plots, residual_lines))
    return path
