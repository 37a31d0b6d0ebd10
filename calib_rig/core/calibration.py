"""From the run's paired samples to its result: one function for the live node and the replay.

The live estimator node filters sample by sample for its ErrorState stream,
and keeps every pair it used. At the end of the run, and offline from the
bag, the final result is computed here, the same way from the same pairs:

1. R: σ per axis measured from the run's own rest holds (pooled about each
   hold's mean) or Appendix C's σ = density·√(1.6·BW) from the spec;
2. the 12-state filter over all pairs in time order (its information-form
   batch path: identical to the sequential filter with Q = 0);
3. observability, the verdict against the spec, calibration.yaml, report.md
   and the plots.

With a rig file (``rig=``, core.rig_model) step 2 is followed by the extended
estimate: the 12 and the rig terms the data determine (radius error, lever
arms, time offset, clock error, block angles), solved from the same pairs in
information form; what the run cannot determine, and what no run can (g, the
encoder's scale), is a type-B term of the uncertainty budget; the 12 reported
are the extended estimate's, marginal over the rig terms, and the verdict uses
their combined uncertainty. Without ``rig`` the result is the 12-state one,
number for number.

So the bag of a live run reproduces the live result exactly.

Pieces: every step goes through the pairs ``CHUNK_PAIRS`` at a time (the
filter by ``update_batch`` per piece, the noise by a running pooled sum, the
plots from a decimated copy), so memory does not grow with the run and the
arrays stay small enough to be cheap. The pairs come either as one
``PairedSamples`` (the live node) or as a ``PairSource`` that hands them out
again piece by piece (the replay, which spools a long bag's pairs to a
file): both are cut at the same places, so both compute the same numbers.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, TypeAlias

import numpy as np
import numpy.typing as npt
import yaml

from calib_rig.core.crb import predict
from calib_rig.core.estimator import (
    BatchHistory,
    ErrorStateEstimator,
    EstimateResult,
    PriorSigma,
    StaticNoise,
    appendix_c_noise_sigma_mps2,
)
from calib_rig.core.plan import Plan
from calib_rig.core.results import CalibrationResult, conclude, write_calibration
from calib_rig.core.rig_model import (
    ExtendedEstimate,
    ExtendedSums,
    RigDescription,
    estimate_extended,
    retimed_reference,
    true_minus_stamp_s,
)
from calib_rig.core.single_axis import AXES, SingleAxisFit, fit_single_axis, hold_mask_from_speed, single_axis_document
from calib_rig.core.site import Site
from calib_rig.core.spec import SensorSpec
from calib_rig.core.table_terms import BLOCK_INFORMATION_NAME, BlockInformation, save_block_information

if TYPE_CHECKING:
    from calib_rig.core.report import RunSeries

NOISE_MODELS = ('static', 'appendix_c')
# A pair is "at rest" when the table's spin is below this (rad/s): the input is gravity alone.
REST_OMEGA_RAD_S = 1e-3
# Pairs per piece: 16 Ki pairs make 4.7 MB of H blocks, which stay in the allocator's reuse
# (one 10-minute 819.2 Hz run at once would be 140 MB, and far slower to allocate than to compute).
CHUNK_PAIRS = 16_384
# The timing terms' iteration (_estimate_retimed): stop once a pass moves them by less than this many σ.
TIMING_STEP_SIGMA = 0.01
TIMING_MAX_PASSES = 12
# Samples kept for the input plot (report.py draws at most 20 000).
SERIES_POINTS = 20_000


@dataclass(frozen=True, kw_only=True, eq=False)
class PairedSamples:
    """Time-ordered pairs of the run (arrays of length N)."""

    stamp_ns: npt.NDArray[np.int64]             # (N,) the IMU sample's stamp
    measured_mps2: npt.NDArray[np.float64]      # (N, 3) imu/data_raw linear_acceleration
    reference_mps2: npt.NDArray[np.float64]     # (N, 3) imu/reference linear_acceleration
    table_omega_rad_s: npt.NDArray[np.float64]  # (N,) |table spin| from the reference's angular_velocity
    leg_index: npt.NDArray[np.int64]            # (N,)

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @property
    def at_rest(self) -> npt.NDArray[np.bool_]:
        return self.table_omega_rad_s < REST_OMEGA_RAD_S

    def _subset(self, index: npt.NDArray[np.bool_] | slice) -> PairedSamples:
        return PairedSamples(stamp_ns=self.stamp_ns[index], measured_mps2=self.measured_mps2[index],
                             reference_mps2=self.reference_mps2[index],
                             table_omega_rad_s=self.table_omega_rad_s[index], leg_index=self.leg_index[index])

    def select_legs(self, legs: Sequence[int]) -> PairedSamples:
        return self._subset(np.isin(self.leg_index, np.asarray(list(legs), dtype=int)))

    def chunks(self, size: int = CHUNK_PAIRS) -> Iterator[PairedSamples]:
        """Consecutive pieces of ``size`` pairs (views, no copies)."""
        for start in range(0, len(self), size):
            yield self._subset(slice(start, start + size))

    @classmethod
    def from_lists(cls, *, stamp_ns: npt.ArrayLike, measured_mps2: npt.ArrayLike, reference_mps2: npt.ArrayLike,
                   table_omega_rad_s: npt.ArrayLike, leg_index: npt.ArrayLike) -> PairedSamples:
        return cls(stamp_ns=np.asarray(stamp_ns, dtype=np.int64),
                   measured_mps2=np.asarray(measured_mps2, dtype=float).reshape(-1, 3),
                   reference_mps2=np.asarray(reference_mps2, dtype=float).reshape(-1, 3),
                   table_omega_rad_s=np.asarray(table_omega_rad_s, dtype=float),
                   leg_index=np.asarray(leg_index, dtype=int))


class PairSource(Protocol):
    """Time-ordered pairs handed out again on every ``chunks()`` call, ``CHUNK_PAIRS`` at a time."""

    def __len__(self) -> int: ...

    def chunks(self, size: int = CHUNK_PAIRS) -> Iterator[PairedSamples]: ...


Pairs: TypeAlias = PairedSamples | PairSource


class _HoldLabels:
    """Rest-hold labels across pieces: consecutive at-rest samples of one leg form one hold."""

    def __init__(self) -> None:
        self._last: tuple[bool, int] | None = None
        self._next_id = 0

    def label(self, samples: PairedSamples) -> npt.NDArray[np.int64]:
        """A label per at-rest sample of this piece (holds that continue from the last piece keep theirs)."""
        rest = samples.at_rest
        if not len(rest):
            return np.zeros(0, dtype=int)
        first = True if self._last is None else (bool(rest[0]) != self._last[0]
                                                 or int(samples.leg_index[0]) != self._last[1])
        boundary = np.r_[first, (np.diff(rest.astype(int)) != 0) | (np.diff(samples.leg_index) != 0)]
        ids = self._next_id + np.cumsum(boundary) - 1
        self._next_id = int(ids[-1]) + 1
        self._last = (bool(rest[-1]), int(samples.leg_index[-1]))
        at_rest_ids: npt.NDArray[np.int64] = ids[rest]
        return at_rest_ids


def rest_hold_ids(samples: PairedSamples) -> npt.NDArray[np.int64]:
    """A label per at-rest sample: consecutive at-rest samples of one leg form one hold."""
    return _HoldLabels().label(samples)


def noise_sigma_mps2(samples: Pairs, *, noise_model: str, spec: SensorSpec) -> npt.NDArray[np.float64]:
    """R's σ per axis by the chosen model (module doc, step 1)."""
    if noise_model == 'appendix_c':
        return np.full(3, appendix_c_noise_sigma_mps2(
            noise_density_mps2_per_sqrt_hz=spec.noise_density_mps2_per_sqrt_hz, bandwidth_hz=spec.bandwidth_hz))
    if noise_model != 'static':
        raise ValueError(f'noise_model must be one of {NOISE_MODELS}, got {noise_model!r}')
    noise, labels = StaticNoise(), _HoldLabels()
    for chunk in samples.chunks(CHUNK_PAIRS):
        ids = labels.label(chunk)
        noise.add(chunk.measured_mps2[chunk.at_rest], segment_id=ids)
    # At rest a quiet axis can read the same count every sample and show σ̂ ≈ 0, yet the moving
    # samples still carry the output's rounding, uniform over one LSB: σ ≥ LSB/√12. Without this
    # floor a noiseless (or stuck) axis gave R ≈ 0 and a σ 10¹² times too small.
    sigma: npt.NDArray[np.float64] = np.maximum(noise.sigma_mps2(), spec.resolution_mps2 / math.sqrt(12.0))
    return sigma


