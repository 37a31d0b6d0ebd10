#!/usr/bin/env python3
"""How far the live cell's sample stamps are from the samples' true times (issue 11, item 6).

    source .install/env.sh
    python bench/live_stamps.py RUN_DIR [RUN_DIR ...]          # run folders of simulated runs
    python bench/live_stamps.py RUN_DIR --sim-rig FILE         # the simulator ran with --rig FILE

The simulator announces ``system_time_at_sim_zero_s`` (the host's system clock at sim time 0)
in its ports line, which the runner keeps in ``logs/simulator.log``. A sample's true time on the
host clock is then anchor + t_sim / time_scale, with t_sim = j·T_s for encoder frame j and
k / (f_s (1 + δ)) + τ for IMU sample k (calib_rig.sim.rig). The encoder's TableState carries j; an
IMU message carries no counter, so k is the nearest index to its stamp, which is unambiguous while
the stamp errors stay within half a period (the tool stops with a message when they do not).

With ``--restamp``, each run's bag is copied with every IMU and encoder stamp set to its true time
and replayed (``python -m calib_rig.replay``); the difference between the live result and that
replay, in units of the live σ, is what the stamp errors alone did to the result (the noise is the
same samples' in both).

Per stream: stamp − true time over the run (median, 1st and 99th percentile, min, max), and the
quantity the reference depends on: the IMU sample's error minus the encoder's error at the same
time (the encoder's errors interpolated in time). A relative error δ makes the reference ω(t + δ):
on a ramp the centripetal input is off by 2 ω α r δ.
"""

from __future__ import annotations

import argparse
import json
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from calib_rig.bag.fields import HEAD, ImuPacker, _after_header, motor_fields, table_fields
from calib_rig.bag.reader import BagReader
from calib_rig.bag.writer import BagWriter
from calib_rig.core.cell_config import load_cell_config
from calib_rig.core.parameters import PARAMETER_NAMES
from calib_rig.core.reference import ReferenceModel
from calib_rig.sim.config import RigConfig, load_rig_config
from calib_rig.topics import TOPIC_IMU, TOPIC_MOTOR, TOPIC_REFERENCE, TOPIC_TABLE

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SIM_RIG = REPO / 'config' / 'rig' / 'sim_rig.yaml'
_U64 = np.dtype('<u8')
STATE_RUNNING = 1


class StampsError(Exception):
    pass


@dataclass(frozen=True)
class Spread:
    """Quantiles of an error, in ms."""

    median_ms: float
    p01_ms: float
    p99_ms: float
    min_ms: float
    max_ms: float

    @staticmethod
    def of(errors_s: npt.NDArray[np.float64]) -> Spread:
        q = np.percentile(errors_s * 1e3, [50, 1, 99, 0, 100])
        return Spread(*(float(v) for v in q))

    def row(self) -> str:
        return (f'{self.median_ms:+.3f} | {self.p01_ms:+.3f} … {self.p99_ms:+.3f} | '
                f'{self.min_ms:+.3f} … {self.max_ms:+.3f}')


@dataclass(frozen=True)
class RunStamps:
    run: str
    imu_rate_hz: float
    imu: Spread
    encoder: Spread
    relative: Spread            # IMU error − encoder error at the IMU sample's time
    relative_running: Spread    # the same, over the legs' RUNNING intervals only
    n_imu: int
    n_encoder: int


def _announcement(run_dir: Path) -> dict:
    log = run_dir / 'logs' / 'simulator.log'
    try:
        for line in log.read_text().splitlines():
            if line.startswith('{'):
                info = json.loads(line)
                if 'system_time_at_sim_zero_s' not in info:
                    raise StampsError(f'{log}: the simulator\'s announcement has no system_time_at_sim_zero_s '
                                      '(a run from before it was announced)')
                return info
    except OSError as exc:
        raise StampsError(f'{run_dir}: no simulator log ({exc}); a simulated run folder is needed') from None
    raise StampsError(f'{log}: no announcement line')


