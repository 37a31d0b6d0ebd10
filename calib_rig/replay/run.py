"""One replay: the bag's pairs through the live estimator's collector and calibrate, with the run's settings.

The settings are those the live estimator recorded on ``calibration/config``
(core.run_config), each replaced by its option when given. The recorded plan,
sensor spec and truth are parsed from their recorded texts; a copy of each
goes to ``DIR/config/`` for a person (and for the player's estimator), and
the replay never reads it back.

Evidence: before anything is read, every CRC of the bag is checked (a
damaged chunk stops the replay with one line naming it, nothing written);
calibration.yaml gets ``evidence`` (calib_rig.bag.evidence: the bag, the
sha256 of its data files, its message count, what its CRCs verified) and
``run``: complete only if motor/state reached DONE in the bag. The bag of an
aborted run (recovered after a crash, or cut short) has no DONE: its result
is marked incomplete with the reason (how the plan's last recorded state left
it) and its overall verdict is inconclusive, never pass (core.results).
"""

from __future__ import annotations

import math
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from calib_rig.bag.errors import BagError
from calib_rig.bag.evidence import reader_evidence
from calib_rig.bag.reader import BagReader
from calib_rig.core.calibration import CHUNK_PAIRS, NOISE_MODELS, RunOutcome, calibrate
from calib_rig.core.cell_config import SENSORS_DIR, load_cell_config
from calib_rig.core.collector import PairCollector, imu_ended_reason
from calib_rig.core.estimator import saturated_readings
from calib_rig.core.parameters import SensorTruth, load_truth, parse_truth
from calib_rig.core.plan import Plan, load_plan, parse_plan
from calib_rig.core.plan_runner import RunState
from calib_rig.core.results import write_calibration
from calib_rig.core.rig_model import RigDescription, load_rig_description, parse_rig_description
from calib_rig.core.run_config import DEFAULT_PAIR_MEMORY_S, EstimatorConfig, parse_estimator_config
from calib_rig.core.site import Site, load_site, parse_site
from calib_rig.core.spec import SensorSpec, load_spec, parse_spec
from calib_rig.core.table_terms import (
    BLOCK_INFORMATION_NAME,
    TABLE_NAME,
    save_block_information,
    table_document,
    write_table,
)
from calib_rig.replay.cdr import EXPECTED_TYPES, make_decoder, stamp_ns
from calib_rig.replay.compare import LiveComparison, compare_with_live, explain
from calib_rig.replay.errors import ReplayError
from calib_rig.replay.spool import PairSpool
from calib_rig.topics import (
    SENSOR_TOPICS,
    TOPIC_CONFIG,
    TOPIC_ERROR_STATE,
    TOPIC_IMU,
    TOPIC_MOTOR,
    TOPIC_REFERENCE,
    TOPIC_RESULT,
    sensor_topic,
)

# The estimator node's defaults, for a bag that did not record its settings.
DEFAULT_NOISE_MODEL = 'static'


@dataclass(kw_only=True)
class ReplaySettings:
    noise_model: str
    pair_memory_s: float
    leg_end_guard_s: float
    imu_rate_hz: float | None
    spec: SensorSpec
    plan: Plan | None
    truth: SensorTruth | None
    # The extended estimate (core.rig_model): the rig file and the site, or None for the 12-state result.
    rig: RigDescription | None
    site: Site | None
    # Where a person finds each text: the option's file, or the copy of the recorded one in DIR/config/.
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


def _error_states(bag: BagReader, topic: str | None) -> list[tuple[int, int]]:
    """The live estimator's recorded (stamp ns, samples_used) stream, for explain."""
    if topic is None:
        return []
    states = []
    for message in bag.messages([topic]):
        msg: Any = message.msg   # an ErrorState as rosbags deserialized it: no static type
        states.append((stamp_ns(msg), int(msg.samples_used)))
    return states


def recorded_config(bag: BagReader, *, sensor: str = '') -> EstimatorConfig | None:
    topic = sensor_topic(TOPIC_CONFIG, sensor)
    msg = _last_message(bag, _optional(bag, topic))
    return None if msg is None else parse_estimator_config(msg.data, source=f'{bag.where} ({topic})')