@dataclass(frozen=True, kw_only=True, eq=False)
class RunOutcome:
    estimate: EstimateResult
    calibration: CalibrationResult
    calibration_path: Path | None
    report_path: Path | None
    single_axis: SingleAxisFit | None = None    # a single-axis plan's straight lines (core.single_axis)
    extended: ExtendedEstimate | None = None     # with a rig file: the extended estimate (core.rig_model)
    block: BlockInformation | None = None        # with a rig file: its information, for the table's terms


class _Series:
    """What the plots need from a run too long to keep: every ``step``-th pair and the history's pairs."""

    def __init__(self, *, n: int, history_stride: int) -> None:
        self.step = max(1, n // SERIES_POINTS)
        self.stride = history_stride
        self.t0_ns: int | None = None
        # (index into the run, stamp_ns, measured, reference) of the kept pairs of each piece
        self._parts: list[tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.float64],
                                npt.NDArray[np.float64]]] = []
        self._history: list[BatchHistory] = []

    def add(self, offset: int, chunk: PairedSamples, history: BatchHistory | None) -> None:
        if self.t0_ns is None:
            self.t0_ns = int(chunk.stamp_ns[0])
        local = np.arange(len(chunk))
        keep = (offset + local) % self.step == 0
        if history is not None:
            history = replace(history, sample_index=history.sample_index + offset,
                              innovation_sample_index=history.innovation_sample_index + offset)
            self._history.append(history)
            keep[history.sample_index - offset] = True
            keep[history.innovation_sample_index - offset] = True
        self._parts.append((offset + local[keep], chunk.stamp_ns[keep], chunk.measured_mps2[keep],
                            chunk.reference_mps2[keep]))

    def run_series(self) -> RunSeries:
        from calib_rig.core.report import RunSeries  # matplotlib: imported only when a report is written
        index, stamps, measured, reference = (np.concatenate(c) for c in zip(*self._parts))
        history = None
        if self._history:
            fields = ('sample_index', 'state', 'sigma', 'innovation_sample_index', 'innovation_mps2',
                      'innovation_sigma_mps2')
            joined = {f: np.concatenate([getattr(h, f) for h in self._history]) for f in fields}
            # Indices into the kept pairs instead of into the whole run.
            joined['sample_index'] = np.searchsorted(index, joined['sample_index'])
            joined['innovation_sample_index'] = np.searchsorted(index, joined['innovation_sample_index'])
            history = BatchHistory(**joined)
        return RunSeries(time_s=(stamps - self.t0_ns) * 1e-9, reference_mps2=reference, measured_mps2=measured,
                         history=history)


