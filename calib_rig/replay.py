"""Offline re-estimation: a run's bag through the live estimator's data path, without DDS.

    python -m calib_rig.replay BAG --out DIR [--noise-model static|appendix_c] [--legs 0,1]
                               [--sensor-spec FILE] [--plan FILE] [--truth FILE] [--pair-timeout-s S]
                               [--as-live] [--no-report]

What the live estimator node does at the end of a run, from the bag:

1. ``imu/data_raw``, ``imu/reference`` and ``motor/state`` in the recorded
   order through core.collector.PairCollector: the same pairing by stamp and
   the same leg tagging as the node, so the same pairs;
2. core.calibration.calibrate with the settings the live node had, which the
   node recorded on ``calibration/config`` (core.run_config: noise model,
   pairing timeout, IMU rate, and the texts of its plan, sensor spec and
   truth files, written to ``DIR/config/``). Options replace any of them:
   another noise model, a subset of legs (with one leg the result says which
   parameters that leg cannot determine), another spec;
3. ``DIR/calibration.yaml``, ``report.md`` and the plots, as the live run
   folder has them;
4. the re-estimate against the live result recorded in the bag
   (``calibration/result``): the same to 1e-9 relative when the estimator
   heard every pair the recorder did. If not, the estimator's recorded
   ErrorState stream (samples used at each stamp) says which pairs it did not
   have, and ``--as-live`` leaves them out when they are the first ones (an
   estimator that started listening after the plan started).

Memory stays flat whatever the bag's length: the kept pairs go to a spool
file in DIR, 72 bytes each, and calibrate reads them back in pieces.

Speed: the bag's MCAP chunks are scanned directly (calib_rig.bag.reader
``records``), and the three topics' few fields read at their CDR offsets;
each topic's first message is checked against rosbags' deserializer, and a
topic recorded with another definition of its type is decoded with the bag's
own (embedded) definition instead, so an old bag still replays when the
fields the replay reads are still there.

Bad input (not a bag, no cell topics, a truncated MCAP, a type unknown or
not the cell's) is one line naming the file and the problem, exit status 1;
the input is only ever read.
"""

from __future__ import annotations

import argparse
import math
import shutil
import struct
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from calib_rig.bag.errors import BagError, MessageDefinitionError
from calib_rig.bag.reader import BagReader
from calib_rig.core.calibration import CHUNK_PAIRS, NOISE_MODELS, PairedSamples, RunOutcome, calibrate
from calib_rig.core.collector import PairCollector
from calib_rig.core.errors import CalibRigError
from calib_rig.core.estimator import saturated_readings
from calib_rig.core.parameters import PARAMETER_NAMES, load_truth
from calib_rig.core.plan import load_plan
from calib_rig.core.results import write_calibration
from calib_rig.core.run_config import EstimatorConfig, parse_estimator_config
from calib_rig.core.spec import load_spec

# The cell's relative topic names (calib_rig.nodes.common, which imports rclpy; a test keeps them equal).
TOPIC_IMU = 'imu/data_raw'
TOPIC_REFERENCE = 'imu/reference'
TOPIC_MOTOR = 'motor/state'
TOPIC_CONFIG = 'calibration/config'
TOPIC_RESULT = 'calibration/result'
TOPIC_ERROR_STATE = 'calibration/error_state'
IMU_TYPE = 'sensor_msgs/msg/Imu'
MOTOR_TYPE = 'calib_rig_msgs/msg/MotorState'
EXPECTED_TYPES = {TOPIC_IMU: IMU_TYPE, TOPIC_REFERENCE: IMU_TYPE, TOPIC_MOTOR: MOTOR_TYPE}
# The estimator node's defaults, for a bag that did not record its settings.
DEFAULT_PAIR_TIMEOUT_S = 1.0
DEFAULT_NOISE_MODEL = 'static'
AGREEMENT_RTOL = 1e-9


class ReplayError(BagError):
    """The replay cannot run: what is missing or wrong, naming the file."""


# --------------------------------------------------------------------------- decoding the three topics

_HEAD = struct.Struct('<iII')   # header.stamp.sec, .nanosec, frame_id length: right after the 4-byte CDR header
_RATE_ACCEL = struct.Struct('<3d72x3d')   # angular_velocity, its covariance skipped, linear_acceleration
_U32 = struct.Struct('<I')
_CDR_LE = b'\x00\x01'          # encapsulation: plain CDR, little endian


