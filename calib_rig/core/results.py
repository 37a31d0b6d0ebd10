"""calibration.yaml: the run's result, per the design's contract.

    format: calib_rig.calibration/1
    sign_convention: 'z_i = scale_i * a_i + misalign_ij * a_j + misalign_ik * a_k - bias_i + noise_i; ...'
    units: {misalign: rad, scale: '1', bias: m/s^2}
    sensor: ADIS16400
    plan: default
    run: {complete: true}       # or {complete: false, reason: '...'}: the plan did not reach DONE
    parameters:                 # the 12 names of parameters.PARAMETER_NAMES, SI units
      misalign_xy: {value: 0.00243, sigma: 6.6e-05, observable: true}
      ...
      bias_z: {value: null, sigma: null, observable: false}   # never a number when not observable
    verdict:
      overall: pass | fail | inconclusive | not_observable
      reasons: []               # why overall is not what the parameters say (the run is incomplete), and
                                # data of running legs the run lost (core.calibration.loss_reasons)
      rule: ...
      parameters: {misalign_xy: {verdict: pass, nominal: 0.0, limit: 0.0034}, ...}
    correction:                 # null unless all 12 are observable
      equation: a = M^-1 (z + beta)
      M: [[..3..], [..], [..]]
      M_inverse: [[..], [..], [..]]
      beta_mps2: [bx, by, bz]
    observability: {rank, condition_number, undetermined_parameters, unobservable_directions, advice, ...}
    estimator: {n_samples_used, n_saturated, noise_sigma_mps2, prior_sigma, ...}
    simulation:                 # only in simulation (a --truth file was given)
      truth: {name: value, ...}
      error: {name: {error: e, error_over_sigma: e/σ}, ...}   # null for unobservable
    evidence:                   # the bag the result is from (calib_rig.bag.evidence), once known
      bag: path, files: [...], content_sha256: hex, messages: N
    rig:                        # with a rig file (core.rig_model): the extended estimate
      parameters: {radius_error_m: {value, sigma, observable}, lever_arm_xx_m: ..., time_offset_s: ...}
      estimated: [...]; type_b: [...]; observability: {rank, n_parameters, not_determined}
    uncertainty:                # the budget per parameter (GUM): statistical, each type-B term, combined, expanded
      coverage_factor: 2
      terms: {gravity_mps2: {standard_uncertainty, distribution, half_width, why}, ...}
      parameters: {scale_x: {statistical, type_b: {...}, sensitivity: {...}, combined, expanded}, ...}

With a rig file, ``parameters.*.sigma`` is the statistical σ marginal over the estimated rig terms
and the verdict judges value ± k u_c, u_c the combined standard uncertainty of ``uncertainty:``.

An incomplete run (``run_complete=False``: the plan never reached DONE, e.g.
the recovered bag of an aborted run) is never PASS: overall is inconclusive,
the reason first in ``verdict.reasons``, the per-parameter verdicts as the
data give them.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt
import yaml

from calib_rig.core.error_model import scale_misalignment_matrix
from calib_rig.core.errors import ParameterFileError
from calib_rig.core.estimator import EstimateResult
from calib_rig.core.observability import ObservabilityReport, analyse
from calib_rig.core.parameters import BIAS_SLICE, N_PARAMETERS, PARAMETER_NAMES, SIGN_CONVENTION
from calib_rig.core.rig_model import ExtendedEstimate, budget_section, rig_section
from calib_rig.core.spec import SensorSpec, SpecVerdict, Verdict, judge
from calib_rig.core.yaml_files import load_yaml_file

if TYPE_CHECKING:
    from calib_rig.core.plan import Plan

FORMAT = 'calib_rig.calibration/1'
CORRECTION_EQUATION = 'a = M^-1 (z + beta)'
VERDICT_RULE = ('d = value - nominal, interval d +- {k} sigma: pass if inside [-limit, limit], fail if entirely '
                'outside, inconclusive if it straddles a limit, not_observable if the data do not determine it; '
                'overall pass only if all 12 are observable and pass, and the run is complete (an incomplete '
                'run is inconclusive overall whatever its parameters)')
VERDICT_RULE_COMBINED = VERDICT_RULE.replace('d +- {k} sigma', 'd +- {k} u_c (u_c: uncertainty.parameters.*.combined)')


@dataclass(frozen=True, kw_only=True)
class ParameterResult:
    name: str
    value: float | None
    sigma: float | None
    observable: bool


@dataclass(frozen=True, kw_only=True, eq=False)
class Correction:
    """What a user applies to a raw reading z: a = M⁻¹ (z + β).

    In code: error_model.correct_reading(state_from_calibration(result), z).
    """

    m: npt.NDArray[np.float64]            # (3, 3) scale-and-misalignment matrix
    m_inverse: npt.NDArray[np.float64]    # (3, 3)
    beta_mps2: npt.NDArray[np.float64]    # (3,)


@dataclass(frozen=True, kw_only=True, eq=False)
class CalibrationResult:
    parameters: tuple[ParameterResult, ...]
    verdict: str
    parameter_verdicts: dict[str, dict[str, Any]]
    correction: Correction | None
    observability: dict[str, Any]
    sensor: str
    plan: str
    estimator: dict[str, Any] = field(default_factory=dict)
    simulation: dict[str, Any] | None = None
    created: str = ''
    confidence_sigma: float = 2.0       # k of the verdict's k-σ interval
    run_complete: bool = True           # the plan reached DONE (False: overall never pass)
    incomplete_reason: str = ''         # why not, when run_complete is False
    verdict_reasons: tuple[str, ...] = ()   # why overall differs from the parameters', and data the run lost
    evidence: dict[str, Any] | None = None  # the bag: calib_rig.bag.evidence.bag_evidence
    rig: dict[str, Any] | None = None          # core.rig_model.rig_section: the extended estimate's rig terms
    uncertainty: dict[str, Any] | None = None  # core.rig_model.budget_section: the budget; the verdict used u_c

    def by_name(self) -> dict[str, ParameterResult]:
        return {p.name: p for p in self.parameters}

    def judged_uncertainty(self) -> dict[str, float | None]:
        """Each parameter's standard uncertainty as the verdict judged it (and the result message carries it):
        the combined u_c of the budget when there is one (GUM), else the statistical σ; None if undetermined."""
        budget = (self.uncertainty or {}).get('parameters', {})
        return {p.name: None if p.sigma is None else float(budget[p.name]['combined']) if p.name in budget
                else p.sigma for p in self.parameters}

    @property
    def all_observable(self) -> bool:
        return all(p.observable for p in self.parameters)


def overall_for_run(verdict: SpecVerdict, *, run_complete: bool,
                    incomplete_reason: str = '') -> tuple[str, tuple[str, ...]]:
    """(overall verdict, its reasons): the parameters' overall if the run is complete, else inconclusive."""
    if run_complete:
        if incomplete_reason:
            raise ValueError('incomplete_reason given for a complete run')
        return verdict.overall.value, ()
    if not incomplete_reason.strip():
        raise ValueError('an incomplete run needs its incomplete_reason')
    return Verdict.INCONCLUSIVE.value, (f'the run is incomplete: {incomplete_reason}',
                                        f'the parameters alone give {verdict.overall.value}; their own verdicts '
                                        'stay in verdict.parameters')