def _streams(bag_dir: Path) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.uint64],
                                     list[tuple[int, int]]]:
    imu_ns, table_ns, table_counter, motor = [], [], [], []
    with BagReader(bag_dir) as bag:
        topics = {bag.resolve(t): t for t in (TOPIC_IMU, TOPIC_TABLE, TOPIC_MOTOR)}
        for raw in bag.raw_messages(list(topics)):
            sec, nsec, _ = HEAD.unpack_from(raw.data, 4)
            stamp = sec * 1_000_000_000 + nsec
            kind = topics[raw.topic]
            if kind == TOPIC_IMU:
                imu_ns.append(stamp)
            elif kind == TOPIC_TABLE:
                table_ns.append(stamp)
                table_counter.append(int(np.frombuffer(raw.data, _U64, 1, _after_header(raw.data, 8))[0]))
            else:
                motor.append((stamp, raw.data[4 + 12 + int(HEAD.unpack_from(raw.data, 4)[2])]))
    return (np.array(imu_ns, np.int64), np.array(table_ns, np.int64), np.array(table_counter, np.uint64),
            motor)


def _running_mask(stamps_ns: npt.NDArray[np.int64], motor: list[tuple[int, int]]) -> npt.NDArray[np.bool_]:
    """True where the latest motor state at or before the stamp is RUNNING."""
    if not motor:
        return np.zeros(len(stamps_ns), bool)
    motor_ns = np.array([m[0] for m in motor], np.int64)
    running = np.array([m[1] == STATE_RUNNING for m in motor])
    order = np.argsort(motor_ns, kind='stable')
    idx = np.searchsorted(motor_ns[order], stamps_ns, side='right') - 1
    return (idx >= 0) & running[order][np.maximum(idx, 0)]


SETTLED_AFTER_S = 10.0   # the drivers' clocks have acquired (SampleClock): stamps within a fraction of a period


def encoder_common_error_s(table_s: npt.NDArray[np.float64], counter: npt.NDArray[np.uint64], *,
                           period_s: float, scale: float) -> float:
    """The settled encoder stamps' median error, s: what both streams share (the anchor's own error,
    the host's wakeup); the encoder's counter names each frame, so this needs no guess."""
    error_s = table_s - counter.astype(np.float64) * period_s / scale
    settled = table_s >= table_s[0] + SETTLED_AFTER_S
    return float(np.median(error_s[settled] if settled.any() else error_s))


def imu_sample_indices(run_dir: Path, imu_s: npt.NDArray[np.float64], *, true_rate_hz: float, offset_s: float,
                       scale: float, common_error_s: float = 0.0) -> npt.NDArray[np.float64]:
    """Each IMU stamp's sample index k: by the steps between consecutive stamps (the driver's offset
    changes by at most a fraction of a period from one sample to the next), anchored where the
    stamps have settled, so the first seconds' acquisition (stamps off by ms) names no wrong k.

    The anchor takes the IMU stamps' error nearest the encoder's (``common_error_s``): the IMU frames
    carry no counter into the bag, so k is known up to whole periods, and at 819.2 Hz (1.22 ms) the
    error both streams share (0.6 ms seen) is near half a period."""
    steps = np.maximum(np.rint(np.diff(imu_s) * scale * true_rate_hz), 1.0)
    k_rel = np.concatenate([[0.0], np.cumsum(steps)])
    settled = imu_s >= imu_s[0] + SETTLED_AFTER_S
    if not settled.any():
        settled = np.ones(len(imu_s), bool)
    shifted_s = (imu_s - common_error_s) * scale
    fraction = (shifted_s[settled] - offset_s) * true_rate_hz - k_rel[settled]
    k = k_rel + np.rint(np.median(fraction))
    error_periods = (shifted_s[settled] - offset_s) * true_rate_hz - k[settled]
    # The steps name each stamp's sample whatever its own error; a step misjudged would move every later
    # stamp by a whole period. A few stamps beyond half a period (at 819.2 Hz 0.61 ms: a loaded moment)
    # are real errors of those stamps; many would be a wrong naming.
    beyond = np.abs(error_periods) > 0.5
    if np.mean(beyond) > 0.01:
        raise StampsError(f'{run_dir}: {np.mean(beyond):.1%} of the settled IMU stamps are more than half a period '
                          f'from their sample time (largest {np.max(np.abs(error_periods)):.2f}): '
                          'their samples cannot be named')
    return k