def _imu_fields(data: bytes) -> tuple[int, tuple[float, float, float], tuple[float, float, float]]:
    """sensor_msgs/Imu: (stamp ns, linear_acceleration, angular_velocity) at their CDR offsets.

    After the header the message is 37 float64 (orientation 4, its covariance 9,
    angular_velocity 3, covariance 9, linear_acceleration 3, covariance 9),
    the first aligned to 8 bytes from the start of the CDR body.
    """
    sec, nsec, n = _HEAD.unpack_from(data, 4)
    w = _RATE_ACCEL.unpack_from(data, 4 + ((12 + n + 7) & ~7) + 104)
    return sec * 1_000_000_000 + nsec, w[3:], w[:3]


def _motor_fields(data: bytes) -> tuple[int, int, int]:
    """calib_rig_msgs/MotorState: (stamp ns, state, leg_index): uint8 after the header, uint32 aligned to 4."""
    sec, nsec, n = _HEAD.unpack_from(data, 4)
    at = 12 + n
    state = data[4 + at]
    (leg_index,) = _U32.unpack_from(data, 4 + ((at + 1 + 3) & ~3))
    return sec * 1_000_000_000 + nsec, state, leg_index


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _imu_from_msg(msg):
    a, w = msg.linear_acceleration, msg.angular_velocity
    return _stamp(msg), (a.x, a.y, a.z), (w.x, w.y, w.z)


def _motor_from_msg(msg):
    return _stamp(msg), msg.state, msg.leg_index


_FAST = {IMU_TYPE: (_imu_fields, _imu_from_msg), MOTOR_TYPE: (_motor_fields, _motor_from_msg)}


@dataclass
class TopicDecoder:
    """How one topic's messages become the collector's inputs; ``note`` says if not the usual way."""

    topic: str
    decode: Callable[[bytes], tuple]
    note: str = ''


def _bag_typestore(bag: BagReader, topic: str):
    """A typestore of the definition embedded in the bag for this topic (the one it was recorded with)."""
    info = bag.topics[topic]
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(get_types_from_msg(info.msgdef, info.msgtype))
    except Exception as exc:  # rosbags' parser raises several types; an unparsable definition ends here
        raise MessageDefinitionError(f'{bag._where}: topic {topic} was recorded with a definition of {info.msgtype} '
                                     f'that changed since and does not parse ({" ".join(str(exc).split())})') from None
    return store


def make_decoder(bag: BagReader, topic: str, relative: str) -> TopicDecoder:
    """The decoder for ``topic`` (recorded name of the cell's ``relative`` topic)."""
    info = bag.topics[topic]
    expected = EXPECTED_TYPES[relative]
    if info.msgtype != expected:
        bag.check_types([topic])   # a type unknown to the typestore: the reader's own one-line error
        raise MessageDefinitionError(f'{bag._where}: topic {topic} has type {info.msgtype}, not the cell\'s {expected}')
    fast, from_msg = _FAST[expected]
    try:
        bag.check_types([topic])
    except MessageDefinitionError as exc:
        # Recorded before a change of the definition: decode with the bag's own, if it still has our fields.
        store = _bag_typestore(bag, topic)

        def decode(data: bytes, store=store, msgtype=info.msgtype) -> tuple:
            return from_msg(store.deserialize_cdr(data, msgtype))
        first = next(iter(bag.records([topic])), None)
        if first is not None:
            try:
                decode(first[2])
            except AttributeError as missing:
                raise MessageDefinitionError(f'{exc}; the replay needs a field it no longer has ({missing})') from None
            except Exception as bad:  # the recorded bytes do not match the recorded definition
                raise MessageDefinitionError(f'{exc}; its messages do not decode with the recorded '
                                             f'definition either ({" ".join(str(bad).split())})') from None
        return TopicDecoder(topic, decode, note=f'{str(exc).split(": ", 1)[-1]}; decoded with the definition '
                                                 'embedded in the bag')
    first = next(iter(bag.records([topic])), None)
    if first is None or first[2][:2] != _CDR_LE:
        return TopicDecoder(topic, lambda data: from_msg(bag.typestore.deserialize_cdr(data, info.msgtype)))
    reference = from_msg(bag.typestore.deserialize_cdr(first[2], info.msgtype))
    if fast(first[2]) != reference:   # the offsets above no longer fit the definition: never guess
        raise MessageDefinitionError(f'{bag._where}: topic {topic}: the fast {info.msgtype} reader disagrees with '
                                     'rosbags on its first message')
    return TopicDecoder(topic, fast)