def sensors_in_bag(bag: BagReader) -> list[str]:
    """The sensors of a bag of several (``<cell>/<id>/imu/data_raw``, each id once); [] for a one-sensor bag."""
    cells = {topic[:-len(TOPIC_IMU) - 1] for topic in bag.topics if topic.endswith('/' + TOPIC_IMU)}
    return sorted(cell.rsplit('/', 1)[-1] for cell in cells) if len(cells) > 1 else []


def _sensor_topics(bag: BagReader, sensor: str) -> dict[str, str]:
    """The relative name of each topic the replay reads, for ``sensor`` of a bag of several sensors."""
    several = sensors_in_bag(bag)
    if several and not sensor:
        raise ReplayError(f'{bag.path}: the bag holds several sensors ({", ".join(several)}): give --sensor ID, '
                          'or --all-sensors for every one and the table\'s terms')
    if sensor and sensor not in several:
        which = ', '.join(several) or 'one, not named: leave --sensor out'
        raise ReplayError(f'{bag.path}: no sensor {sensor!r} in the bag (its sensors: {which})')
    return {t: sensor_topic(t, sensor) if t in SENSOR_TOPICS else t
            for t in (*EXPECTED_TYPES, TOPIC_CONFIG, TOPIC_RESULT, TOPIC_ERROR_STATE)}


def _resolve_settings(bag: BagReader, out_dir: Path, *, noise_model: str | None, legs: Sequence[int] | None,
                      sensor_spec: Path | str | None, plan: Path | str | None, truth: Path | str | None,
                      pair_memory_s: float | None, config: EstimatorConfig | None,
                      rig_terms: bool | None = None, rig_tolerances: Path | str | None = None,
                      site: Path | str | None = None) -> ReplaySettings:
    """Each setting from its option, else as recorded, else the node's default; the files parsed."""
    recorded = config.files if config is not None else {}
    copies = config.write_files(out_dir / 'config') if config is not None else {}
    if not sensor_spec and 'sensor_spec' not in recorded:
        raise ReplayError(f'{bag.path}: no {TOPIC_CONFIG} recorded (the estimator was not running or is older than '
                          'the recorded settings): give --sensor-spec FILE (and --plan FILE)')

    def source(kind: str) -> str:
        return f'{bag.where} ({TOPIC_CONFIG}: {kind})'

    # The plan is parsed without the cell's limits: the replay drives no table, it only tags legs and predicts.
    spec_obj = load_spec(sensor_spec) if sensor_spec else parse_spec(recorded['sensor_spec'].text,
                                                                     source=source('sensor_spec'))
    plan_obj = (load_plan(plan) if plan else
                parse_plan(recorded['plan'].text, source=source('plan')) if 'plan' in recorded else None)
    truth_obj = (load_truth(truth) if truth else
                 parse_truth(recorded['truth'].text, source=source('truth')) if 'truth' in recorded else None)
    # The rig terms as the live run had them, unless told (rig_terms); the files as recorded, unless given.
    extended = rig_terms if rig_terms is not None else bool(config is not None and config.estimate_rig_terms)

    def given_or_recorded(kind: str, given: Path | str | None, load: Any, parse: Any, what: str, option: str) -> Any:
        if given:
            return load(given)
        if kind in recorded:
            return parse(recorded[kind].text, source=source(kind))
        raise ReplayError(f'{bag.path}: the rig terms need {what}, and the bag recorded none: give {option} FILE')

    rig_obj = site_obj = None
    if extended:
        rig_obj = given_or_recorded('rig_tolerances', rig_tolerances, load_rig_description, parse_rig_description,
                                    'the rig file', '--rig-tolerances')
        site_obj = given_or_recorded('site', site, load_site, parse_site, "the site (its g's uncertainty)", '--site')
    return ReplaySettings(
        rig=rig_obj, site=site_obj,
        noise_model=noise_model or (config.noise_model if config else DEFAULT_NOISE_MODEL),
        pair_memory_s=pair_memory_s if pair_memory_s is not None else (
            config.pair_memory_s if config else DEFAULT_PAIR_MEMORY_S),
        leg_end_guard_s=config.leg_end_guard_s if config is not None else 0.0,
        imu_rate_hz=config.imu_rate_hz if config is not None else None,
        spec=spec_obj, plan=plan_obj, truth=truth_obj,
        spec_file=Path(sensor_spec) if sensor_spec else copies['sensor_spec'],
        plan_file=Path(plan) if plan else copies.get('plan'),
        truth_file=Path(truth) if truth else copies.get('truth'),
        legs=tuple(sorted(set(legs))) if legs is not None else None,
        source='recorded in the bag' if config is not None else 'from the options')