def run_stamps(run_dir: Path, rig: RigConfig) -> RunStamps:
    info = _announcement(run_dir)
    anchor_s = float(info['system_time_at_sim_zero_s'])
    scale = float(info['time_scale'])
    rate_hz = float(info['imu_sample_rate_hz'])
    period_s = float(info['encoder_sample_period_s'])
    true_rate_hz = rate_hz * (1.0 + rig.imu.clock_error_ppm * 1e-6)
    offset_s = rig.imu.time_offset_s
    imu_ns, table_ns, counter, motor = _streams(run_dir / 'bag')
    if len(imu_ns) < 2 or len(table_ns) < 2:
        raise StampsError(f'{run_dir}: the bag holds {len(imu_ns)} IMU and {len(table_ns)} encoder samples')
    # Seconds since the anchor on the host clock: float64 keeps 0.1 µs over a day from the anchor.
    imu_s = (imu_ns - round(anchor_s * 1e9)).astype(np.float64) * 1e-9
    table_s = (table_ns - round(anchor_s * 1e9)).astype(np.float64) * 1e-9
    common_s = encoder_common_error_s(table_s, counter, period_s=period_s, scale=scale)
    k = imu_sample_indices(run_dir, imu_s, true_rate_hz=true_rate_hz, offset_s=offset_s, scale=scale,
                           common_error_s=common_s)
    imu_true_s = (k / true_rate_hz + offset_s) / scale
    imu_err = imu_s - imu_true_s
    table_err = table_s - counter.astype(np.float64) * period_s / scale
    order = np.argsort(table_s, kind='stable')
    encoder_err_at_imu = np.interp(imu_s, table_s[order], table_err[order])
    relative = imu_err - encoder_err_at_imu
    running = _running_mask(imu_ns, motor)
    if not running.any():
        raise StampsError(f'{run_dir}: no IMU sample in a RUNNING leg')
    return RunStamps(run=str(run_dir), imu_rate_hz=rate_hz, imu=Spread.of(imu_err), encoder=Spread.of(table_err),
                     relative=Spread.of(relative), relative_running=Spread.of(relative[running]),
                     n_imu=len(imu_ns), n_encoder=len(table_ns))


_STAMP = struct.Struct('<iI')


def _true_stamp_ns(true_s: float, anchor_ns: int) -> int:
    return anchor_ns + round(true_s * 1e9)