def _fit_single_axis(chunks: Sequence[PairedSamples], *, axis: str, noise_sigma_mps2: np.ndarray) -> SingleAxisFit:
    joined = PairedSamples.from_lists(
        stamp_ns=np.concatenate([c.stamp_ns for c in chunks]),
        measured_mps2=np.concatenate([c.measured_mps2 for c in chunks]),
        reference_mps2=np.concatenate([c.reference_mps2 for c in chunks]),
        table_omega_rad_s=np.concatenate([c.table_omega_rad_s for c in chunks]),
        leg_index=np.concatenate([c.leg_index for c in chunks]))
    holds = hold_mask_from_speed(joined.stamp_ns, joined.table_omega_rad_s)
    return fit_single_axis(axis=axis, reference_mps2=joined.reference_mps2[holds],
                           measured_mps2=joined.measured_mps2[holds],
                           noise_sigma_mps2=float(noise_sigma_mps2[AXES.index(axis)]))


# The counts of core.collector.PairCollector.rejected that are data of a running leg the estimate lacks.
LOSS_REASONS = {
    'imu_samples_lost_in_legs': 'IMU samples of running legs were lost before the estimator',
    'unpaired_reference': 'references lost their IMU sample on the way to the estimator',
    'leg_samples_without_reference': 'IMU samples of running legs got no reference (an encoder gap, the reference '
                                     'model behind, or the reference lost on the way)',
    'evicted': 'samples were given up by the pairing\'s memory bound (a stream far behind the other)',
    'leg_samples_after_last_reference': 'IMU samples of running legs came after the last reference (the '
                                        'references stopped before the run did)',
}
# What an incomplete run has by nature (its recording ends mid-leg): the run's own reason says so.
INCOMPLETE_RUN_LOSSES = frozenset({'leg_samples_after_last_reference'})


def loss_reasons(rejected: Mapping[str, int] | None, *, run_complete: bool = True) -> tuple[str, ...]:
    """verdict.reasons for data a run lost: the verdict stands, on fewer pairs (its σ is theirs)."""
    return tuple(f'{int(rejected[key])} {text}: the result rests on fewer pairs than the run made'
                 for key, text in LOSS_REASONS.items() if rejected and int(rejected.get(key, 0)) > 0
                 and (run_complete or key not in INCOMPLETE_RUN_LOSSES))