# --------------------------------------------------------------------------- the pairs, spooled

class PairSpool:
    """The kept pairs in an unnamed file (72 B a pair), handed out again in CHUNK_PAIRS pieces.

    ``skip`` leaves out the first pairs (``--as-live``). A core.calibration.PairSource.
    """

    DTYPE = np.dtype([('stamp_ns', '<i8'), ('measured', '<f8', (3,)), ('reference', '<f8', (3,)),
                      ('omega', '<f8'), ('leg', '<i8')])

    def __init__(self, directory: Path) -> None:
        self._file = tempfile.TemporaryFile(dir=directory, prefix='.replay-pairs-')
        self._n = 0
        self.skip = 0

    def append(self, samples: PairedSamples) -> None:
        records = np.empty(len(samples), self.DTYPE)
        records['stamp_ns'], records['measured'] = samples.stamp_ns, samples.measured_mps2
        records['reference'], records['omega'] = samples.reference_mps2, samples.table_omega_rad_s
        records['leg'] = samples.leg_index
        self._file.seek(0, 2)
        self._file.write(records.tobytes())
        self._n += len(samples)

    def __len__(self) -> int:
        return self._n - self.skip

    def chunks(self, size: int = CHUNK_PAIRS) -> Iterator[PairedSamples]:
        self._file.flush()
        position = self.skip * self.DTYPE.itemsize
        remaining = len(self)
        while remaining > 0:
            records = np.empty(min(size, remaining), self.DTYPE)
            self._file.seek(position)
            got = self._file.readinto(memoryview(records).cast('B'))
            if got != records.nbytes:
                raise ReplayError(f'{self._file.name}: the pair spool ended early')
            position += got
            remaining -= len(records)
            yield PairedSamples(stamp_ns=records['stamp_ns'].copy(), measured_mps2=records['measured'].copy(),
                                reference_mps2=records['reference'].copy(), table_omega_rad_s=records['omega'].copy(),
                                leg_index=records['leg'].copy())

    def stamps_ns(self, *, used_with_range_mps2: float | None = None) -> np.ndarray:
        """Every pair's stamp, or with a sensor range only those the filter uses (for the live comparison)."""
        parts = [c.stamp_ns if used_with_range_mps2 is None else
                 c.stamp_ns[~saturated_readings(c.measured_mps2, sensor_range_mps2=used_with_range_mps2)]
                 for c in self.chunks()]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)

    def close(self) -> None:
        self._file.close()


# --------------------------------------------------------------------------- the live result, for comparison

@dataclass
class LiveComparison:
    """The replay against the live result recorded in the bag."""

    live_samples_used: int
    replay_samples_used: int
    max_value_rdiff: float        # max over parameters observable in both of |replay − live| / |live|
    max_sigma_rdiff: float
    observable_same: bool
    explanation: list[str] = field(default_factory=list)
    skip_for_live: int | None = None   # pairs to leave out to be the live estimator's (a late start)

    @property
    def agrees(self) -> bool:
        return (self.live_samples_used == self.replay_samples_used and self.observable_same
                and self.max_value_rdiff <= AGREEMENT_RTOL and self.max_sigma_rdiff <= AGREEMENT_RTOL)

    def line(self) -> str:
        if self.agrees:
            return (f'live result in the bag: the same ({self.replay_samples_used} pairs; parameters to '
                    f'{self.max_value_rdiff:.1e}, 1-sigma to {self.max_sigma_rdiff:.1e} relative)')
        return (f'live result in the bag: DIFFERS (live used {self.live_samples_used} pairs, replay '
                f'{self.replay_samples_used}; parameters by up to {self.max_value_rdiff:.2e}, 1-sigma by up to '
                f'{self.max_sigma_rdiff:.2e} relative)')


def _relative(a: float, b: float) -> float:
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(b), 1e-300)


def compare_with_live(outcome: RunOutcome, live) -> LiveComparison:
    by_name = outcome.calibration.by_name()
    values, sigmas, same = [0.0], [0.0], True
    for k, name in enumerate(PARAMETER_NAMES):
        mine, live_observable = by_name[name], bool(live.observable[k])
        if mine.observable != live_observable:
            same = False
            continue
        if mine.observable:
            values.append(_relative(mine.value, float(live.value[k])))
            sigmas.append(_relative(mine.sigma, float(live.sigma[k])))
    return LiveComparison(live_samples_used=int(live.samples_used), replay_samples_used=int(outcome.estimate.n_used),
                          max_value_rdiff=max(values), max_sigma_rdiff=max(sigmas), observable_same=same)