def restamp(run_dir: Path, rig: RigConfig, out_bag: Path, *, true_stamps: bool = True,
            imu_shift_s: float = 0.0) -> None:
    """A copy of the run's bag with each IMU and encoder sample stamped at its true time.

    The references are computed again from the restamped streams (core.reference.ReferenceModel,
    configured as the run's node was), in the recorder's order, as the node would have.
    ``true_stamps`` False keeps the stamps: the references computed again must then give the
    live result (the check that this copy is faithful). ``imu_shift_s``: the IMU's true stamps
    that much later, the encoder's true (a constant offset between the two streams' latencies,
    as a real rig has: a 34-byte burst takes 0.74 ms on a 460 800 Bd line, a 12-byte frame 0.26 ms).
    """
    config = load_cell_config(run_dir / 'cell_config.yaml')
    assert config.sampling is not None
    node = config.nodes['reference_model']
    model = ReferenceModel(config.plan, half_window_s=node['half_window_s'],
                           encoder_sample_period_s=config.sampling.encoder_sample_period_s,
                           pending_timeout_s=node['pending_timeout_s'], gravity_mps2=config.site.gravity_mps2)
    info = _announcement(run_dir)
    anchor_ns = round(float(info['system_time_at_sim_zero_s']) * 1e9)
    scale = float(info['time_scale'])
    true_rate_hz = float(info['imu_sample_rate_hz']) * (1.0 + rig.imu.clock_error_ppm * 1e-6)
    period_s = float(info['encoder_sample_period_s'])
    offset_s = rig.imu.time_offset_s
    imu_ns, table_ns, counter, _ = _streams(run_dir / 'bag')
    imu_ns = np.sort(imu_ns)
    common_s = encoder_common_error_s((table_ns - anchor_ns).astype(np.float64) * 1e-9, counter, period_s=period_s,
                                      scale=scale)
    imu_k = imu_sample_indices(run_dir, (imu_ns - anchor_ns).astype(np.float64) * 1e-9, true_rate_hz=true_rate_hz,
                               offset_s=offset_s, scale=scale, common_error_s=common_s)
    k_of_stamp = dict(zip(imu_ns.tolist(), imu_k.tolist()))
    with BagReader(run_dir / 'bag') as bag, BagWriter(out_bag, fsync=False) as out:
        imu_topic, table_topic = bag.resolve(TOPIC_IMU), bag.resolve(TOPIC_TABLE)
        motor_topic, reference_topic = bag.resolve(TOPIC_MOTOR), bag.resolve(TOPIC_REFERENCE)
        for name, topic in bag.topics.items():
            out.add_topic(name, topic.msgtype, offered_qos=topic.offered_qos, msgdef=topic.msgdef,
                          type_hash=topic.type_hash)
        template = next(bag.raw_messages([reference_topic])).data
        packer = ImuPacker(template)
        for raw in bag.raw_messages():
            data = raw.data
            if raw.topic == reference_topic:
                continue
            references = []
            if raw.topic == motor_topic:
                stamp_ns, state, leg_index = motor_fields(data)
                references = model.add_motor_state(stamp_ns=stamp_ns, state=state, leg_index=leg_index)
            if raw.topic in (imu_topic, table_topic):
                sec, nsec, _ = HEAD.unpack_from(data, 4)
                if raw.topic == imu_topic:
                    k = k_of_stamp[sec * 1_000_000_000 + nsec]
                    true_s = (k / true_rate_hz + offset_s) / scale
                else:
                    counter = int(np.frombuffer(data, _U64, 1, _after_header(data, 8))[0])
                    true_s = counter * period_s / scale
                if true_stamps:
                    shift_s = imu_shift_s if raw.topic == imu_topic else 0.0
                    sec, nsec = divmod(_true_stamp_ns(true_s + shift_s, anchor_ns), 1_000_000_000)
                    patched = bytearray(data)
                    _STAMP.pack_into(patched, 4, sec, nsec)
                    data = bytes(patched)
                if raw.topic == imu_topic:
                    references = model.add_imu(stamp_ns=sec * 1_000_000_000 + nsec)
                else:
                    references = model.add_encoder(stamp_ns=sec * 1_000_000_000 + nsec,
                                                   angle_rad=table_fields(data)[1])
            out.write(raw.topic, raw.timestamp_ns, data)
            for reference in references:
                out.write(reference_topic, raw.timestamp_ns,
                          packer.pack(reference.stamp_ns, tuple(reference.rate_rad_s.tolist()),
                                      tuple(reference.accel_mps2.tolist())))


def _parameters(calibration_yaml: Path) -> dict[str, tuple[float, float]]:
    import yaml
    document = yaml.safe_load(calibration_yaml.read_text())
    return {name: (float(p['value']), float(p['sigma'])) for name, p in document['parameters'].items()
            if p.get('value') is not None}