def parameter_reasons(verdict: SpecVerdict, *, extended: ExtendedEstimate | None = None) -> tuple[str, ...]:
    """verdict.reasons of a complete run: each parameter that did not pass, and what to change.

    With a budget, an inconclusive parameter names its largest uncertainty contribution: the one
    input whose better knowledge (a surveyed site, a measured radius) or better separation (a plan
    with more mountings) would narrow the interval most.
    """
    reasons: list[str] = []
    basis = 'u_c' if extended is not None else 'sigma'
    if extended is not None:   # once: each row of the budget, u_A first
        statistical, type_b = extended.statistical_sigma, extended.type_b_contributions
    for p in verdict.parameters:
        if p.verdict is Verdict.PASS:
            continue
        if p.verdict is Verdict.NOT_OBSERVABLE or p.deviation is None or p.sigma is None:
            reasons.append(f'{p.name}: not determined by these data')
            continue
        half = verdict.confidence_sigma * p.sigma
        where = ('lies entirely outside' if p.verdict is Verdict.FAIL else 'straddles')
        text = (f'{p.name}: {p.deviation:+.3g} ± {half:.2g} ({verdict.confidence_sigma:g} {basis}) {where} '
                f'the limit ±{p.limit:g}')
        if extended is not None and p.verdict is Verdict.INCONCLUSIVE:
            k = PARAMETER_NAMES.index(p.name)
            contributions = {'statistical u_A': float(statistical[k]),
                             **{t.name: float(c) for t, c in zip(extended.type_b, type_b[k])}}
            largest = max(contributions, key=lambda name: contributions[name])
            text += f'; largest contribution {largest} ({contributions[largest]:.2g} of u_c {p.sigma:.2g})'
            if largest == 'gravity_mps2':
                text += ': give the site\'s surveyed g, or its latitude and height (--site)'
        reasons.append(text)
    return tuple(reasons)


