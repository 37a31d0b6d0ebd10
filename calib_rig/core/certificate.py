"""The certificate section of a run's report: who, when, with what, and each result with its expanded uncertainty.

What a calibration laboratory puts on a certificate, from what the run folder already holds:
the sensor (its identity as far as the device tells it), the operator, the date, the software
version, the SHA-256 of every configuration file the run read (plan, sensor spec, params, rig,
site, truth: the texts recorded in cell_config.yaml), the bag's content hash (its evidence),
the local gravity used and how it was obtained, and every parameter with U = k·u at k = 2.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from datetime import UTC, datetime
from typing import Any

from calib_rig.core.cell_config import CellConfig
from calib_rig.core.parameters import PARAMETER_NAMES, PARAMETER_UNITS

COVERAGE_FACTOR = 2.0


def certificate_markdown(*, calibration: Mapping[str, Any], config: CellConfig, operator: str,
                         software_version: str, sensor_identity: str, when: datetime | None = None) -> str:
    """The section as Markdown; ``calibration`` is the parsed calibration.yaml document."""
    when = when or datetime.now(UTC)
    lines = ['', '## Certificate', '',
             '| item | value |', '|---|---|',
             f'| sensor | {sensor_identity} |',
             f'| specification | {config.spec.name} ({config.files["sensor_spec"].path}) |',
             f'| operator | {operator or "not given (--operator)"} |',
             f'| date (UTC) | {when.strftime("%Y-%m-%d %H:%M:%S")} |',
             f'| run | {config.run_id} |',
             f'| software | calib_rig {software_version} |',
             f'| local gravity | {config.site.gravity_mps2:.6f} m/s², u = {config.site.gravity_uncertainty_mps2:.2g} '
             f'm/s² ({config.site.how}) |',
             f'| verdict | {calibration.get("verdict", {}).get("overall", "?")} |']
    run = calibration.get('run') or {}
    if run and not run.get('complete', True):
        lines.append(f'| run complete | no: {run.get("reason", "")} |')
    evidence = calibration.get('evidence') or {}
    if evidence:
        missing = evidence.get('pairs_missing_from_bag')
        lost = (f'; {missing} of the pairs this result used are not in the bag (the recorder lost them: its '
                'replay cannot equal this result)' if missing else '')
        lines.append(f'| evidence (bag) | {evidence.get("bag", "")}: sha256 {evidence.get("content_sha256", "")}, '
                     f'{evidence.get("messages", "?")} messages, CRC-32 {evidence.get("crc", "")}{lost} |')
    for kind, recorded in sorted(config.files.items()):
        digest = hashlib.sha256(recorded.text.encode()).hexdigest()
        lines.append(f'| {kind} file | {recorded.path}: sha256 {digest} |')
    # With a rig budget (calibration.yaml's uncertainty:) u is the combined standard uncertainty u_c.
    budget = (calibration.get('uncertainty') or {}).get('parameters') or {}
    what_u = ('u is the combined standard uncertainty u_c of the budget (statistical and type-B, GUM)' if budget
              else 'u is the standard uncertainty the estimate reports')
    lines += ['', f'Results with their expanded uncertainty U = k·u, k = {COVERAGE_FACTOR:g} (about 95 % '
                  f'for a normal distribution); {what_u}.', '',
              '| parameter | value | u (1σ) | U (k = 2) | unit |', '|---|---:|---:|---:|---|']
    parameters = calibration.get('parameters') or {}
    for name in PARAMETER_NAMES:
        entry = parameters.get(name) or {}
        if not entry.get('observable') or entry.get('value') is None:
            lines.append(f'| {name} | not determined | – | – | {PARAMETER_UNITS[name]} |')
            continue
        sigma = float(budget[name]['combined']) if name in budget else float(entry['sigma'])
        lines.append(f'| {name} | {float(entry["value"]):.6g} | {sigma:.3g} | {COVERAGE_FACTOR * sigma:.3g} | '
                     f'{PARAMETER_UNITS[name]} |')
    return '\n'.join(lines) + '\n'
