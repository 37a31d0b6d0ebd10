"""``python -m calib_rig.replay``: the options, the summary a person reads, and the exit status."""

from __future__ import annotations

import argparse
import sys
from importlib import import_module
from pathlib import Path

from calib_rig.core.calibration import NOISE_MODELS
from calib_rig.core.errors import CalibRigError
from calib_rig.core.node_params import parameter_table
from calib_rig.core.table_terms import table_lines
from calib_rig.replay.run import ReplayResult, replay, replay_run


def _legs(text: str) -> list[int]:
    try:
        legs = [int(part) for part in text.split(',') if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'--legs wants leg indices like 0,1, not {text!r}') from None
    if not legs or any(k < 0 for k in legs):
        raise argparse.ArgumentTypeError(f'--legs wants leg indices like 0,1, not {text!r}')
    return legs


def _pair_memory_s(text: str) -> float:
    """Checked by the estimator node's own rule (core.node_params)."""
    try:
        return float(parameter_table('estimator')['pair_memory_s'].check(float(text), where='--pair-memory-s'))
    except (ValueError, CalibRigError) as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def summary_lines(result: ReplayResult) -> list[str]:
    calibration = result.outcome.calibration
    s = result.settings
    legs = ','.join(map(str, calibration.estimator.get('legs', [])))
    lines = [f'replay: {result.bag}: {sum(result.messages.values())} messages, {result.n_pairs} pairs '
             f'({", ".join(f"{k} {v}" for k, v in result.rejected.items() if v) or "none rejected"}); legs {legs}; '
             f'noise {s.noise_model}; settings {s.source}',
             f'replay: {result.data_span_s:.1f} s of data in {result.elapsed_s:.2f} s '
             f'({result.real_time_factor:.0f}x real time)',
             f'calibration {calibration.verdict.upper()}; rank {calibration.observability.get("rank")}/12; '
             f'written to {result.out_dir / "calibration.yaml"}']
    extended = result.outcome.extended
    if extended is not None and s.rig is not None and s.site is not None:
        determined = [n for n in extended.estimated_rig_terms if extended.determined[n]]
        lines.append(f'rig terms ({s.rig.source}; g {s.site.gravity_mps2:.5f} ± {s.site.gravity_uncertainty_mps2:.2g} '
                     f'm/s², {s.site.how}): estimated {len(extended.estimated_rig_terms)}, determined '
                     f'{", ".join(determined) or "none"}; type-B {", ".join(t.name for t in extended.type_b)}')
    if calibration.run_complete and calibration.verdict_reasons:
        lines.append(f'not passed: {"; ".join(calibration.verdict_reasons)}')
    if not calibration.run_complete:
        lines.append(f'run INCOMPLETE: {calibration.incomplete_reason}. Overall verdict inconclusive, never pass; '
                     f'{"; ".join(calibration.verdict_reasons[1:])}')
    evidence = calibration.evidence
    if evidence is not None:
        lines.append(f'evidence: {", ".join(evidence["files"])} sha256 {evidence["content_sha256"]} '
                     f'({evidence["messages"]} messages in the bag); CRC-32 {evidence.get("crc", "not checked")}')
    undetermined = [p.name for p in calibration.parameters if not p.observable]
    if undetermined:
        lines.append(f'not determined by these data: {", ".join(undetermined)}')
    lines += [f'note: {n}' for n in result.notes]
    if result.live is not None:
        lines.append(result.live.line())
        lines += [f'  {n}' for n in result.live.explanation]
    return lines


def main(argv: list[str] | None = None) -> int:
    # The package's docstring is the tool's description, one line of it as --help shows it.
    description = (import_module(__package__).__doc__ or '').split('\n')[0]
    parser = argparse.ArgumentParser(prog='python -m calib_rig.replay', description=description)
    parser.add_argument('bag', type=Path, help='the run\'s bag (folder with metadata.yaml, or the .mcap file)')
    parser.add_argument('--out', type=Path, required=True, help='output folder (new or empty)')
    parser.add_argument('--noise-model', choices=NOISE_MODELS, default=None,
                        help='R from the rest holds (static) or from the spec (appendix_c); default: as the live run')
    parser.add_argument('--legs', type=_legs, default=None, help='use only these legs, e.g. 0 or 0,1 (default: all)')
    parser.add_argument('--sensor-spec', type=Path, default=None, help='sensor specification (default: as recorded)')
    parser.add_argument('--plan', type=Path, default=None, help='test plan (default: as recorded)')
    parser.add_argument('--truth', type=Path, default=None, help='simulation truth file (default: as recorded)')
    parser.add_argument('--pair-memory-s', type=_pair_memory_s, default=None,
                        help='memory bound of the pairing, s of samples (default: as recorded, else the node\'s)')
    parser.add_argument('--as-live', action='store_true',
                        help='leave out the first pairs the live estimator did not hear (when its ErrorState says so)')
    parser.add_argument('--no-report', action='store_true', help='calibration.yaml only: no report.md, no plots')
    rig = parser.add_mutually_exclusive_group()
    rig.add_argument('--rig-terms', dest='rig_terms', action='store_true', default=None,
                     help='estimate the rig terms with the 12 and state the GUM budget (default: as the live run)')
    rig.add_argument('--no-rig-terms', dest='rig_terms', action='store_false',
                     help='the 12-state result, whatever the live run did')
    parser.add_argument('--rig-tolerances', type=Path, default=None,
                        help='the rig file for the rig terms (default: as recorded)')
    parser.add_argument('--site', type=Path, default=None, help='the site, local g (default: as recorded)')
    which = parser.add_mutually_exclusive_group()
    which.add_argument('--sensor', default='',
                       help='of a run with several sensors, the one to re-estimate (its id, e.g. sensor_2)')
    which.add_argument('--all-sensors', action='store_true',
                       help='of a run with several sensors, every one (into OUT/sensors/<id>/) and the table\'s terms '
                            'from all of them (OUT/table.yaml), as the live run wrote them')
    args = parser.parse_args(argv)
    options = dict(noise_model=args.noise_model, legs=args.legs, sensor_spec=args.sensor_spec, plan=args.plan,
                   truth=args.truth, pair_memory_s=args.pair_memory_s, as_live=args.as_live,
                   report=not args.no_report, rig_terms=args.rig_terms, rig_tolerances=args.rig_tolerances,
                   site=args.site)
    try:
        if args.all_sensors:
            run = replay_run(args.bag, out_dir=args.out, **options)
        else:
            result = replay(args.bag, out_dir=args.out, sensor=args.sensor, **options)
    except (CalibRigError, ValueError) as exc:
        print(f'replay: {" ".join(str(exc).split())}', file=sys.stderr)
        return 1
    if not args.all_sensors:
        print('\n'.join(summary_lines(result)))
        return 0
    for sensor_id, result in run.sensors.items():
        print('\n'.join(f'{sensor_id}: {line}' for line in summary_lines(result)))
    print('\n'.join(table_lines(run.table)))
    print(f'table: written to {run.table_path}')
    return 0