def build_calibration(*, estimate: EstimateResult, observability: ObservabilityReport, verdict: SpecVerdict,
                      sensor: str, plan: str, truth_state: npt.ArrayLike | None = None,
                      extra_estimator_info: Mapping[str, Any] | None = None, run_complete: bool = True,
                      incomplete_reason: str = '', extended: ExtendedEstimate | None = None,
                      rig_truth: Mapping[str, float] | None = None) -> CalibrationResult:
    """Assemble the result; parameters observability.py calls undetermined get value and sigma None.

    ``run_complete=False`` (with ``incomplete_reason``) makes overall inconclusive (:func:`overall_for_run`).
    """
    overall, reasons = overall_for_run(verdict, run_complete=run_complete, incomplete_reason=incomplete_reason)
    if run_complete:
        reasons = parameter_reasons(verdict, extended=extended)
    determined = observability.determined
    sigma = estimate.sigma
    combined = None
    if extended is not None:
        # The 12 marginal over the rig terms, determined only if both analyses say so.
        determined = {name: determined[name] and extended.determined[name] for name in PARAMETER_NAMES}
        combined = extended.combined_sigma[:N_PARAMETERS]
    parameters = tuple(
        ParameterResult(name=name, value=float(estimate.state[k]) if determined[name] else None,
                        sigma=float(sigma[k]) if determined[name] else None, observable=bool(determined[name]))
        for k, name in enumerate(PARAMETER_NAMES))
    correction = None
    if all(p.observable for p in parameters):
        m = scale_misalignment_matrix(estimate.state)
        # numpy's stubs type linalg results as floating[Any]; float64 in, float64 out.
        m_inverse = cast('npt.NDArray[np.float64]', np.linalg.inv(m))
        correction = Correction(m=m, m_inverse=m_inverse, beta_mps2=estimate.state[BIAS_SLICE].copy())
    simulation: dict[str, Any] | None = None
    if truth_state is not None:
        truth = np.asarray(truth_state, dtype=float)
        errors: dict[str, dict[str, float | None]] = {}
        simulation = {'truth': {name: float(truth[k]) for k, name in enumerate(PARAMETER_NAMES)}, 'error': errors}
        for k, name in enumerate(PARAMETER_NAMES):
            if determined[name]:
                error = float(estimate.state[k] - truth[k])
                errors[name] = {'error': error, 'error_over_sigma': error / float(sigma[k])}
                if combined is not None:
                    errors[name]['error_over_combined'] = error / float(combined[k])
            else:
                errors[name] = {'error': None, 'error_over_sigma': None}
    estimator = {'n_samples_used': int(estimate.n_used), 'n_saturated': int(estimate.n_saturated),
                 'noise_sigma_mps2': [float(s) for s in estimate.noise_sigma_mps2],
                 'prior_sigma': {name: float(s) for name, s in
                                 zip(PARAMETER_NAMES, np.sqrt(np.diag(estimate.prior_covariance)))}}
    estimator.update(dict(extra_estimator_info or {}))
    return CalibrationResult(
        parameters=parameters, verdict=overall,
        parameter_verdicts={p.name: {'verdict': p.verdict.value, 'nominal': p.nominal, 'limit': p.limit}
                            for p in verdict.parameters},
        correction=correction, observability=observability.summary(), sensor=sensor, plan=plan,
        estimator=estimator, simulation=simulation,
        created=_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds'),
        confidence_sigma=float(verdict.confidence_sigma), run_complete=run_complete,
        incomplete_reason=incomplete_reason if not run_complete else '', verdict_reasons=reasons,
        rig=rig_section(extended, truth=rig_truth) if extended is not None else None,
        uncertainty=budget_section(extended) if extended is not None else None)