def explain(comparison: LiveComparison, *, error_states: list[tuple[int, int]], used_stamps_ns: np.ndarray,
            kept_stamps_ns: np.ndarray) -> None:
    """Locate the pairs the live estimator did not use, from its recorded (stamp, samples_used) stream."""
    lines = comparison.explanation
    if comparison.live_samples_used == comparison.replay_samples_used:
        lines.append('the pair counts agree: the difference is not a missing message (other settings or files?)')
        return
    if not error_states:
        lines.append('the bag holds no ErrorState of the live estimator to say which pairs it missed')
        return
    stamps = np.array([s for s, _ in error_states], dtype=np.int64)
    live_used = np.array([u for _, u in error_states], dtype=np.int64)
    replay_used = np.searchsorted(used_stamps_ns, stamps, side='right')
    deficit = replay_used - live_used                     # pairs in the bag the estimator had not used by then
    final = comparison.replay_samples_used - comparison.live_samples_used

    def at(ns: int) -> str:
        return f'{ns // 1_000_000_000}.{ns % 1_000_000_000:09d} s'
    if deficit[0] > 0:
        lines.append(f'the live estimator had not used the first {deficit[0]} pairs of the bag: its first recorded '
                     f'ErrorState (stamp {at(int(stamps[0]))}) counts {live_used[0]} pairs used where the bag has '
                     f'{replay_used[0]}: it was not listening yet when the plan started')
    elif deficit[0] < 0:
        lines.append(f'the live estimator had used {-deficit[0]} pairs more than the bag holds by {at(int(stamps[0]))}: '
                     'the recorder missed messages the estimator got')
    steps = np.flatnonzero(np.diff(deficit))
    for i in steps[:5]:
        change = int(deficit[i + 1] - deficit[i])
        what = 'missed' if change > 0 else 'got beyond the bag'
        lines.append(f'between {at(int(stamps[i]))} and {at(int(stamps[i + 1]))} the live estimator {what} '
                     f'{abs(change)} pairs (best-effort delivery dropped them)')
    if len(steps) > 5:
        lines.append(f'... and {len(steps) - 5} more such stretches')
    tail = final - int(deficit[-1])
    if tail:
        lines.append(f'after its last recorded ErrorState the counts differ by {tail} more pairs')
    if deficit[0] > 0 and not len(steps) and not tail:
        # Only the start is missing: the live pairs are the bag's from the one that made its first ErrorState
        # back by samples_used (saturated pairs, kept but not used, counted in kept_stamps_ns too).
        first_live_used = used_stamps_ns[deficit[0]]
        comparison.skip_for_live = int(np.searchsorted(kept_stamps_ns, first_live_used, side='left'))
        lines.append(f'--as-live leaves out those first {comparison.skip_for_live} pairs')


# --------------------------------------------------------------------------- the replay

@dataclass
class ReplaySettings:
    noise_model: str
    pair_timeout_s: float
    imu_rate_hz: float | None
    spec_file: Path
    plan_file: Path | None
    truth_file: Path | None
    legs: tuple[int, ...] | None
    source: str   # where the settings came from, for the report line


@dataclass
class ReplayResult:
    bag: Path
    out_dir: Path
    settings: ReplaySettings
    outcome: RunOutcome
    messages: dict[str, int]          # recorded topic → messages read
    rejected: dict[str, int]
    n_pairs: int                      # pairs the collector made (before a leg selection)
    data_span_s: float                # first to last message read
    elapsed_s: float
    notes: list[str]
    live: LiveComparison | None

    @property
    def real_time_factor(self) -> float:
        return self.data_span_s / self.elapsed_s if self.elapsed_s > 0 else math.inf


def _optional(bag: BagReader, relative: str) -> str | None:
    try:
        return bag.resolve(relative)
    except BagError:
        return None


def _last_message(bag: BagReader, topic: str | None):
    if topic is None:
        return None
    last = None
    for message in bag.messages([topic]):
        last = message.msg
    return last