def _seconds(ns: int) -> str:
    return f'{ns // 1_000_000_000}.{ns % 1_000_000_000:09d} s'


def incomplete_reason(last_motor: tuple[int, int, int] | None, *, plan: Plan | None, bag_end_ns: int) -> str:
    """How a run without DONE ended, from its last recorded motor/state (stamp ns, state, leg index)."""
    if last_motor is None:
        return f'the bag has no {TOPIC_MOTOR} message: nothing shows the plan running, let alone reaching DONE'
    stamp, state, leg = last_motor
    try:
        name = RunState(state).name
    except ValueError:
        name = f'in state {state}'
    if plan is not None and 0 <= leg < len(plan.legs):
        where = f'leg {leg} ({plan.legs[leg].name}; the plan {plan.name} has {len(plan.legs)} legs)'
    else:
        where = f'leg {leg}'
    if state == RunState.FAULT:
        return f'the plan stopped in FAULT in {where} at {_seconds(stamp)} and never reached DONE'
    return (f'the recording ends at {_seconds(bag_end_ns)} with the plan {name} in {where}, its last {TOPIC_MOTOR} '
            f'at {_seconds(stamp)}, before DONE: an aborted run, or a bag cut short')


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
           truth: Path | str | None = None, pair_memory_s: float | None = None, as_live: bool = False,
           report: bool = True, compare: bool = True, rig_terms: bool | None = None,
           rig_tolerances: Path | str | None = None, site: Path | str | None = None,
           sensor: str = '') -> ReplayResult:
    """Re-estimate the run of ``bag_path`` into ``out_dir`` (package doc). Raises BagError/CalibRigError.

    ``sensor``: of a run with several sensors, the one to re-estimate (its streams ``<sensor>/...``).

    ``rig_terms``: the extended estimate on (True) or off (False); None: as the live run recorded it.
    ``rig_tolerances``, ``site``: files in place of the recorded ones.

    A replay that fails leaves no output folder behind (if it made it).
    """
    bag_path, out_dir = Path(bag_path), Path(out_dir)
    if noise_model is not None and noise_model not in NOISE_MODELS:
        raise ReplayError(f'noise model {noise_model!r} is not one of {", ".join(NOISE_MODELS)}')
    _check_out_dir(bag_path, out_dir)
    made = not out_dir.exists()
    try:
        return _replay(bag_path, out_dir, noise_model=noise_model, legs=legs, sensor_spec=sensor_spec, plan=plan,
                       truth=truth, pair_memory_s=pair_memory_s, as_live=as_live, report=report, compare=compare,
                       rig_terms=rig_terms, rig_tolerances=rig_tolerances, site=site, sensor=sensor)
    except BaseException:
        if made:
            shutil.rmtree(out_dir, ignore_errors=True)
        raise


@dataclass
class RunReplay:
    """The replay of a whole run of several sensors: each sensor's, and the table's terms (table.yaml)."""

    sensors: dict[str, ReplayResult]
    table: dict[str, Any]
    table_path: Path