def conclude(*, estimate: EstimateResult, spec: SensorSpec, plan: Plan | None = None, rate_hz: float | None = None,
             truth_state: npt.ArrayLike | None = None, k_sigma: float = 2.0, run_complete: bool = True,
             incomplete_reason: str = '', extended: ExtendedEstimate | None = None,
             rig_truth: Mapping[str, float] | None = None) -> CalibrationResult:
    """Observability → verdict → result in one call (what the estimator node and the replay do at the end).

    With ``plan`` and ``rate_hz`` the observability advice proposes extra mountings when needed.
    ``run_complete``: the plan reached DONE; if not, ``incomplete_reason`` says how it ended and the
    overall verdict is inconclusive (never pass), the per-parameter verdicts kept.

    ``extended`` (core.rig_model.estimate_extended): the 12 are its marginal estimate (``estimate`` is
    replaced by it) and the verdict judges them with the combined uncertainty u_c of its budget.
    """
    observability = analyse(estimate.information_matrix, prior_covariance=estimate.prior_covariance, plan=plan,
                            rate_hz=rate_hz, noise_sigma_mps2=estimate.noise_sigma_mps2)
    determined = observability.determined
    sigma = estimate.sigma
    if extended is not None:
        estimate = replace(estimate, state=extended.sensor_state, covariance=extended.sensor_covariance)
        determined = {name: determined[name] and extended.determined[name] for name in PARAMETER_NAMES}
        sigma = extended.combined_sigma[:N_PARAMETERS]
    verdict = judge(state=estimate.state, sigma=sigma, observable=[determined[name] for name in PARAMETER_NAMES],
                    spec=spec, k_sigma=k_sigma)
    return build_calibration(estimate=estimate, observability=observability, verdict=verdict, sensor=spec.name,
                             plan=plan.name if plan is not None else '', truth_state=truth_state,
                             run_complete=run_complete, incomplete_reason=incomplete_reason, extended=extended,
                             rig_truth=rig_truth)


def _plain(value: Any) -> Any:
    """numpy scalars/arrays → plain Python for yaml.safe_dump."""
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def calibration_to_mapping(result: CalibrationResult) -> dict[str, Any]:
    document: dict[str, Any] = {
        'format': FORMAT,
        'sign_convention': SIGN_CONVENTION,
        'units': {'misalign': 'rad', 'scale': '1', 'bias': 'm/s^2'},
        'created': result.created,
        'sensor': result.sensor,
        'plan': result.plan,
        'run': ({'complete': True} if result.run_complete else
                {'complete': False, 'reason': result.incomplete_reason}),
        'parameters': {p.name: {'value': p.value, 'sigma': p.sigma, 'observable': p.observable}
                       for p in result.parameters},
        'verdict': {'overall': result.verdict, 'reasons': list(result.verdict_reasons),
                    'confidence_sigma': result.confidence_sigma,
                    'rule': (VERDICT_RULE if result.uncertainty is None
                             else VERDICT_RULE_COMBINED).format(k=f'{result.confidence_sigma:g}'),
                    'parameters': result.parameter_verdicts},
    }
    if result.correction is not None:
        document['correction'] = {'equation': CORRECTION_EQUATION, 'M': result.correction.m,
                                  'M_inverse': result.correction.m_inverse,
                                  'beta_mps2': result.correction.beta_mps2}
    else:
        document['correction'] = None
        document['correction_note'] = ('no correction: not all 12 parameters are observable from this run '
                                       '(see observability.advice)')
    document['observability'] = result.observability
    document['estimator'] = result.estimator
    if result.simulation is not None:
        document['simulation'] = result.simulation
    if result.rig is not None:
        document['rig'] = result.rig
    if result.uncertainty is not None:
        document['uncertainty'] = result.uncertainty
    if result.evidence is not None:
        document['evidence'] = result.evidence
    plain: dict[str, Any] = _plain(document)
    return plain


class _Dumper(yaml.SafeDumper):
    """Flow style for lists of numbers or names and mappings of scalars (one line per parameter or
    matrix row); block style for lists of sentences (directions, advice), which would wrap badly inline."""

    def represent_list_by_content(self, data: list[object]) -> yaml.SequenceNode:
        flow = all((isinstance(v, (int, float)) and not isinstance(v, bool)) or (isinstance(v, str) and len(v) < 20)
                   for v in data)
        return self.represent_sequence('tag:yaml.org,2002:seq', data, flow_style=flow)

    def represent_dict_by_content(self, data: dict[object, object]) -> yaml.MappingNode:
        flow = all(v is None or isinstance(v, (int, float, bool)) or (isinstance(v, str) and len(v) < 20)
                   for v in data.values()) and len(data) <= 4
        return self.represent_mapping('tag:yaml.org,2002:map', data.items(), flow_style=flow)


