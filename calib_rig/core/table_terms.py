"""The table's terms from every sensor of one run (issue 14, item 3): the tilt estimated once, from all.

Each sensor's estimator leaves its block's information next to its result
(``block_information.npz``: the extended model's sums of its final pass, the
point they were taken about, the prior and the tolerances they were solved
with). Once every sensor has finished, the table's step stacks them
(core.shared_rig.estimate_shared, one tilt of the spin axis for the table,
one g, one encoder) and writes ``table.yaml``:

- **the tilt, once, from every sensor's data** (its u_A and u_c), in the
  table's frame at the encoder's zero of the run;
- **each block's own tilt** turned into that frame, and whether they agree:
  χ² of the own tilts about their weighted mean, 2(N − 1) degrees of freedom,
  each with its statistical and its own type-B covariance (the common inputs,
  g and the encoder, move every block's tilt alike and cancel in the
  differences). They disagree when a block's azimuth in the configuration is
  wrong, when a block is loose, or when one sensor's model is wrong; each
  block's direction against the common tilt gives the azimuth error directly;
- **what the sharing buys in this run**: each sensor's u_c of its 12 with
  the tilt shared against its own, and how far the shared values lie from its
  own (in its own u_c);
- **how the sensors' results are correlated**: through the common type-B
  inputs (g, the encoder's scale) every sensor's result moves with the same
  value (GUM eq. 16); anyone comparing or averaging them must use this.

Each sensor's own result (its ``calibration.yaml``) stays the one from its own
data only, for three reasons measured in docs/shared_rig_terms.md: sharing
the tilt lowers no u_c by more than 2.6 % and no plan gets shorter; with it a
sensor's certificate would depend on which other sensors shared its table
(and on a faulty one's data); and its result is then the same whether it was
tested alone or with others, and equals the replay of its own streams.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from calib_rig.core.errors import CalibRigError
from calib_rig.core.parameters import N_PARAMETERS, PARAMETER_NAMES
from calib_rig.core.rig_model import (
    ALWAYS_TYPE_B,
    COLUMN_NAMES,
    TILT_TERMS,
    TIMING_TERMS,
    ExtendedEstimate,
    RigDescription,
    SumTotals,
)
from calib_rig.core.shared_rig import SharedEstimate, estimate_shared, extended_combined_covariance, tilt_rotation

BLOCK_INFORMATION_NAME = 'block_information.npz'
TABLE_NAME = 'table.yaml'
BLOCK_FORMAT = 'calib_rig.block_information/1'
TABLE_FORMAT = 'calib_rig.table_terms/1'
# Below this p-value of the χ² the blocks' own tilts are called inconsistent (1 in 1000 runs of a good rig).
CONSISTENCY_P_VALUE = 1e-3
# A block's direction against the common tilt is stated only when the tilt is this many of its σ from zero.
DIRECTION_MIN_SIGMAS = 3.0
# Correlations of the sensors' results below this are not listed.
CORRELATION_LISTED = 0.01


class TableTermsError(CalibRigError):
    """A block's information is missing, garbled or was made with other settings than the others'."""


@dataclass(frozen=True, kw_only=True, eq=False)
class BlockInformation:
    """What one block's finished estimate leaves for the table's step (module doc)."""

    totals: SumTotals                          # the extended sums of its final pass
    rig_shift: dict[str, float]                # the timing point those sums were taken about
    sensor_prior_sigma: npt.NDArray[np.float64]
    gravity_uncertainty_mps2: float
    rig_half_width: dict[str, float]           # the rig file's tolerances (core.rig_model.RigDescription)
    run_complete: bool

    def settings(self) -> tuple[Any, ...]:
        """What every block of one table must share for one stacked solve."""
        return (tuple(np.round(self.sensor_prior_sigma, 15)), self.gravity_uncertainty_mps2,
                tuple(sorted(self.rig_half_width.items())))


def save_block_information(block: BlockInformation, path: Path | str) -> Path:
    path = Path(path)
    header = {'format': BLOCK_FORMAT, 'columns': list(COLUMN_NAMES), 'rig_shift': block.rig_shift,
              'gravity_uncertainty_mps2': block.gravity_uncertainty_mps2, 'rig_half_width': block.rig_half_width,
              'run_complete': block.run_complete, 'residual_sq': block.totals.residual_sq,
              'n_used': block.totals.n_used}
    with path.open('wb') as stream:
        np.savez(stream, header=np.array(json.dumps(header)), gram=block.totals.gram, moment=block.totals.moment,
                 sensor_prior_sigma=block.sensor_prior_sigma)
    return path


def load_block_information(path: Path | str) -> BlockInformation:
    """The file ``save_block_information`` wrote; TableTermsError naming the file on anything wrong."""
    path = Path(path)
    if not path.is_file():
        raise TableTermsError(f'{path}: no such file (the sensor\'s estimator writes it with its result)')
    try:
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data['header']))
            gram, moment = np.array(data['gram'], dtype=float), np.array(data['moment'], dtype=float)
            prior = np.array(data['sensor_prior_sigma'], dtype=float)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise TableTermsError(f'{path}: not a block information file ({exc})') from exc
    if not isinstance(header, dict) or header.get('format') != BLOCK_FORMAT:
        raise TableTermsError(f'{path}: format is not {BLOCK_FORMAT}')
    if header.get('columns') != list(COLUMN_NAMES):
        raise TableTermsError(f'{path}: made for other model columns than this version\'s (core.rig_model)')
    n = len(COLUMN_NAMES)
    if gram.shape != (n, n) or moment.shape != (n,) or prior.shape != (N_PARAMETERS,) \
            or not (np.all(np.isfinite(gram)) and np.all(np.isfinite(moment))):
        raise TableTermsError(f'{path}: its arrays are not the model\'s shapes or not finite')
    totals = SumTotals(gram=gram, moment=moment, residual_sq=float(header['residual_sq']),
                       n_used=int(header['n_used']))
    return BlockInformation(totals=totals, rig_shift={k: float(v) for k, v in header['rig_shift'].items()},
                            sensor_prior_sigma=prior,
                            gravity_uncertainty_mps2=float(header['gravity_uncertainty_mps2']),
                            rig_half_width={k: float(v) for k, v in header['rig_half_width'].items()},
                            run_complete=bool(header['run_complete']))


@dataclass(frozen=True, kw_only=True)
class TableBlock:
    """One sensor's block for the table's step."""

    sensor_id: str
    azimuth_rad: float
    information: BlockInformation


def _own_tilt(estimate: ExtendedEstimate) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]] | None:
    """A block's own tilt in its own axes and its covariance without the common inputs' part."""
    if not all(t in estimate.names for t in TILT_TERMS):
        return None
    rows = [estimate.names.index(t) for t in TILT_TERMS]
    own = [j for j, t in enumerate(estimate.type_b) if t.name not in ALWAYS_TYPE_B]
    u = np.array([estimate.type_b[j].standard_uncertainty for j in own])
    c = estimate.sensitivity[np.ix_(rows, own)]
    cov = estimate.covariance[np.ix_(rows, rows)] + (c * u[None, :] ** 2) @ c.T
    return estimate.state[rows], cov


def _common_part(estimate: ExtendedEstimate) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(c of the 12 to the common inputs, their u): what moves every sensor's result alike."""
    common = [j for j, t in enumerate(estimate.type_b) if t.name in ALWAYS_TYPE_B]
    return (estimate.sensitivity[:N_PARAMETERS][:, common],
            np.array([estimate.type_b[j].standard_uncertainty for j in common]))