def replay_run(bag_path: Path | str, *, out_dir: Path | str, **options: Any) -> RunReplay:
    """Every sensor of a bag of several, each into ``out_dir/sensors/<id>/`` as ``replay(sensor=id)`` would,
    then the table's terms from all of them into ``out_dir/table.yaml`` (core.table_terms), as the live run
    wrote them. ``options``: replay()'s. A replay that fails leaves no output folder behind (if it made it).
    """
    bag_path, out_dir = Path(bag_path), Path(out_dir)
    _check_out_dir(bag_path, out_dir)
    with BagReader(bag_path, required_topics=()) as bag:
        sensor_ids = sensors_in_bag(bag)
    if not sensor_ids:
        raise ReplayError(f'{bag_path}: a bag of one sensor: replay it without --all-sensors')
    made = not out_dir.exists()
    try:
        results = {sensor_id: replay(bag_path, out_dir=out_dir / SENSORS_DIR / sensor_id, sensor=sensor_id,
                                     **options) for sensor_id in sensor_ids}
        places, run_id = [], ''
        for sensor_id, result in results.items():
            recorded = load_cell_config(result.out_dir / 'config' / 'cell_config.yaml')
            if recorded.sensor is None or recorded.sensor.sensor_id != sensor_id:
                raise ReplayError(f'{bag_path}: {sensor_id}\'s recorded configuration does not say where its block '
                                  'stands (no sensor: entry)')
            places.append((sensor_id, recorded.sensor.azimuth_rad, result.out_dir))
            run_id = recorded.run_id
        table = table_document(places, run_id=run_id)
        return RunReplay(sensors=results, table=table, table_path=write_table(table, out_dir / TABLE_NAME))
    except BaseException:
        if made:
            shutil.rmtree(out_dir, ignore_errors=True)
        raise


