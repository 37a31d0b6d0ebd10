"""Kalman estimator node: pairs measured and reference samples, filters, and concludes the run.

While the plan runs, every pair of ``imu/data_raw`` and ``imu/reference``
with the same stamp goes through the 12-state filter (core.estimator,
sequential path), and every n-th update is published as ErrorState. Pairing
waits for a late sample whatever the load or the transport (core.pairing: a
merge by stamp, bounded in memory, never a timeout), so the result equals
the replay of the run's bag. When the motor command node reports the plan
complete, the node waits until the IMU stream is past the end of the plan and
the references have been quiet for ``finish_grace_s`` (at most
``finish_timeout_s``), then computes the final result from all pairs
(core.calibration: the same function the offline replay calls), writes
calibration.yaml, the report and plots into the run folder, and publishes the
CalibrationResult latched (reliable, transient-local).
"""

from __future__ import annotations

import math
import time

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu
from std_msgs.msg import String

from calib_rig.bag.fields import ERROR_STATE_FLOATS, ErrorStatePacker, imu_fields
from calib_rig.core.calibration import calibrate
from calib_rig.core.collector import PairCollector, imu_ended_reason
from calib_rig.core.errors import CalibRigError, EstimatorError
from calib_rig.core.estimator import ErrorStateEstimator
from calib_rig.core.observability import information_rank
from calib_rig.core.parameters import PARAMETER_NAMES
from calib_rig.core.run_config import estimator_config
from calib_rig.core.spec import Verdict
from calib_rig.nodes.common import (
    ERROR,
    LATCHED_QOS,
    MOTOR_STATE_QOS,
    OK,
    RELIABLE_QOS,
    WARN,
    Diagnostics,
    PolledInputs,
    PublisherGuard,
    StartupError,
    declare_str,
    device_configuration,
    key_values,
    node_configuration,
    run_node,
    stamp_ns,
)
from calib_rig.topics import TOPIC_CONFIG, TOPIC_ERROR_STATE, TOPIC_IMU, TOPIC_MOTOR, TOPIC_REFERENCE, TOPIC_RESULT
from calib_rig_msgs.msg import CalibrationResult, ErrorState, MotorState

# How often the input streams are read (PolledInputs): the latency it adds at most, s.
POLL_PERIOD_S = 0.005
# After the plan completed, no IMU sample for this long and none stamped past the plan's end: the stream
# has ended (a sensor silent mid-run, one of several), not lagging, whose references would still come.
IMU_ENDED_S = 10.0

_VERDICT_CODES = {Verdict.PASS.value: CalibrationResult.VERDICT_PASS,
                  Verdict.FAIL.value: CalibrationResult.VERDICT_FAIL,
                  Verdict.INCONCLUSIVE.value: CalibrationResult.VERDICT_INCONCLUSIVE,
                  Verdict.NOT_OBSERVABLE.value: CalibrationResult.VERDICT_NOT_OBSERVABLE}


