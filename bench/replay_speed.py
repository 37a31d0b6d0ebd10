"""Offline re-estimation speed (multiple of real time) and peak memory, on long 819.2 Hz bags.

    source .install/env.sh && python bench/replay_speed.py [--minutes 5 10] [--runs 3] [--rate-hz 819.2]
                                                          [--work DIR] [--write]

For each length a bag is generated once (bench/synthetic_bag.py: the three
streams the replay reads, 819.2 Hz IMU, the default plan's holds stretched,
written with BagWriter; cached in --work), then replayed ``--runs`` times in
fresh processes, three ways:

- ``estimate``: calib_rig.replay.replay(..., report=False) in a child process,
  timed inside it (after the imports): bag → pairs → calibration.yaml;
- ``with report``: the same with report.md and the three plots;
- ``CLI``: ``python -m calib_rig.replay BAG --out DIR`` end to end, timed from
  outside (interpreter start, imports, report and plots included).

Real-time factor = the bag's span / the time taken (wall clock; CPU time of
the process alongside, since other work on the machine stretches the wall
clock; for the CLI the child's user + system time from os.wait4).
Peak memory = ru_maxrss of the child (os.wait4), and for the in-process
runs also its RSS before the replay (interpreter and imports). Medians of the
runs are printed as a Markdown table; --write appends it to bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO))
SEED = 819


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def child(bag: str, out: str, report: bool) -> None:
    """One replay in this process; prints what it measured as JSON."""
    before = _rss_mb()
    from calib_rig.replay import replay  # the imports count as 'before', not as the replay
    imported = _rss_mb()
    wall, cpu = time.perf_counter(), time.process_time()
    result = replay(bag, out_dir=out, report=report)
    print(json.dumps({'wall_s': time.perf_counter() - wall, 'cpu_s': time.process_time() - cpu,
                      'span_s': result.data_span_s, 'n_pairs': result.n_pairs, 'rss_start_mb': before,
                      'rss_imported_mb': imported, 'rss_peak_mb': _rss_mb(),
                      'verdict': result.outcome.calibration.verdict}))


def _run(argv: list[str]) -> tuple[float, float, float, str]:
    """(wall s, CPU s, peak RSS MB, stdout) of one child process."""
    start = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, 'MPLBACKEND': 'Agg'})
    out = proc.stdout.read()
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f'{" ".join(argv)} failed ({proc.returncode}): {err.strip()[-2000:]}')
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024.0, out


def generate(bag: str, minutes: float, rate_hz: float) -> None:
    """Child mode: write the synthetic bag (its memory stays out of the parent, whose peak RSS the
    replay children would otherwise inherit: Linux carries ru_maxrss across fork and exec)."""
    from synthetic_bag import write_synthetic_bag
    started = time.perf_counter()
    made = write_synthetic_bag(bag, duration_s=minutes * 60.0, rate_hz=rate_hz, seed=SEED)
    print(f'generated {bag} ({made["counts"]}, {made["span_s"]:.0f} s) in {time.perf_counter() - started:.0f} s',
          file=sys.stderr)


def bench(minutes: float, *, runs: int, rate_hz: float, work: Path) -> dict:
    bag = work / f'synthetic_{minutes:g}min_{rate_hz:g}Hz_seed{SEED}'
    if not (bag / 'metadata.yaml').is_file():
        shutil.rmtree(bag, ignore_errors=True)
        subprocess.run([sys.executable, str(Path(__file__).resolve()), '--generate', str(bag), str(minutes),
                        str(rate_hz)], check=True)
    size_mb = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
    rows = {'estimate': [], 'with report': [], 'CLI': []}
    for k in range(runs):
        for mode, report in (('estimate', False), ('with report', True)):
            out = work / f'out_{minutes:g}_{mode.replace(" ", "_")}_{k}'
            shutil.rmtree(out, ignore_errors=True)
            _, _, peak, text = _run([sys.executable, str(Path(__file__).resolve()), '--child', str(bag), str(out)]
                                 + (['--report'] if report else []))
            rows[mode].append({**json.loads(text.strip().splitlines()[-1]), 'child_peak_mb': peak})
        out = work / f'out_{minutes:g}_cli_{k}'
        shutil.rmtree(out, ignore_errors=True)
        wall, cpu, peak, text = _run([sys.executable, '-m', 'calib_rig.replay', str(bag), '--out', str(out)])
        span = rows['estimate'][-1]['span_s']
        rows['CLI'].append({'wall_s': wall, 'cpu_s': cpu, 'span_s': span, 'child_peak_mb': peak})
        print(f'{minutes:g} min run {k + 1}/{runs}: estimate {rows["estimate"][-1]["wall_s"]:.2f} s, with report '
              f'{rows["with report"][-1]["wall_s"]:.2f} s, CLI {wall:.2f} s; load {os.getloadavg()[0]:.1f}',
              file=sys.stderr)
    med = lambda mode, key: statistics.median(r[key] for r in rows[mode])  # noqa: E731
    return {'minutes': minutes, 'bag': str(bag), 'size_mb': size_mb, 'span_s': rows['estimate'][0]['span_s'],
            'n_pairs': rows['estimate'][0]['n_pairs'], 'rows': rows,
            'median': {mode: {key: med(mode, key) for key in ('wall_s', 'cpu_s', 'child_peak_mb')} for mode in rows},
            'rss_imported_mb': med('estimate', 'rss_imported_mb'), 'rss_peak_mb': med('estimate', 'rss_peak_mb')}


def table(results: list[dict], *, runs: int, rate_hz: float, load: tuple[float, float]) -> str:
    lines = [f'| bag | mode | wall (median of {runs}) | × real time | CPU | × real time (CPU) | peak RSS |',
             '|---|---|---|---|---|---|---|']
    for r in results:
        for mode, m in r['median'].items():
            cpu = m['cpu_s']
            cpu_text = (f'{cpu:.2f} s', f'{r["span_s"] / cpu:.0f}×')
            lines.append(f'| {r["minutes"]:g} min ({r["span_s"]:.0f} s, {r["n_pairs"]} pairs, {r["size_mb"]:.0f} MB) '
                         f'| {mode} | {m["wall_s"]:.2f} s | {r["span_s"] / m["wall_s"]:.0f}× | {cpu_text[0]} '
                         f'| {cpu_text[1]} | {m["child_peak_mb"]:.0f} MB |')
    lines.append('')
    lines.append('Memory of the in-process estimate: ' + '; '.join(
        f'{r["minutes"]:g} min: {r["rss_imported_mb"]:.0f} MB after the imports, {r["rss_peak_mb"]:.0f} MB peak'
        for r in results) + '.')
    lines.append(f'IMU {rate_hz:g} Hz; {os.cpu_count()} CPUs; load average {load[0]:.1f} at the start, '
                 f'{load[1]:.1f} at the end (other work on the machine stretches the wall clock; the CPU column '
                 'does not stretch).')
    return '\n'.join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--minutes', type=float, nargs='+', default=[5.0, 10.0])
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--rate-hz', type=float, default=819.2)
    parser.add_argument('--work', type=Path, default=Path(tempfile.gettempdir()) / 'calib_rig_replay_bench')
    parser.add_argument('--write', action='store_true', help='append the table to bench/RESULTS.md')
    parser.add_argument('--child', nargs=2, metavar=('BAG', 'OUT'), help=argparse.SUPPRESS)
    parser.add_argument('--report', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--generate', nargs=3, metavar=('BAG', 'MINUTES', 'RATE_HZ'), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child, report=args.report)
        return 0
    if args.generate:
        generate(args.generate[0], float(args.generate[1]), float(args.generate[2]))
        return 0
    args.work.mkdir(parents=True, exist_ok=True)
    load_start = os.getloadavg()[0]
    results = [bench(m, runs=args.runs, rate_hz=args.rate_hz, work=args.work) for m in args.minutes]
    text = table(results, runs=args.runs, rate_hz=args.rate_hz, load=(load_start, os.getloadavg()[0]))
    print(text)
    if args.write:
        command = ' '.join(['python', 'bench/replay_speed.py'] + sys.argv[1:])
        section = (f'\n## Offline replay speed and memory ({time.strftime("%Y-%m-%d")})\n\n'
                   f'Command: `source .install/env.sh && {command}`\n\n{text}\n')
        results_md = HERE / 'RESULTS.md'
        if not results_md.exists():
            results_md.write_text('# Benchmark results\n\n'
                                  'Each section: what was measured, the exact command, the numbers.\n')
        with results_md.open('a') as stream:
            stream.write(section)
    return 0


if __name__ == '__main__':
    sys.exit(main())