def chi2_survival_even_dof(chi2: float, dof: int) -> float:
    """P(χ²_dof > chi2) for an even dof = 2k: e^(−x/2) Σ_{i<k} (x/2)^i / i!, exact (the test's dof is 2(N − 1))."""
    if dof <= 0 or dof % 2:
        raise ValueError(f'dof must be even and > 0, got {dof}')
    half, term, total = 0.5 * chi2, 1.0, 1.0
    for i in range(1, dof // 2):
        term *= half / i
        total += term
    return float(min(1.0, math.exp(-half) * total))


def _pairs(values: npt.ArrayLike) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=float)]


def estimate_table(blocks: Sequence[TableBlock], *, run_id: str = '',
                   excluded: Mapping[str, str] | None = None) -> dict[str, Any]:
    """table.yaml's document from two or more blocks of one run (module doc)."""
    if len(blocks) < 2:
        raise TableTermsError(f'the table\'s terms need at least two sensors that finished, got {len(blocks)}')
    first = blocks[0]
    for block in blocks[1:]:
        if block.information.settings() != first.information.settings():
            raise TableTermsError(f'{block.sensor_id} was estimated with another rig file, site or prior than '
                                  f'{first.sensor_id}: one table\'s terms need one of each')
    info = first.information
    rig = RigDescription(half_width=info.rig_half_width, source='the run\'s rig file')
    try:
        shared = estimate_shared([b.information.totals for b in blocks],
                                 azimuths_rad=[b.azimuth_rad for b in blocks], rig=rig,
                                 gravity_uncertainty_mps2=info.gravity_uncertainty_mps2,
                                 sensor_prior_sigma=info.sensor_prior_sigma,
                                 rig_shifts=[b.information.rig_shift for b in blocks])
    except (np.linalg.LinAlgError, KeyError) as exc:     # not positive definite; a term the rig file lacks
        raise TableTermsError(f'the stacked solve of {", ".join(b.sensor_id for b in blocks)} failed: {exc}') from exc
    ids = [b.sensor_id for b in blocks]
    document: dict[str, Any] = {
        'format': TABLE_FORMAT, 'run_id': run_id, 'sensors': ids,
        'method': ('one tilt of the spin axis for the table from every sensor\'s data together, one g, one '
                   'encoder (core.shared_rig, core.table_terms); each sensor\'s result in its calibration.yaml is '
                   'from its own data only'),
    }
    if excluded:
        document['excluded'] = dict(excluded)
    document['tilt'] = _tilt_section(shared, blocks)
    sharing: dict[str, Any] = {}
    for k, block in enumerate(blocks):
        alone = shared.alone[k]
        own_u = alone.combined_sigma[:N_PARAMETERS]
        ratio = shared.sensor_combined(k) / own_u
        shift = (shared.state[shared.sensor_rows(k)] - alone.sensor_state) / own_u
        best = int(np.argmin(ratio))
        sharing[block.sensor_id] = {
            'u_c_shared_over_own': {name: float(r) for name, r in zip(PARAMETER_NAMES, ratio)},
            'largest_gain': {'parameter': PARAMETER_NAMES[best], 'u_c_lower_by': float(1.0 - ratio[best])},
            'largest_shift_over_own_u_c': float(np.max(np.abs(shift))),
            # One linearisation about each block's own timing point: how far the shared tilt moves it.
            'timing_shift_over_own_sigma': {
                name: float((shared.state[shared.index(name, k)] - alone.state[alone.names.index(name)])
                            / alone.statistical_sigma[alone.names.index(name)])
                for name in TIMING_TERMS if name in alone.names},
        }
    document['sharing'] = sharing
    document['correlation_of_results'] = _correlations(shared.alone, ids)
    return document