def _add_pairs(sums: ExtendedSums, pairs: PairedSamples) -> None:
    sums.add(stamp_ns=pairs.stamp_ns, measured_mps2=pairs.measured_mps2, reference_mps2=pairs.reference_mps2,
             leg_index=pairs.leg_index, table_omega_rad_s=pairs.table_omega_rad_s)


def _retimed_pieces(samples: Pairs, *, first_stamp_ns: int, timing: Mapping[str, float]) -> Iterator[PairedSamples]:
    """The pairs with the reference (and the table's |ω|) read at each sample's estimated true time.

    Each piece is interpolated with its neighbours as context (a shift of a few samples reaches across
    a cut; CHUNK_PAIRS is seconds of data), so the pieces join as one series would.
    """
    def columns(pairs: PairedSamples) -> npt.NDArray[np.float64]:
        out: npt.NDArray[np.float64] = np.column_stack([pairs.reference_mps2, pairs.table_omega_rad_s])
        return out

    # (piece, its reference and |ω| as columns): each piece is stacked once, used as context three times.
    before: tuple[PairedSamples, npt.NDArray[np.float64]] | None = None
    current: tuple[PairedSamples, npt.NDArray[np.float64]] | None = None
    for piece in itertools.chain(samples.chunks(CHUNK_PAIRS), [None]):
        after = (piece, columns(piece)) if piece is not None else None
        if current is not None:
            context = [c for c in (before, current, after) if c is not None]
            start = len(before[0]) if before is not None else 0
            shift = true_minus_stamp_s(current[0].stamp_ns, first_stamp_ns=first_stamp_ns, timing=timing)
            read = retimed_reference(np.concatenate([c[0].stamp_ns for c in context]),
                                     np.concatenate([c[1] for c in context]),
                                     np.concatenate([c[0].leg_index for c in context]),
                                     rows=slice(start, start + len(current[0])), shift_s=shift)
            yield replace(current[0], reference_mps2=read[:, :3], table_omega_rad_s=read[:, 3])
        before, current = current, after


def _estimate_retimed(samples: Pairs, sums: ExtendedSums, *, rig: RigDescription, site: Site,
                      sensor_prior_sigma: npt.NDArray[np.float64]) -> tuple[ExtendedEstimate, ExtendedSums]:
    """The extended estimate, its timing terms iterated (core.rig_model's module doc, time_offset_s).

    Pass 1 (``sums``) linearises about τ = δ = 0. While the timing terms move by more than
    TIMING_STEP_SIGMA of their σ, the pairs are read again with the reference at the estimated true
    times and the estimate is taken about that point (at most TIMING_MAX_PASSES passes; a spool is
    read once per pass). Returns the estimate and the sums of its pass (taken about ``rig_shift``).
    """
    def solve(pass_sums: ExtendedSums, shift: Mapping[str, float] | None = None) -> ExtendedEstimate:
        return estimate_extended(pass_sums, rig=rig, gravity_uncertainty_mps2=site.gravity_uncertainty_mps2,
                                 sensor_prior_sigma=sensor_prior_sigma, rig_shift=shift)

    extended = solve(sums)
    first_stamp_ns = sums.first_stamp_ns
    passes = 1
    while extended.timing() and extended.timing_step() > TIMING_STEP_SIGMA and passes < TIMING_MAX_PASSES \
            and first_stamp_ns is not None:
        timing = extended.timing()
        again = sums.empty_like()
        for piece in _retimed_pieces(samples, first_stamp_ns=first_stamp_ns, timing=timing):
            _add_pairs(again, piece)
        extended, sums = solve(again, timing), again
        passes += 1
    return replace(extended, timing_passes=passes), sums