def recorded_config(bag: BagReader) -> EstimatorConfig | None:
    msg = _last_message(bag, _optional(bag, TOPIC_CONFIG))
    return None if msg is None else parse_estimator_config(msg.data, source=f'{bag._where} ({TOPIC_CONFIG})')


def _settings(bag: BagReader, out_dir: Path, *, noise_model, legs, sensor_spec, plan, truth, pair_timeout_s,
              config: EstimatorConfig | None) -> ReplaySettings:
    recorded = config.write_files(out_dir / 'config') if config is not None else {}
    spec_file = Path(sensor_spec) if sensor_spec else recorded.get('sensor_spec')
    if spec_file is None:
        raise ReplayError(f'{bag.path}: no {TOPIC_CONFIG} recorded (the estimator was not running or is older than '
                          'the recorded settings): give --sensor-spec FILE (and --plan FILE)')
    imu_rate = config.imu_rate_hz if config is not None else None
    return ReplaySettings(
        noise_model=noise_model or (config.noise_model if config else DEFAULT_NOISE_MODEL),
        pair_timeout_s=pair_timeout_s if pair_timeout_s is not None else (
            config.pair_timeout_s if config else DEFAULT_PAIR_TIMEOUT_S),
        imu_rate_hz=imu_rate, spec_file=spec_file,
        plan_file=Path(plan) if plan else recorded.get('plan'), truth_file=Path(truth) if truth else recorded.get('truth'),
        legs=tuple(sorted(set(legs))) if legs is not None else None,
        source='recorded in the bag' if config is not None else 'from the options')


def _check_out_dir(bag_path: Path, out_dir: Path) -> None:
    bag_dir = bag_path.resolve() if bag_path.is_dir() else bag_path.resolve().parent
    out = out_dir.resolve()
    if out == bag_dir or bag_dir in out.parents:
        raise ReplayError(f'{out_dir}: the output must not be inside the bag {bag_path} (the input stays untouched)')
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ReplayError(f'{out_dir}: exists and is not empty (a replay never overwrites a run folder): '
                          'choose another --out')


def replay(bag_path: Path | str, *, out_dir: Path | str, noise_model: str | None = None,
           legs: Sequence[int] | None = None, sensor_spec: Path | str | None = None, plan: Path | str | None = None,
           truth: Path | str | None = None, pair_timeout_s: float | None = None, as_live: bool = False,
           report: bool = True, compare: bool = True) -> ReplayResult:
    """Re-estimate the run of ``bag_path`` into ``out_dir`` (module doc). Raises BagError/CalibRigError.

    A replay that fails leaves no output folder behind (if it made it).
    """
    bag_path, out_dir = Path(bag_path), Path(out_dir)
    if noise_model is not None and noise_model not in NOISE_MODELS:
        raise ReplayError(f'noise model {noise_model!r} is not one of {", ".join(NOISE_MODELS)}')
    _check_out_dir(bag_path, out_dir)
    made = not out_dir.exists()
    try:
        return _replay(bag_path, out_dir, noise_model=noise_model, legs=legs, sensor_spec=sensor_spec, plan=plan,
                       truth=truth, pair_timeout_s=pair_timeout_s, as_live=as_live, report=report, compare=compare)
    except BaseException:
        if made:
            shutil.rmtree(out_dir, ignore_errors=True)
        raise