def _tilt_section(shared: SharedEstimate, blocks: Sequence[TableBlock]) -> dict[str, Any]:
    if not shared.tilt_estimated:
        return {'estimated': False, 'why': 'no sensor\'s own selection estimates the tilt on this plan: it is a '
                                           'type-B input of every result (its tolerance)'}
    rows = [shared.index(t) for t in TILT_TERMS]
    common = shared.state[rows]
    combined, statistical = shared.tilt_covariance(combined=True), shared.tilt_covariance(combined=False)
    assert combined is not None and statistical is not None      # the tilt is estimated
    magnitude = float(np.hypot(*common))
    per_block: dict[str, Any] = {}
    values, covariances = [], []
    for k, block in enumerate(blocks):
        own = _own_tilt(shared.alone[k])
        if own is None:
            per_block[block.sensor_id] = {'azimuth_rad': block.azimuth_rad, 'estimated': False}
            continue
        q = tilt_rotation(block.azimuth_rad)
        value, cov = q.T @ own[0], q.T @ own[1] @ q       # t = Qᵀ t_i (core.shared_rig)
        values.append(value)
        covariances.append(cov)
        entry: dict[str, Any] = {'azimuth_rad': block.azimuth_rad, 'own_axes_rad': _pairs(own[0]),
                                 'table_frame_rad': _pairs(value), 'sigma_rad': _pairs(np.sqrt(np.diag(cov)))}
        # Its direction against the common one: a wrong azimuth in the configuration turns it by the error.
        if magnitude > DIRECTION_MIN_SIGMAS * math.sqrt(float(np.max(np.linalg.eigvalsh(cov)))):
            normal = np.array([-common[1], common[0]]) / magnitude
            entry['direction_from_common_rad'] = float(math.atan2(float(normal @ value), float(common @ value)
                                                                  / magnitude))
            entry['direction_sigma_rad'] = float(math.sqrt(float(normal @ cov @ normal))
                                                 / float(np.hypot(*value)))
        per_block[block.sensor_id] = entry
    section: dict[str, Any] = {
        'estimated': True,
        'frame': 'the table\'s, at the encoder\'s angle at the first pair (tilt_x toward its x axis)',
        'value_rad': _pairs(common), 'statistical_rad': _pairs(np.sqrt(np.diag(statistical))),
        'combined_rad': _pairs(np.sqrt(np.diag(combined))), 'magnitude_rad': magnitude,
        'from_sensors': len(values), 'per_sensor': per_block,
    }
    if len(values) >= 2:
        weights = [np.linalg.inv(c) for c in covariances]
        mean = np.linalg.solve(sum(weights), sum(w @ v for w, v in zip(weights, values)))
        chi2 = float(sum((v - mean) @ w @ (v - mean) for w, v in zip(weights, values)))
        dof = 2 * (len(values) - 1)
        p_value = chi2_survival_even_dof(chi2, dof)
        section['consistency'] = {
            'chi2': chi2, 'dof': dof, 'p_value': p_value, 'consistent': p_value >= CONSISTENCY_P_VALUE,
            'test': (f'chi2 of the blocks\' own tilts about their weighted mean, each with its statistical and own '
                     f'type-B covariance; inconsistent below p = {CONSISTENCY_P_VALUE:g}: a block\'s azimuth in '
                     'the configuration is wrong (direction_from_common_rad says by how much), a block is loose, '
                     'or a sensor\'s model does not hold'),
        }
    return section


