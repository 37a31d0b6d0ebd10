"""``python -m calib_rig.sim``: serve the simulated rig on pseudo-terminals until SIGINT/SIGTERM.

    python -m calib_rig.sim --truth config/truth/default.yaml --seed 1 \\
        --config config/rig/sim_rig.yaml --imu-rate-hz 200 --ports-file /tmp/ports.json

With ``--sensors N`` the table carries N sensors (the rig file's ``sensors`` list, or N copies
of its one sensor evenly round the table), each on its own IMU pty; ``--truth`` is given once
per sensor, in order, and sensors without one get the default truth. The announcement's
``imu`` is then the list of IMU ports and ``sensor_ids`` their sensors, in the same order.

The port paths (and the sampling the drivers must be configured with) are
written as one JSON object, which is also YAML, to --ports-file (atomically:
a temporary file renamed into place; removed again on a clean exit) and to
stdout. Exit status: 0 after SIGINT/SIGTERM, 2 for a bad argument (one line
on stderr naming it), 1 if the server loop died.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from pathlib import Path
from typing import NoReturn

from calib_rig.core.errors import ParameterFileError
from calib_rig.core.parameters import load_truth
from calib_rig.process import end_with_runner
from calib_rig.sim.config import (
    IMU_MAX_SAMPLE_RATE_HZ,
    IMU_MIN_SAMPLE_RATE_HZ,
    MAX_SENSORS,
    RigConfig,
    load_rig_config,
    with_imu_rate,
    with_sensor_count,
)
from calib_rig.sim.errors import SimError
from calib_rig.sim.pty_server import RigPtyServer
from calib_rig.sim.rig import SimulatedRig

PROG = 'python -m calib_rig.sim'
REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_TRUTH = REPO_ROOT / 'config' / 'truth' / 'default.yaml'


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, not argparse's usage block
        raise _UsageError(message)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description='Serve the simulated calibration rig on pseudo-terminals.')
    parser.add_argument('--truth', type=Path, action='append', default=None,
                        help=f'injected sensor errors and noise; once per sensor, in order (default for a '
                             f'sensor without one: {DEFAULT_TRUTH})')
    parser.add_argument('--sensors', type=int, default=1,
                        help=f'sensors on the table, 1..{MAX_SENSORS} (default: 1)')
    parser.add_argument('--seed', type=int, default=0, help='noise seed (default: 0)')
    parser.add_argument('--config', type=Path, default=None,
                        help='rig parameters, e.g. config/rig/sim_rig.yaml (default: built-in, the same values)')
    parser.add_argument('--imu-rate-hz', type=float, default=None,
                        help=f'IMU sample rate, {IMU_MIN_SAMPLE_RATE_HZ:g}..{IMU_MAX_SAMPLE_RATE_HZ:g} Hz '
                             '(default: the config\'s)')
    parser.add_argument('--time-scale', type=float, default=1.0, help='sim seconds per wall second (default: 1)')
    parser.add_argument('--ports-file', type=Path, default=None, help='where to write the port paths (JSON)')
    return parser


def _setup(argv: list[str] | None) -> tuple[argparse.Namespace, SimulatedRig]:
    args = _parser().parse_args(argv)
    if not 1 <= args.sensors <= MAX_SENSORS:
        raise _UsageError(f'--sensors {args.sensors} is outside 1..{MAX_SENSORS}')
    truth_files = args.truth or []
    if len(truth_files) > args.sensors:
        raise _UsageError(f'{len(truth_files)} --truth files for {args.sensors} sensor'
                          f'{"s" if args.sensors > 1 else ""}: give at most one per sensor')
    truths = [load_truth(path) for path in truth_files]
    if len(truths) < args.sensors:
        default = load_truth(DEFAULT_TRUTH)
        truths += [default] * (args.sensors - len(truths))
    config = load_rig_config(args.config) if args.config is not None else RigConfig()
    config = with_sensor_count(config, args.sensors)
    if args.imu_rate_hz is not None:
        if not IMU_MIN_SAMPLE_RATE_HZ <= args.imu_rate_hz <= IMU_MAX_SAMPLE_RATE_HZ:
            raise _UsageError(f'--imu-rate-hz {args.imu_rate_hz:g} is outside '
                              f'{IMU_MIN_SAMPLE_RATE_HZ:g}..{IMU_MAX_SAMPLE_RATE_HZ:g} Hz')
        config = with_imu_rate(config, args.imu_rate_hz)
    if not args.time_scale > 0:
        raise _UsageError(f'--time-scale {args.time_scale:g} must be > 0')
    return args, SimulatedRig(config=config, truth=truths, seed=args.seed)


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    tmp.write_text(text)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    end_with_runner()
    try:
        args, rig = _setup(argv)
    except (_UsageError, ParameterFileError, SimError) as exc:
        print(f'{PROG}: error: {exc}', file=sys.stderr)
        return 2

    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())

    server = RigPtyServer(rig, time_scale=args.time_scale)
    ports = server.start()
    ports_file_written = False
    try:
        sensors = {'sensor_ids': list(rig.sensor_ids)} if rig.n_sensors > 1 else {}
        info = {**ports.as_dict(), **sensors, 'encoder_sample_period_s': rig.config.encoder.sample_period_s,
                'imu_sample_rate_hz': rig.config.imu.sample_rate_hz, 'time_scale': args.time_scale,
                'system_time_at_sim_zero_s': server.system_time_at_sim_zero_s, 'pid': os.getpid()}
        text = json.dumps(info)
        if args.ports_file is not None:
            try:
                _write_atomically(args.ports_file, text + '\n')
                ports_file_written = True
            except OSError as exc:
                print(f'{PROG}: error: cannot write --ports-file {args.ports_file}: {exc}', file=sys.stderr)
                return 2
        print(text, flush=True)
        while not stop.wait(0.1):
            if not server.running:
                print(f'{PROG}: error: the rig server stopped: {server.error!r}', file=sys.stderr)
                return 1
        return 0
    finally:
        server.stop()
        if ports_file_written:
            args.ports_file.unlink(missing_ok=True)  # stale paths must not outlive the ptys


if __name__ == '__main__':
    sys.exit(main())