def _replay(bag_path: Path, out_dir: Path, *, noise_model, legs, sensor_spec, plan, truth, pair_timeout_s,
            as_live: bool, report: bool, compare: bool) -> ReplayResult:
    started = time.perf_counter()
    with BagReader(bag_path, required_topics=()) as bag:
        missing = [t for t in EXPECTED_TYPES if _optional(bag, t) is None]
        if missing:
            raise ReplayError(f'{bag.path}: not a bag of the cell: it lacks {", ".join(missing)} '
                              f'(it has: {", ".join(bag.topics) or "no topic"})')
        topics = {bag.resolve(t): t for t in EXPECTED_TYPES}
        decoders = {recorded: make_decoder(bag, recorded, relative) for recorded, relative in topics.items()}
        notes = [d.note for d in decoders.values() if d.note]
        config = recorded_config(bag)
        out_dir.mkdir(parents=True, exist_ok=True)
        settings = _settings(bag, out_dir, noise_model=noise_model, legs=legs, sensor_spec=sensor_spec, plan=plan,
                             truth=truth, pair_timeout_s=pair_timeout_s, config=config)
        spec = load_spec(settings.spec_file)
        plan_obj = (load_plan(settings.plan_file, max_safe_omega_rad_s=1e9, max_alpha_rad_s2=1e9)
                    if settings.plan_file else None)
        truth_state = load_truth(settings.truth_file).state if settings.truth_file else None
        if settings.imu_rate_hz is None:
            imu = bag.topics[bag.resolve(TOPIC_IMU)]
            settings.imu_rate_hz = imu.count / (bag.duration_ns * 1e-9) if bag.duration_ns > 0 else None
            notes.append(f'IMU rate not recorded: {settings.imu_rate_hz:.4g} Hz from the bag')
        if plan_obj is not None and settings.legs:
            bad = [k for k in settings.legs if not 0 <= k < len(plan_obj.legs)]
            if bad:
                raise ReplayError(f'--legs {",".join(map(str, bad))}: the plan {plan_obj.name} has legs '
                                  f'0..{len(plan_obj.legs) - 1}')

        spool = PairSpool(out_dir)
        try:
            collector = PairCollector(pair_timeout_s=settings.pair_timeout_s)
            counts = dict.fromkeys(topics, 0)
            saturated, n_pairs = 0, 0
            imu_decode = decoders[bag.resolve(TOPIC_IMU)].decode
            ref_decode = decoders[bag.resolve(TOPIC_REFERENCE)].decode
            motor_decode = decoders[bag.resolve(TOPIC_MOTOR)].decode
            kind = {bag.resolve(TOPIC_IMU): 0, bag.resolve(TOPIC_REFERENCE): 1, bag.resolve(TOPIC_MOTOR): 2}
            add_measured, add_reference, keep = collector.add_measured, collector.add_reference, collector.keep

            def flush() -> None:
                nonlocal saturated
                piece = collector.take()
                if settings.legs is not None:
                    piece = piece.select_legs(settings.legs)
                saturated += int(np.count_nonzero(saturated_readings(piece.measured_mps2,
                                                                     sensor_range_mps2=spec.range_mps2)))
                spool.append(piece)

            pending = 0
            for topic, timestamp_ns, data in bag.records(list(topics)):
                k = kind[topic]
                # The node's callbacks (nodes/estimator.py _on_measured/_on_reference/_on_motor), in bag order.
                if k == 0:
                    stamp, accel, _ = imu_decode(data)
                    pair = add_measured(stamp, accel)
                elif k == 1:
                    stamp, accel, rate = ref_decode(data)
                    pair = add_reference(stamp, accel, rate)
                else:
                    stamp, state, leg = motor_decode(data)
                    collector.add_motor_state(stamp_ns=stamp, state=state, leg_index=leg)
                    continue
                if pair is not None:
                    keep(pair)
                    pending += 1
                    if pending == CHUNK_PAIRS:
                        flush()
                        n_pairs += pending
                        pending = 0
            collector.pairer.flush()
            flush()
            n_pairs += pending
            counts = {t: bag.topics[t].count for t in topics}   # all read (metadata's count, or the scan's)
            first_ns, last_ns = bag.start_ns, bag.end_ns   # the bag's span: the real time it recorded
            if not len(spool):
                which = f' of legs {",".join(map(str, settings.legs))}' if settings.legs is not None else ''
                raise ReplayError(f'{bag.path}: no measured/reference pair{which} in the bag '
                                  f'({counts[bag.resolve(TOPIC_IMU)]} measured, {counts[bag.resolve(TOPIC_REFERENCE)]} '
                                  'reference samples): nothing to calibrate from')
            rejected = collector.rejected(saturated=saturated)
            live_msg = _last_message(bag, _optional(bag, TOPIC_RESULT)) if compare else None
            outcome = calibrate(spool, spec=spec, plan=plan_obj, noise_model=settings.noise_model,
                                imu_rate_hz=settings.imu_rate_hz, truth_state=truth_state,
                                out_dir=out_dir if report else None, rejected=rejected)
            live = compare_with_live(outcome, live_msg) if live_msg is not None else None
            if live is not None and not live.agrees and settings.legs is None:
                error_topic = _optional(bag, TOPIC_ERROR_STATE)
                error_states = ([(_stamp(m.msg), int(m.msg.samples_used)) for m in bag.messages([error_topic])]
                                if error_topic else [])
                explain(live, error_states=error_states,
                        used_stamps_ns=spool.stamps_ns(used_with_range_mps2=spec.range_mps2),
                        kept_stamps_ns=spool.stamps_ns())
                if as_live and live.skip_for_live:
                    spool.skip = live.skip_for_live
                    if report:
                        for name in ('calibration.yaml', 'report.md', 'inputs.png', 'convergence.png',
                                     'innovations.png'):
                            (out_dir / name).unlink(missing_ok=True)
                    outcome = calibrate(spool, spec=spec, plan=plan_obj, noise_model=settings.noise_model,
                                        imu_rate_hz=settings.imu_rate_hz, truth_state=truth_state,
                                        out_dir=out_dir if report else None, rejected=rejected)
                    explanation = live.explanation
                    live = compare_with_live(outcome, live_msg)
                    live.explanation = explanation + [f'with the first {spool.skip} pairs left out (--as-live)']
                elif as_live:
                    live.explanation.append('--as-live: the missing pairs are not (only) the first ones; '
                                            'the replay keeps every pair of the bag')
            elif live is None and as_live:
                notes.append('--as-live: the bag holds no live result to match')
        finally:
            spool.close()
    if not report:   # calibration.yaml alone (calibrate writes it only with the report)
        write_calibration(outcome.calibration, out_dir / 'calibration.yaml')
    span_s = ((last_ns or 0) - (first_ns or 0)) * 1e-9
    return ReplayResult(bag=bag_path, out_dir=out_dir, settings=settings, outcome=outcome, messages=counts,
                        rejected=rejected, n_pairs=n_pairs, data_span_s=span_s,
                        elapsed_s=time.perf_counter() - started, notes=notes, live=live)