def _correlations(alone: Sequence[ExtendedEstimate], ids: Sequence[str]) -> dict[str, Any]:
    """Of each parameter of two sensors' own results: ρ through the common inputs (GUM eq. 16)."""
    parts = [_common_part(e) for e in alone]
    whole = [np.sqrt(np.diag(extended_combined_covariance(e))[:N_PARAMETERS]) for e in alone]
    out: dict[str, Any] = {}
    for i in range(len(alone)):
        for j in range(i + 1, len(alone)):
            (ci, u), (cj, _) = parts[i], parts[j]
            rho = np.sum(ci * cj * u[None, :] ** 2, axis=1) / (whole[i] * whole[j])
            listed = {name: float(r) for name, r in zip(PARAMETER_NAMES, rho) if abs(r) >= CORRELATION_LISTED}
            out[f'{ids[i]}/{ids[j]}'] = listed
    out['note'] = (f'each parameter of one sensor\'s result with the same of another\'s, through g and the '
                   f'encoder\'s scale (one value for the whole table); |rho| < {CORRELATION_LISTED:g} not listed; '
                   'the statistical parts are independent (each result rests on its own data)')
    return out


def table_document(sensors: Sequence[tuple[str, float, Path]], *, run_id: str = '') -> dict[str, Any]:
    """table.yaml of a run: ``sensors`` each (id, azimuth, the folder of its result), in the run's order.

    A sensor whose run did not complete, or that left no block information (the extended model off, its
    estimate failed), is listed under ``excluded`` with the reason; with fewer than two left the tilt is
    not estimated, and the document says why.
    """
    blocks: list[TableBlock] = []
    excluded: dict[str, str] = {}
    for sensor_id, azimuth_rad, folder in sensors:
        try:
            information = load_block_information(Path(folder) / BLOCK_INFORMATION_NAME)
        except TableTermsError as exc:
            excluded[sensor_id] = str(exc)
            continue
        if not information.run_complete:
            excluded[sensor_id] = 'its run did not complete (calibration.yaml says why)'
            continue
        blocks.append(TableBlock(sensor_id=sensor_id, azimuth_rad=float(azimuth_rad), information=information))
    if len(blocks) < 2:
        return {'format': TABLE_FORMAT, 'run_id': run_id, 'sensors': [b.sensor_id for b in blocks],
                'excluded': excluded,
                'tilt': {'estimated': False, 'why': f'{len(blocks)} of {len(sensors)} sensors finished with the '
                                                    'extended model: the table\'s terms need two'}}
    return estimate_table(blocks, run_id=run_id, excluded=excluded)