def _replayed(run_dir: Path, rig: RigConfig, work: Path, *, true_stamps: bool,
              imu_shift_s: float = 0.0) -> dict[str, tuple[float, float]]:
    label = ('true_stamps' if true_stamps else 'same_stamps') + (f'_imu{imu_shift_s * 1e3:+g}ms' if imu_shift_s else '')
    bag, out = work / f'bag_{label}', work / f'replay_{label}'
    if (out / 'calibration.yaml').exists():   # done already in this work folder
        return _parameters(out / 'calibration.yaml')
    restamp(run_dir, rig, bag, true_stamps=true_stamps, imu_shift_s=imu_shift_s)
    done = subprocess.run([sys.executable, '-m', 'calib_rig.replay', '--as-live', '--out', str(out), '--no-report',
                           str(bag)], capture_output=True, text=True)
    if not (out / 'calibration.yaml').exists():
        raise StampsError(f'{run_dir}: the replay of {bag} failed (exit {done.returncode}): '
                          f'{done.stderr.strip().splitlines()[-1:] or done.stdout}')
    return _parameters(out / 'calibration.yaml')


@dataclass(frozen=True)
class RestampEffect:
    """Per parameter, in units of the live σ: what the stamps did, and both results' errors from the truth."""

    stamps_sigma: dict[str, float]      # (live − replay with true stamps) / σ
    live_error_sigma: dict[str, float]  # (live − truth) / σ
    true_stamps_error_sigma: dict[str, float]


def restamp_effect(run_dir: Path, rig: RigConfig, work: Path) -> RestampEffect:
    """(live − replay with true stamps) / live σ, per parameter, and the errors from the run's truth.

    First the copy with the live stamps must replay to the live result (to 1e-9 σ), or the
    comparison would measure this tool's differences from the node rather than the stamps'.
    """
    live = _parameters(run_dir / 'calibration.yaml')
    same = _replayed(run_dir, rig, work, true_stamps=False)
    worst = max(abs(live[n][0] - same[n][0]) / live[n][1] for n in live)
    if worst > 1e-9:
        raise StampsError(f'{run_dir}: the copy with its own stamps replays {worst:.3g} σ from the live result: '
                          'the references computed again are not the node\'s')
    true = _replayed(run_dir, rig, work, true_stamps=True)
    truth = load_cell_config(run_dir / 'cell_config.yaml').truth
    if truth is None:
        raise StampsError(f'{run_dir}: no truth recorded (not a simulated run)')
    names = [n for n in PARAMETER_NAMES if n in live and n in true]
    return RestampEffect(
        stamps_sigma={n: (live[n][0] - true[n][0]) / live[n][1] for n in names},
        live_error_sigma={n: (live[n][0] - truth.value(n)) / live[n][1] for n in names},
        true_stamps_error_sigma={n: (true[n][0] - truth.value(n)) / live[n][1] for n in names})


def shift_effect(run_dir: Path, rig: RigConfig, work: Path, imu_shift_s: float) -> dict[str, float]:
    """(replay with the IMU's true stamps shifted − replay with true stamps) / live σ, per parameter."""
    live = _parameters(run_dir / 'calibration.yaml')
    true = _replayed(run_dir, rig, work, true_stamps=True)
    shifted = _replayed(run_dir, rig, work, true_stamps=True, imu_shift_s=imu_shift_s)
    return {n: (shifted[n][0] - true[n][0]) / live[n][1] for n in PARAMETER_NAMES if n in true and n in shifted}


def table(rows: list[RunStamps]) -> str:
    lines = ['| run | IMU rate | stream | median, ms | p1 … p99, ms | min … max, ms |',
             '|---|---|---|---|---|---|']
    for r in rows:
        name = Path(r.run).name
        for label, spread in (('IMU stamp − true', r.imu), ('encoder stamp − true', r.encoder),
                              ('IMU − encoder error', r.relative), ('IMU − encoder, RUNNING', r.relative_running)):
            lines.append(f'| {name} | {r.imu_rate_hz:g} Hz | {label} | {spread.row()} |')
    return '\n'.join(lines)