class EstimatorNode(Node):

    def __init__(self):
        super().__init__('estimator')
        config, params = node_configuration(self)
        sampling, _ = device_configuration(config)
        self.output_dir = declare_str(self, 'output_dir', '', read_only=True,
                                      description='run folder for calibration.yaml and the report')
        self.run_id = config.run_id
        self.imu_frame = str(config.nodes['imu_driver']['frame_id'])   # the result is of that sensor's axes
        self.noise_model = params['noise_model']
        self.imu_rate_hz = sampling.imu_rate_hz      # the device's, for the CRB prediction in the report
        self.every_n = params['error_state_every_n']
        pair_memory_s = params['pair_memory_s']
        self.finish_grace_s = params['finish_grace_s']
        self.finish_timeout_s = params['finish_timeout_s']
        self.spec = config.spec
        self.plan = config.plan
        self.truth_state = config.truth.state if config.truth is not None else None
        # The extended estimate (core.rig_model) of the final result: the run's rig file and site.
        self.rig = config.rig_tolerances if params['estimate_rig_terms'] else None
        if params['estimate_rig_terms'] and self.rig is None:
            raise StartupError('estimator: estimate_rig_terms is true but the cell configuration has no rig file')
        self.site = config.site
        try:
            self.filter = ErrorStateEstimator(noise_sigma_mps2=self.spec.noise_sigma_mps2,
                                              sensor_range_mps2=self.spec.range_mps2)
        except (CalibRigError, ValueError) as exc:
            raise StartupError(f'estimator: {exc}') from None
        # What the result depends on besides the pairs, into the bag: the replay re-estimates from it.
        recorded = estimator_config(config, noise_model=self.noise_model, pair_memory_s=pair_memory_s,
                                    finish_grace_s=self.finish_grace_s, leg_end_guard_s=params['leg_end_guard_s'],
                                    estimate_rig_terms=self.rig is not None)
        # Every pair, for the final result (≈ 100 B a pair: 819.2 Hz for 10 min is 50 MB).
        self.collector = PairCollector(imu_rate_hz=sampling.imu_rate_hz, pair_memory_s=pair_memory_s,
                                       leg_end_guard_s=recorded.leg_end_guard_s)
        self.pairer = self.collector.pairer
        self.saturated = 0
        self._rank = 0
        self.done_at: float | None = None
        self.reference_heard_at = time.monotonic()
        self.measured_heard_at = time.monotonic()
        self.newest_measured_ns: int | None = None
        self.finished = False
        self.failure = ''
        self.exit_status = 0
        self.error_pub = self.create_publisher(ErrorState, TOPIC_ERROR_STATE, RELIABLE_QOS)
        self.result_pub = self.create_publisher(CalibrationResult, TOPIC_RESULT, LATCHED_QOS)
        self.config_pub = self.create_publisher(String, TOPIC_CONFIG, LATCHED_QOS)
        self.config_pub.publish(String(data=recorded.to_yaml()))
        # Both streams read in batches (PolledInputs): one wakeup per poll, one filter update per batch.
        self.frame_id = ''
        self.error_packer: ErrorStatePacker | None = None   # ErrorState as bytes (made on the first one)
        # The motor state is polled too, first: the leg intervals are in before the pairs they hold.
        # The inputs only pair; the poll's pairs go into the filter together (after_poll). A reference
        # completes a pair (its IMU sample came ~20 ms earlier): the polls lock to the references' bursts.
        self._poll_pairs: list = []
        self.inputs = PolledInputs(self, period_s=POLL_PERIOD_S, after_poll=self._use_poll_pairs)
        self.inputs.add(MotorState, TOPIC_MOTOR, self._on_motor_batch, qos=MOTOR_STATE_QOS)
        self.inputs.add(Imu, TOPIC_IMU, self._on_measured)
        self.inputs.add(Imu, TOPIC_REFERENCE, self._on_reference, phase_lock=True)
        self._checked: set[str] = set()
        self.guard = PublisherGuard(self, (TOPIC_IMU, TOPIC_REFERENCE, TOPIC_MOTOR),
                                    on_foreign=self._on_foreign_publisher)
        # The grace period is wall time (time.monotonic), so its timer is too: under use_sim_time a
        # ROS-time timer would stop with /clock when a player reaches the end of its bag.
        self.create_timer(0.1, self.inputs.locked(self._check_finish), clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.diagnostics = Diagnostics(self, hardware_id='12-state error estimator',
                                       collect=self.inputs.locked(self._diagnose))
        self.inputs.start()

    # ------------------------------------------------------------------ inputs
    def _on_foreign_publisher(self, topic: str, names: list[str]) -> None:
        self.get_logger().error(f'a second publisher on {topic}: {", ".join(names)}; '
                                'this run\'s result cannot pass')
        self.diagnostics.force_update()

    def _on_motor_batch(self, batch: list[bytes]) -> None:
        for raw in batch:
            self._on_motor(deserialize_message(raw, MotorState))

    def _on_motor(self, msg: MotorState) -> None:
        self.collector.add_motor_state(stamp_ns=stamp_ns(msg.header.stamp), state=msg.state, leg_index=msg.leg_index)
        if msg.state == MotorState.STATE_DONE and self.done_at is None:
            self.done_at = time.monotonic()

    def _check_layout(self, topic: str, raw: bytes) -> None:
        """The first message of a stream: the CDR offsets (bag.fields) must read what rclpy reads."""
        msg = deserialize_message(raw, Imu)
        a, w = msg.linear_acceleration, msg.angular_velocity
        if imu_fields(raw) != (stamp_ns(msg.header.stamp), (a.x, a.y, a.z), (w.x, w.y, w.z)):
            self._fail(f'{topic}: the fast sensor_msgs/Imu reader disagrees with rclpy on the first message')
        self._checked.add(topic)
        if topic == TOPIC_IMU:
            self.frame_id = msg.header.frame_id

    def _on_measured(self, batch: list[bytes]) -> None:
        if TOPIC_IMU not in self._checked:
            self._check_layout(TOPIC_IMU, batch[0])
        self.measured_heard_at = time.monotonic()
        add, pairs = self.collector.add_measured, []
        newest = self.newest_measured_ns
        for raw in batch:
            stamp, accel, _ = imu_fields(raw)
            if newest is None or stamp > newest:
                newest = stamp
            pair = add(stamp, accel)
            if pair is not None:
                pairs.append(pair)
        self.newest_measured_ns = newest
        self._poll_pairs += pairs

    def _on_reference(self, batch: list[bytes]) -> None:
        self.reference_heard_at = time.monotonic()
        if TOPIC_REFERENCE not in self._checked:
            self._check_layout(TOPIC_REFERENCE, batch[0])
        add, pairs = self.collector.add_reference, []
        for raw in batch:
            stamp, accel, rate = imu_fields(raw)
            pair = add(stamp, accel, rate)
            if pair is not None:
                pairs.append(pair)
        self._poll_pairs += pairs

    def _use_poll_pairs(self) -> None:
        pairs, self._poll_pairs = self._poll_pairs, []
        self._use(pairs)

    def _use(self, pairs: list) -> None:
        """The poll's pairs into the filter at once (update_batch: the same result as one by one); the
        ErrorState's innovation is the last used pair's, from the posterior (last_innovation)."""
        if not pairs or self.finished or self.failure:
            return
        for pair in pairs:
            self.collector.keep(pair)
        before = self.filter.n_used
        try:
            self.filter.update_batch(measured_mps2=[p.measured for p in pairs],
                                     reference_mps2=[p.reference.accel_mps2 for p in pairs])
        except EstimatorError as exc:
            self._fail(f'estimate stopped: {exc}')
            return
        self.saturated = self.filter.n_saturated
        # One ErrorState per batch at most: when the batch passed a multiple of error_state_every_n.
        if self.filter.n_used // self.every_n > before // self.every_n:
            last = self.filter.last_batch_used_index
            assert last is not None, 'n_used grew, so a pair of this batch was used'
            self._publish_error_state(pairs[last])

    # ------------------------------------------------------------------ outputs
    def _publish_error_state(self, last) -> None:
        if self.error_packer is None:   # a pair needs an IMU sample: its frame_id is known by now
            self.error_packer = self._make_error_packer()
        covariance = self.filter.covariance
        innovation, innovation_covariance = self.filter.last_innovation(measured_mps2=last.measured,
                                                                        reference_mps2=last.reference.accel_mps2)
        floats = np.concatenate([np.ravel(self.filter.state), np.sqrt(np.diag(covariance)), np.ravel(covariance),
                                 np.ravel(innovation), np.ravel(innovation_covariance)])
        # Information only accumulates (a sum of PSD terms): once full, the rank stays 12, skip the SVD.
        if self._rank < 12:
            self._rank = information_rank(self.filter.information_matrix)
        leg_index = self.collector.leg_at(self.collector.stamps_ns[-1]) if len(self.collector) else 0
        leg_name = self.plan.legs[leg_index].name if leg_index < len(self.plan.legs) else ''
        self.error_pub.publish(self.error_packer.pack(
            last.stamp_ns, floats, samples_used=self.filter.n_used,
            samples_rejected=self.pairer.stats.rejected + self.saturated, information_rank=self._rank,
            leg_index=leg_index, leg_name=leg_name))

    def _make_error_packer(self) -> ErrorStatePacker:
        """The ErrorState's template (bag.fields.ErrorStatePacker), checked once against rclpy's reading."""
        template = ErrorState()
        template.header.frame_id = self.frame_id
        packer = ErrorStatePacker(serialize_message(template))
        floats = np.linspace(-1.0, 1.0, ERROR_STATE_FLOATS)
        check = deserialize_message(packer.pack(1_234_567_890_123_456_789, floats, samples_used=7, samples_rejected=3,
                                                information_rank=12, leg_index=2, leg_name='check'), ErrorState)
        expected = ErrorState(state=floats[:12], sigma=floats[12:24], covariance=floats[24:168],
                              innovation=floats[168:171], innovation_covariance=floats[171:], samples_used=7,
                              samples_rejected=3, information_rank=12, leg_index=2, leg_name='check')
        expected.header.stamp = TimeMsg(sec=1_234_567_890, nanosec=123_456_789)
        expected.header.frame_id = self.frame_id
        if check != expected:
            raise StartupError(f'{TOPIC_ERROR_STATE}: the packed ErrorState does not read back as written')
        return packer

    def _check_finish(self) -> None:
        if self.finished or self.failure or self.done_at is None:
            return
        now = time.monotonic()
        # The last references may still be on their way (a loaded machine, a slow transport): finish once
        # the IMU stream is past the plan's end and the reference stream has been quiet for the grace.
        done_ns = self.collector.done_stamp_ns
        imu_past_end = done_ns is not None and self.newest_measured_ns is not None and self.newest_measured_ns > done_ns
        quiet = now - max(self.done_at, self.reference_heard_at) >= self.finish_grace_s
        imu_ended = (not imu_past_end and quiet and now - max(self.done_at, self.measured_heard_at) >= IMU_ENDED_S)
        if not (imu_past_end and quiet) and not imu_ended and now - self.done_at < self.finish_timeout_s:
            return
        # The plan ran on without this sensor's data: whatever its pairs say, its run is not complete.
        ended = imu_ended_reason(newest_measured_ns=self.newest_measured_ns, done_stamp_ns=done_ns)
        if ended:
            self.get_logger().error(ended)
        elif not quiet:
            self.get_logger().warning(f'finishing {self.finish_timeout_s:g} s after the plan completed although '
                                      'references still arrive')
        self.pairer.flush()
        self.finished = True
        if not len(self.collector):
            self._fail('the plan completed but no measured/reference pair was ever made')
            return
        samples = self.collector.samples()
        rejected = self.collector.rejected(saturated=self.saturated)
        try:
            outcome = calibrate(samples, spec=self.spec, plan=self.plan, noise_model=self.noise_model,
                                imu_rate_hz=self.imu_rate_hz, truth_state=self.truth_state,
                                out_dir=self.output_dir or None, rejected=rejected,
                                # Finishing only follows DONE; a foreign sample may be in the pairs
                                # once a second publisher was seen: then the result is never PASS.
                                run_complete=self.done_at is not None and not self.guard.foreign and not ended,
                                incomplete_reason='; '.join(r for r in (ended, self.guard.summary) if r),
                                rig=self.rig, site=self.site if self.rig is not None else None)
        except (CalibRigError, ValueError) as exc:
            self._fail(f'final estimate failed: {exc}')
            return
        self.result_pub.publish(self._result_message(outcome))
        self.get_logger().info(f'calibration {outcome.calibration.verdict}; '
                               f'{len(samples)} pairs; written to {outcome.calibration_path}')

    def _result_message(self, outcome) -> CalibrationResult:
        calibration = outcome.calibration
        by_name = calibration.by_name()
        msg = CalibrationResult()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.imu_frame
        msg.run_id = self.run_id
        msg.plan_name = self.plan.name
        msg.sensor_spec = self.spec.name
        msg.parameter_names = list(PARAMETER_NAMES)
        msg.value = [math.nan if by_name[n].value is None else by_name[n].value for n in PARAMETER_NAMES]
        uncertainty = calibration.judged_uncertainty()   # u_c with a budget: what the verdict judged
        msg.sigma = [math.nan if uncertainty[n] is None else uncertainty[n] for n in PARAMETER_NAMES]
        msg.observable = [bool(by_name[n].observable) for n in PARAMETER_NAMES]
        msg.verdict = [_VERDICT_CODES[calibration.parameter_verdicts[n]['verdict']] for n in PARAMETER_NAMES]
        msg.overall_verdict = _VERDICT_CODES[calibration.verdict]
        obs = calibration.observability
        msg.information_rank = int(obs.get('rank', 0))
        msg.condition_number = float(obs.get('condition_number') or math.nan)
        msg.samples_used = int(outcome.estimate.n_used)
        msg.samples_rejected = int(self.pairer.stats.rejected + self.saturated)
        msg.duration_s = (self.collector.stamps_ns[-1] - self.collector.stamps_ns[0]) * 1e-9
        advice = obs.get('advice') or ()
        advice_lines = [advice] if isinstance(advice, str) else [str(a) for a in advice]
        msg.summary = '; '.join([*calibration.verdict_reasons, *advice_lines])
        return msg

    def _fail(self, reason: str) -> None:
        """Publishing nonsense is worse than stopping: end the node, the cell runner reports why."""
        self.failure = reason
        self.exit_status = 1
        raise EstimatorError(reason)

    def _diagnose(self):
        stats = self.pairer.stats
        waiting_measured, waiting_reference = self.pairer.waiting
        losses = self.collector.losses()
        values = key_values(samples_used=self.filter.n_used, saturated=self.saturated, pairs=stats.pairs,
                            unpaired_measured=stats.unpaired_measured, unpaired_reference=stats.unpaired_reference,
                            out_of_order=stats.out_of_order, duplicate=stats.duplicate, evicted=stats.evicted,
                            waiting_measured=waiting_measured, waiting_reference=waiting_reference,
                            noise_model=self.noise_model, finished=self.finished,
                            poll_after_reference_s=self.inputs.phase_lag_value, **losses)
        if self.failure:
            return ERROR, self.failure, values
        if self.guard.foreign:
            return ERROR, self.guard.summary, values
        lost = losses['imu_samples_lost_in_legs'] + stats.unpaired_reference + stats.evicted
        if lost:
            # Samples of running legs that never reached this node, or a stream so far behind that the
            # memory bound gave up on it: pairs lost, not a pause. (Unpaired measured samples outside
            # the legs are the IMU's samples while nothing runs: expected.)
            return WARN, (f'{losses["imu_samples_lost_in_legs"]} IMU samples of running legs lost on the way, '
                          f'{stats.unpaired_reference} references without their IMU sample, {stats.evicted} '
                          'given up by the memory bound: the transport lost data or the machine is far '
                          'behind'), values
        if self.saturated or stats.out_of_order or stats.duplicate:
            return WARN, (f'{self.saturated} saturated, {stats.out_of_order} out of order, '
                          f'{stats.duplicate} duplicate'), values
        return OK, 'result published' if self.finished else 'estimating', values


def main(args=None) -> int:
    return run_node(EstimatorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
