"""The estimator's settings as the run records them, so that its bag re-estimates alone.

The live estimator node publishes this document once, latched, on
``calibration/config`` (std_msgs/String, YAML); the recorder keeps it in the
bag like every other topic of the cell. It holds what the final result
depends on besides the pairs: the noise model, the pairing's memory bound, the IMU
rate (for the CRB prediction in the report) and the *text* of the plan, the
sensor specification and (in simulation) the truth file, so a bag copied
anywhere, or recovered after a crash, still says how its run was computed::

    format: calib_rig.estimator_config/1
    run_id: 20261213-173012
    noise_model: static
    imu_rate_hz: 200.0
    pair_memory_s: 60.0
    finish_grace_s: 2.0
    estimate_rig_terms: false             # true: the extended estimate with the rig file and the site below
    files:
      plan: {path: /abs/config/plans/short.yaml, text: "name: short ..."}
      sensor_spec: {path: ..., text: ...}
      truth: {path: ..., text: ...}         # simulation only
      site: {path: ..., text: ...}          # local g and its uncertainty (core.site)
      rig_tolerances: {path: ..., text: ...}   # the rig file (core.rig_model)
      cell_config: {path: ..., text: ...}   # the run's whole core.cell_config document
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from calib_rig.core.cell_config import CellConfig
from calib_rig.core.errors import ParameterFileError
from calib_rig.core.node_params import defaults

FORMAT = 'calib_rig.estimator_config/1'
DEFAULT_PAIR_MEMORY_S = float(defaults('estimator')['pair_memory_s'])
FILE_KINDS = ('plan', 'sensor_spec', 'truth', 'site', 'rig_tolerances', 'cell_config')


@dataclass(frozen=True)
class RecordedFile:
    path: str
    text: str


@dataclass(frozen=True, kw_only=True)
class EstimatorConfig:
    noise_model: str
    imu_rate_hz: float
    pair_memory_s: float
    finish_grace_s: float
    run_id: str = ''
    leg_end_guard_s: float = 0.0     # 0: what a bag recorded before the guard existed used
    estimate_rig_terms: bool = False   # False: what a bag recorded before the extended estimate was live used
    files: dict[str, RecordedFile] = field(default_factory=dict)   # kind (FILE_KINDS) → file

    def to_yaml(self) -> str:
        document = {'format': FORMAT, 'run_id': self.run_id, 'noise_model': self.noise_model,
                    'imu_rate_hz': float(self.imu_rate_hz), 'pair_memory_s': float(self.pair_memory_s),
                    'finish_grace_s': float(self.finish_grace_s), 'leg_end_guard_s': float(self.leg_end_guard_s),
                    'estimate_rig_terms': bool(self.estimate_rig_terms),
                    'files': {kind: {'path': f.path, 'text': f.text} for kind, f in self.files.items()}}
        return yaml.safe_dump(document, sort_keys=False, width=100)

    def write_files(self, folder: Path | str) -> dict[str, Path]:
        """Each recorded file as ``folder/<kind>.yaml``; kind → path written."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        written = {}
        for kind, recorded in self.files.items():
            path = folder / f'{kind}.yaml'
            path.write_text(recorded.text)
            written[kind] = path
        return written


def estimator_config(cell: CellConfig, *, noise_model: str, pair_memory_s: float,
                     finish_grace_s: float, leg_end_guard_s: float,
                     estimate_rig_terms: bool = False) -> EstimatorConfig:
    """The estimator's document for this run, from the texts the runner read (nothing is read again).

    The whole cell configuration goes along as ``cell_config``: the evidence of what the run was.
    """
    sampling, _ = cell.require_devices()
    files = {kind: RecordedFile(cell.files[kind].path, cell.files[kind].text)
             for kind in ('plan', 'sensor_spec', 'truth', 'site', 'rig_tolerances') if kind in cell.files}
    files['cell_config'] = RecordedFile(cell.source, cell.to_yaml())
    return EstimatorConfig(noise_model=noise_model, imu_rate_hz=float(sampling.imu_rate_hz),
                           pair_memory_s=float(pair_memory_s), finish_grace_s=float(finish_grace_s),
                           leg_end_guard_s=float(leg_end_guard_s), estimate_rig_terms=bool(estimate_rig_terms),
                           run_id=cell.run_id, files=files)


def parse_estimator_config(text: str, *, source: str) -> EstimatorConfig:
    """The document back; ParameterFileError naming ``source`` if it is not one."""
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterFileError(f'{source}: estimator config is not valid YAML '
                                 f'({" ".join(str(exc).split())})') from None
    if not isinstance(document, dict) or document.get('format') != FORMAT:
        found = document.get('format') if isinstance(document, dict) else type(document).__name__
        raise ParameterFileError(f'{source}: not an estimator config of format {FORMAT} (found {found!r})')
    try:
        files = {kind: RecordedFile(str(item['path']), str(item['text']))
                 for kind, item in (document.get('files') or {}).items() if kind in FILE_KINDS}
        return EstimatorConfig(noise_model=str(document['noise_model']), imu_rate_hz=float(document['imu_rate_hz']),
                               # Bags before the pairing merged by stamp recorded a timeout instead: the
                               # bound is then the default (within it, the merge gives up nothing).
                               pair_memory_s=float(document.get('pair_memory_s', DEFAULT_PAIR_MEMORY_S)),
                               finish_grace_s=float(document['finish_grace_s']),
                               # Bags before the leg-end guard left no pair out: replayed as they ran.
                               leg_end_guard_s=float(document.get('leg_end_guard_s', 0.0)),
                               estimate_rig_terms=_flag(document.get('estimate_rig_terms', False),
                                                        key='estimate_rig_terms', source=source),
                               run_id=str(document.get('run_id') or ''), files=files)
    except (KeyError, TypeError, ValueError) as exc:
        raise ParameterFileError(f'{source}: estimator config lacks or mangles {exc}') from None


def _flag(value: object, *, key: str, source: str) -> bool:
    if not isinstance(value, bool):
        raise ParameterFileError(f'{source}: estimator config {key} is {value!r}, expected true or false')
    return value