# --------------------------------------------------------------------------- command line

def _legs(text: str) -> list[int]:
    try:
        legs = [int(part) for part in text.split(',') if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'--legs wants leg indices like 0,1, not {text!r}') from None
    if not legs or any(k < 0 for k in legs):
        raise argparse.ArgumentTypeError(f'--legs wants leg indices like 0,1, not {text!r}')
    return legs


def _positive(text: str) -> float:
    value = float(text)
    if not 0.01 <= value <= 60.0:
        raise argparse.ArgumentTypeError(f'--pair-timeout-s must be in [0.01, 60] (as the node), not {text}')
    return value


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
    undetermined = [p.name for p in calibration.parameters if not p.observable]
    if undetermined:
        lines.append(f'not determined by these data: {", ".join(undetermined)}')
    lines += [f'note: {n}' for n in result.notes]
    if result.live is not None:
        lines.append(result.live.line())
        lines += [f'  {n}' for n in result.live.explanation]
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m calib_rig.replay', description=__doc__.split('\n')[0])
    parser.add_argument('bag', type=Path, help='the run\'s bag (folder with metadata.yaml, or the .mcap file)')
    parser.add_argument('--out', type=Path, required=True, help='output folder (new or empty)')
    parser.add_argument('--noise-model', choices=NOISE_MODELS, default=None,
                        help='R from the rest holds (static) or from the spec (appendix_c); default: as the live run')
    parser.add_argument('--legs', type=_legs, default=None, help='use only these legs, e.g. 0 or 0,1 (default: all)')
    parser.add_argument('--sensor-spec', type=Path, default=None, help='sensor specification (default: as recorded)')
    parser.add_argument('--plan', type=Path, default=None, help='test plan (default: as recorded)')
    parser.add_argument('--truth', type=Path, default=None, help='simulation truth file (default: as recorded)')
    parser.add_argument('--pair-timeout-s', type=_positive, default=None,
                        help='pairing timeout, s (default: as recorded, else 1.0)')
    parser.add_argument('--as-live', action='store_true',
                        help='leave out the first pairs the live estimator did not hear (when its ErrorState says so)')
    parser.add_argument('--no-report', action='store_true', help='calibration.yaml only: no report.md, no plots')
    args = parser.parse_args(argv)
    try:
        result = replay(args.bag, out_dir=args.out, noise_model=args.noise_model, legs=args.legs,
                        sensor_spec=args.sensor_spec, plan=args.plan, truth=args.truth,
                        pair_timeout_s=args.pair_timeout_s, as_live=args.as_live, report=not args.no_report)
    except (CalibRigError, ValueError) as exc:
        print(f'replay: {" ".join(str(exc).split())}', file=sys.stderr)
        return 1
    print('\n'.join(summary_lines(result)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