# Registered under their own names: SafeRepresenter's represent_list/represent_dict take any iterable.
_Dumper.add_representer(list, _Dumper.represent_list_by_content)
_Dumper.add_representer(dict, _Dumper.represent_dict_by_content)


def write_calibration(result: CalibrationResult, path: str | Path) -> Path:
    path = Path(path)
    header = ('# Calibration result of the accelerometer calibration cell (calib_rig).\n'
              f'# Sign convention: {SIGN_CONVENTION}\n'
              f'# Correction of a raw reading z (m/s^2): {CORRECTION_EQUATION}\n'
              '# value/sigma are null where the run does not determine the parameter.\n'
              + ('# sigma is statistical (marginal over the estimated rig terms, rig:); the verdict judged\n'
                 '# value +- 2 u_c, u_c the combined uncertainty of the budget (uncertainty:).\n'
                 if result.uncertainty is not None else ''))
    path.write_text(header + yaml.dump(calibration_to_mapping(result), Dumper=_Dumper, sort_keys=False,
                                       allow_unicode=True, width=120))
    return path


def read_calibration(path: str | Path) -> CalibrationResult:
    path = Path(path)
    document = load_yaml_file(path, what='calibration file')
    if not isinstance(document, Mapping) or document.get('format') != FORMAT:
        raise ParameterFileError(f'{path}: not a {FORMAT} file')
    raw = document.get('parameters') or {}
    if set(raw) != set(PARAMETER_NAMES):
        raise ParameterFileError(f'{path}: parameters must be exactly {list(PARAMETER_NAMES)}')
    parameters = []
    for name in PARAMETER_NAMES:
        entry = raw[name]
        observable = bool(entry.get('observable'))
        value, sigma = entry.get('value'), entry.get('sigma')
        if observable and (value is None or sigma is None):
            raise ParameterFileError(f'{path}: parameters.{name} is observable but has no value/sigma')
        if not observable and (value is not None or sigma is not None):
            raise ParameterFileError(f'{path}: parameters.{name} is not observable but carries a number')
        parameters.append(ParameterResult(name=name, value=None if value is None else float(value),
                                          sigma=None if sigma is None else float(sigma), observable=observable))
    correction = None
    if document.get('correction'):
        c = document['correction']
        correction = Correction(m=np.array(c['M'], dtype=float), m_inverse=np.array(c['M_inverse'], dtype=float),
                                beta_mps2=np.array(c['beta_mps2'], dtype=float))
    verdict = document.get('verdict') or {}
    run = document.get('run') or {}   # a file from before the run was recorded: complete (only DONE wrote one)
    evidence = document.get('evidence')
    return CalibrationResult(parameters=tuple(parameters), verdict=str(verdict.get('overall')),
                             parameter_verdicts=dict(verdict.get('parameters') or {}), correction=correction,
                             observability=dict(document.get('observability') or {}),
                             sensor=str(document.get('sensor')), plan=str(document.get('plan')),
                             estimator=dict(document.get('estimator') or {}), simulation=document.get('simulation'),
                             created=str(document.get('created', '')),
                             confidence_sigma=float(verdict.get('confidence_sigma', 2.0)),
                             run_complete=bool(run.get('complete', True)),
                             incomplete_reason=str(run.get('reason') or ''),
                             verdict_reasons=tuple(str(r) for r in verdict.get('reasons') or ()),
                             evidence=dict(evidence) if isinstance(evidence, Mapping) else None,
                             rig=dict(document['rig']) if isinstance(document.get('rig'), Mapping) else None,
                             uncertainty=(dict(document['uncertainty'])
                                          if isinstance(document.get('uncertainty'), Mapping) else None))


def state_from_calibration(result: CalibrationResult) -> npt.NDArray[np.float64]:
    """The 12-vector of a fully observable result (for correct_reading)."""
    if not result.all_observable:
        raise ParameterFileError('the calibration does not determine all 12 parameters')
    return np.array([p.value for p in result.parameters], dtype=float)


__all__ = ['CalibrationResult', 'Correction', 'ParameterResult', 'build_calibration', 'calibration_to_mapping',
           'conclude', 'overall_for_run', 'read_calibration', 'state_from_calibration', 'write_calibration']