def calibrate(samples: Pairs, *, spec: SensorSpec, plan: Plan | None, noise_model: str = 'static',
              imu_rate_hz: float | None = None, truth_state: npt.ArrayLike | None = None,
              prior_sigma: PriorSigma = PriorSigma(), out_dir: str | Path | None = None,
              history_points: int = 400, rejected: Mapping[str, int] | None = None, run_complete: bool = True,
              incomplete_reason: str = '', rig: RigDescription | None = None, site: Site | None = None,
              rig_truth: Mapping[str, float] | None = None) -> RunOutcome:
    """Steps 1–3 of the module doc; writes calibration.yaml, report.md and plots into out_dir if given.

    ``run_complete``: the plan reached DONE (the live node calls this only then); the replay of an
    aborted run passes False and ``incomplete_reason``: the verdict is then never pass (core.results).
    ``rig`` (core.rig_model.load_rig_description) with ``site`` (its g's uncertainty is a budget term)
    and ``plan``: the extended estimate (the plan's legs with ``sensor_turned_180`` place the sensor two ways);
    ``rig_truth``: in simulation the true rig terms, for calibration.yaml's rig.simulation.
    """
    n = len(samples)
    if n == 0:
        raise ValueError('no paired samples: nothing to calibrate from')
    if rig is not None and (plan is None or site is None):
        raise ValueError('the extended estimate (rig=) needs the plan (legs, radius) and the site (g\'s uncertainty)')
    sigma = noise_sigma_mps2(samples, noise_model=noise_model, spec=spec)
    estimator = ErrorStateEstimator(noise_sigma_mps2=sigma, prior_sigma=prior_sigma,
                                    sensor_range_mps2=spec.range_mps2)
    stride = max(1, n // max(history_points, 1))
    series = _Series(n=n, history_stride=stride) if out_dir is not None else None
    n_rest, offset = 0, 0
    legs: set[int] = set()
    # The single-axis plans are short (a few thousand pairs): their lines are fitted from every pair.
    single_axis_chunks: list[PairedSamples] | None = [] if plan is not None and plan.single_axis else None
    # The extended estimate's sums ride on the same pass over the pairs (a replay's spool is read once).
    sums = (ExtendedSums(plan=plan, noise_sigma_mps2=sigma, sensor_range_mps2=spec.range_mps2)
            if rig is not None and plan is not None else None)
    for chunk in samples.chunks(CHUNK_PAIRS):
        if single_axis_chunks is not None:
            single_axis_chunks.append(chunk)
        if sums is not None:
            _add_pairs(sums, chunk)
        history = estimator.update_batch(measured_mps2=chunk.measured_mps2, reference_mps2=chunk.reference_mps2,
                                         history_stride=stride if series is not None else 0)
        n_rest += int(np.count_nonzero(chunk.at_rest))
        legs.update(int(k) for k in np.unique(chunk.leg_index))
        if series is not None:
            series.add(offset, chunk, history)
        offset += len(chunk)
    estimate = estimator.result()
    extended, block = None, None
    if sums is not None and rig is not None and site is not None:
        sensor_prior_sigma = np.sqrt(np.diag(estimate.prior_covariance))
        extended, final_sums = _estimate_retimed(samples, sums, rig=rig, site=site,
                                                 sensor_prior_sigma=sensor_prior_sigma)
        block = BlockInformation(totals=final_sums.totals(), rig_shift=dict(extended.rig_shift),
                                 sensor_prior_sigma=sensor_prior_sigma,
                                 gravity_uncertainty_mps2=site.gravity_uncertainty_mps2,
                                 rig_half_width=dict(rig.half_width), run_complete=run_complete)
    calibration = conclude(estimate=estimate, spec=spec, plan=plan, rate_hz=imu_rate_hz, truth_state=truth_state,
                           run_complete=run_complete, incomplete_reason=incomplete_reason, extended=extended,
                           rig_truth=rig_truth)
    if extended is not None:
        estimate = replace(estimate, state=extended.sensor_state, covariance=extended.sensor_covariance)
    extra = {'noise_model': noise_model, 'n_pairs': int(n), 'n_rest_pairs': n_rest, 'legs': sorted(legs)}
    if rejected:
        extra['rejected'] = {k: int(v) for k, v in rejected.items()}
    calibration = replace(calibration, estimator={**calibration.estimator, **extra},
                          verdict_reasons=calibration.verdict_reasons
                          + loss_reasons(rejected, run_complete=run_complete))
    single_axis = None
    if single_axis_chunks and plan is not None:
        single_axis = _fit_single_axis(single_axis_chunks, axis=str(plan.single_axis), noise_sigma_mps2=sigma)
    calibration_path = report_path = None
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        calibration_path = write_calibration(calibration, out / 'calibration.yaml')
        if block is not None:
            save_block_information(block, out / BLOCK_INFORMATION_NAME)
        if single_axis is not None:
            document = single_axis_document(single_axis, plan_name=plan.name if plan is not None else '')
            (out / 'single_axis.yaml').write_text(yaml.safe_dump(document, sort_keys=False))
        crb = None
        if plan is not None and imu_rate_hz:
            crb = predict(plan, rate_hz=imu_rate_hz, noise_sigma_mps2=sigma, prior_sigma=prior_sigma)
        from calib_rig.core.report import write_report
        assert series is not None   # kept whenever out_dir is given
        report_path = write_report(out_dir=out, calibration=calibration, spec=spec, plan=plan,
                                   series=series.run_series(), crb=crb)
    return RunOutcome(estimate=estimate, calibration=calibration, calibration_path=calibration_path,
                      report_path=report_path, single_axis=single_axis, extended=extended, block=block)