def _replay(bag_path: Path, out_dir: Path, *, noise_model: str | None, legs: Sequence[int] | None,
            sensor_spec: Path | str | None, plan: Path | str | None, truth: Path | str | None,
            pair_memory_s: float | None, as_live: bool, report: bool, compare: bool, rig_terms: bool | None = None,
            rig_tolerances: Path | str | None = None, site: Path | str | None = None,
            sensor: str = '') -> ReplayResult:
    started = time.perf_counter()
    with BagReader(bag_path, required_topics=()) as bag:
        named = _sensor_topics(bag, sensor)   # the cell's topic → its name in this bag (the sensor's)
        missing = [named[t] for t in EXPECTED_TYPES if _optional(bag, named[t]) is None]
        if missing:
            raise ReplayError(f'{bag.path}: not a bag of the cell: it lacks {", ".join(missing)} '
                              f'(it has: {", ".join(bag.topics) or "no topic"})')
        evidence = reader_evidence(bag)   # every CRC checked first: a damaged bag stops here
        topics = {bag.resolve(named[t]): t for t in EXPECTED_TYPES}
        decoders = {recorded: make_decoder(bag, recorded, relative) for recorded, relative in topics.items()}
        notes = [d.note for d in decoders.values() if d.note]
        config = recorded_config(bag, sensor=sensor)
        imu_topic, ref_topic, motor_topic = (bag.resolve(named[t]) for t in (TOPIC_IMU, TOPIC_REFERENCE, TOPIC_MOTOR))
        out_dir.mkdir(parents=True, exist_ok=True)
        settings = _resolve_settings(bag, out_dir, noise_model=noise_model, legs=legs, sensor_spec=sensor_spec,
                                     plan=plan, truth=truth, pair_memory_s=pair_memory_s, config=config,
                                     rig_terms=rig_terms, rig_tolerances=rig_tolerances, site=site)
        spec, plan_obj = settings.spec, settings.plan
        truth_state = settings.truth.state if settings.truth is not None else None
        if settings.imu_rate_hz is None:
            imu = bag.topics[imu_topic]
            settings.imu_rate_hz = imu.count / (bag.duration_ns * 1e-9) if bag.duration_ns > 0 else None
            notes.append(f'IMU rate not recorded: {settings.imu_rate_hz:.4g} Hz from the bag')
        if plan_obj is not None and settings.legs:
            bad = [k for k in settings.legs if not 0 <= k < len(plan_obj.legs)]
            if bad:
                raise ReplayError(f'--legs {",".join(map(str, bad))}: the plan {plan_obj.name} has legs '
                                  f'0..{len(plan_obj.legs) - 1}')

        spool = PairSpool(out_dir)
        try:
            collector = PairCollector(imu_rate_hz=settings.imu_rate_hz, pair_memory_s=settings.pair_memory_s,
                                      leg_end_guard_s=settings.leg_end_guard_s)
            counts = dict.fromkeys(topics, 0)
            saturated, n_pairs = 0, 0
            imu_decode = decoders[imu_topic].decode
            ref_decode = decoders[ref_topic].decode
            motor_decode = decoders[motor_topic].decode
            kind = {imu_topic: 0, ref_topic: 1, motor_topic: 2}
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
            newest_measured_ns: int | None = None
            last_motor: tuple[int, int, int] | None = None
            # The motor states first (a few thousand): every piece handed to the spool is then tagged
            # with its legs as the live node tags its pairs at the end (core.collector).
            for _, _, data in bag.records([motor_topic]):
                stamp, state, leg = motor_decode(data)
                collector.add_motor_state(stamp_ns=stamp, state=state, leg_index=leg)
                last_motor = (stamp, state, leg)
            for topic, _, data in bag.records([imu_topic, ref_topic]):
                # The node's callbacks (nodes/estimator.py _on_measured/_on_reference), in bag order.
                if kind[topic] == 0:
                    stamp, accel, _ = imu_decode(data)
                    if newest_measured_ns is None or stamp > newest_measured_ns:
                        newest_measured_ns = stamp
                    pair = add_measured(stamp, accel)
                else:
                    stamp, accel, rate = ref_decode(data)
                    pair = add_reference(stamp, accel, rate)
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
                                  f'({counts[imu_topic]} measured, {counts[ref_topic]} '
                                  'reference samples): nothing to calibrate from')
            rejected = collector.rejected(saturated=saturated)
            complete = collector.done_stamp_ns is not None
            reason = '' if complete else incomplete_reason(last_motor, plan=plan_obj, bag_end_ns=bag.end_ns)
            if complete:   # as the live estimator judges it: the IMU stream must reach past the plan's end
                reason = imu_ended_reason(newest_measured_ns=newest_measured_ns,
                                          done_stamp_ns=collector.done_stamp_ns)
                complete = not reason
            live_msg = _last_message(bag, _optional(bag, named[TOPIC_RESULT])) if compare else None
            outcome = calibrate(spool, spec=spec, plan=plan_obj, noise_model=settings.noise_model,
                                imu_rate_hz=settings.imu_rate_hz, truth_state=truth_state,
                                out_dir=out_dir if report else None, rejected=rejected, run_complete=complete,
                                incomplete_reason=reason, rig=settings.rig, site=settings.site)
            live = compare_with_live(outcome, live_msg) if live_msg is not None else None
            if live is not None and not live.agrees and settings.legs is None:
                explain(live, error_states=_error_states(bag, _optional(bag, named[TOPIC_ERROR_STATE])),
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
                                        out_dir=out_dir if report else None, rejected=rejected,
                                        run_complete=complete, incomplete_reason=reason, rig=settings.rig,
                                        site=settings.site)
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
    # With the evidence: calibration.yaml as calibrate wrote it (with the report), plus the bag it is from.
    outcome = replace(outcome, calibration=replace(outcome.calibration, evidence=evidence))
    write_calibration(outcome.calibration, out_dir / 'calibration.yaml')
    if outcome.block is not None and not report:   # with the report calibrate wrote it (core.table_terms)
        save_block_information(outcome.block, out_dir / BLOCK_INFORMATION_NAME)
    span_s = ((last_ns or 0) - (first_ns or 0)) * 1e-9
    return ReplayResult(bag=bag_path, out_dir=out_dir, settings=settings, outcome=outcome, messages=counts,
                        rejected=rejected, n_pairs=n_pairs, data_span_s=span_s,
                        elapsed_s=time.perf_counter() - started, notes=notes, live=live)