def write_table(document: Mapping[str, Any], path: Path | str) -> Path:
    path = Path(path)
    path.write_text(yaml.safe_dump(dict(document), sort_keys=False, width=110))
    return path


def table_summary(document: Mapping[str, Any]) -> dict[str, Any]:
    """summary.yaml's ``table`` entry: the tilt, whether the blocks agree, the file."""
    tilt = document['tilt']
    entry: dict[str, Any] = {'file': TABLE_NAME, 'tilt_estimated': bool(tilt['estimated'])}
    if not tilt['estimated']:
        entry['why'] = tilt['why']
        return entry
    entry.update({'tilt_rad': tilt['value_rad'], 'tilt_combined_rad': tilt['combined_rad'],
                  'from_sensors': tilt['from_sensors']})
    if 'consistency' in tilt:
        entry['blocks_agree'] = bool(tilt['consistency']['consistent'])
        entry['p_value'] = tilt['consistency']['p_value']
    return entry


def table_lines(document: Mapping[str, Any]) -> list[str]:
    """What the operator reads of table.yaml: the tilt from all sensors, and a block that disagrees."""
    tilt = document['tilt']
    excluded = document.get('excluded') or {}
    left_out = f'; left out: {", ".join(excluded)}' if excluded else ''
    if not tilt['estimated']:
        return [f'table: tilt not estimated ({tilt["why"]}){left_out}']
    x, y = (v * 1e6 for v in tilt['value_rad'])
    ux, uy = (v * 1e6 for v in tilt['combined_rad'])
    lines = [f'table: tilt ({x:.1f} ± {ux:.1f}, {y:.1f} ± {uy:.1f}) µrad from {tilt["from_sensors"]} sensors '
             f'together{left_out}']
    consistency = tilt.get('consistency')
    if consistency is not None and not consistency['consistent']:
        worst = max(((k, v) for k, v in tilt['per_sensor'].items() if 'direction_from_common_rad' in v),
                    key=lambda kv: abs(kv[1]['direction_from_common_rad'] / kv[1]['direction_sigma_rad']),
                    default=None)
        where = '' if worst is None else (
            f'; {worst[0]}\'s own tilt points {worst[1]["direction_from_common_rad"]:+.3f} ± '
            f'{worst[1]["direction_sigma_rad"]:.3f} rad from the common one: check its azimuth')
        lines.append(f'table: the blocks disagree on the tilt (chi2 {consistency["chi2"]:.1f} on '
                     f'{consistency["dof"]} dof, p {consistency["p_value"]:.1e}){where}; each sensor\'s result '
                     'is its own and stands')
    return lines