def effect_table(effects: dict[str, RestampEffect]) -> str:
    """Per run three rows, and over the runs the mean of each row with its standard error."""
    short = [n.replace('misalign_', 'm_') for n in PARAMETER_NAMES]
    lines = ['| run | in σ | ' + ' | '.join(short) + ' |', '|---|---|' + '---|' * len(PARAMETER_NAMES)]
    rows = (('stamps_sigma', 'live − true-stamp replay'), ('live_error_sigma', 'live − truth'),
            ('true_stamps_error_sigma', 'true-stamp replay − truth'))
    for run, effect in effects.items():
        for attr, label in rows:
            values = getattr(effect, attr)
            lines.append(f'| {Path(run).name} | {label} | '
                         + ' | '.join(f'{values.get(n, float("nan")):+.2f}' for n in PARAMETER_NAMES) + ' |')
    if len(effects) > 1:
        for attr, label in rows:
            cells = []
            for n in PARAMETER_NAMES:
                v = np.array([getattr(e, attr)[n] for e in effects.values() if n in getattr(e, attr)])
                cells.append(f'{v.mean():+.2f} ± {v.std(ddof=1) / np.sqrt(len(v)):.2f}')
            lines.append(f'| mean of {len(effects)} | {label} | ' + ' | '.join(cells) + ' |')
        for attr, label in rows[1:]:
            v = np.array([x for e in effects.values() for x in getattr(e, attr).values()])
            lines.append(f'| all | {label}: mean (e/σ)² {np.mean(v ** 2):.2f} over {len(v)}, '
                         f'|e| < 2σ {np.mean(np.abs(v) < 2) * 100:.1f} % | ' + ' |' * (len(PARAMETER_NAMES) - 1))
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('runs', nargs='+', type=Path, help='run folders of simulated runs')
    parser.add_argument('--sim-rig', type=Path, default=DEFAULT_SIM_RIG,
                        help='the rig file the simulator ran with (its imu.time_offset_s, imu.clock_error_ppm)')
    parser.add_argument('--json', type=Path, default=None, help='also write the figures as JSON here')
    parser.add_argument('--restamp', type=Path, default=None, metavar='WORK_DIR',
                        help='also replay each bag with true stamps (written under WORK_DIR/<run>/)')
    parser.add_argument('--imu-shift-ms', type=float, default=None,
                        help='with --restamp: also the effect of the IMU stamped this much late against the encoder')
    args = parser.parse_args(argv)
    effects: dict[str, RestampEffect] = {}
    shifts: dict[str, dict[str, float]] = {}
    try:
        rig = load_rig_config(args.sim_rig)
        rows = [run_stamps(run, rig) for run in args.runs]
        if args.restamp is not None:
            for run in args.runs:
                work = args.restamp / run.name
                work.mkdir(parents=True, exist_ok=False)
                effects[str(run)] = restamp_effect(run, rig, work)
                if args.imu_shift_ms is not None:
                    shifts[str(run)] = shift_effect(run, rig, work, args.imu_shift_ms * 1e-3)
    except (StampsError, FileExistsError) as exc:
        print(f'live_stamps: {exc}', file=sys.stderr)
        return 2
    print(table(rows))
    if effects:
        print()
        print(effect_table(effects))
    if shifts:
        print(f'\nIMU stamped {args.imu_shift_ms:g} ms late against the encoder: (shifted − true stamps) / σ')
        print('| run | ' + ' | '.join(PARAMETER_NAMES) + ' |')
        print('|---|' + '---|' * len(PARAMETER_NAMES))
        for run, shift in shifts.items():
            print(f'| {Path(run).name} | ' + ' | '.join(f'{shift[n]:+.2f}' for n in PARAMETER_NAMES) + ' |')
    if args.json is not None:
        args.json.write_text(json.dumps([{**vars(r), **{k: vars(getattr(r, k)) for k in
                                                         ('imu', 'encoder', 'relative', 'relative_running')}}
                                         for r in rows] + ([{run: vars(e) for run, e in effects.items()}]
                                                           if effects else []),
                                        indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
