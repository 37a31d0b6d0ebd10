"""Input-acceleration model node: the reference specific force in the sensor frame.

For every IMU sample it publishes, with the IMU's own stamp, on
``imu/reference`` (sensor_msgs/Imu) the input the sensor should have felt:
a = T (α r, ω² r, g), with ω and α fitted from the encoder angle stream
around that stamp (core.reference) and T the current leg's mounting
(core.kinematics, eq. 3.7). Samples taken while the table is being
remounted, or where the encoder stream has a gap, get no reference: they are
counted, and so the estimator never pairs them.
"""

from __future__ import annotations

import bisect
import math
from collections import deque

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Imu

from calib_rig.core.errors import CalibRigError
from calib_rig.core.kinematics import ENCODER_COUNTS_PER_REV
from calib_rig.core.plan import load_plan
from calib_rig.core.reference import (EncoderHistory, NoCoverage, NotReady, reference_accel_sensor_mps2,
                                      unwrap_counts)
from calib_rig_msgs.msg import MotorState, TableState
from calib_rig.nodes.common import (OK, RELIABLE_QOS, SENSOR_QOS, TOPIC_IMU, TOPIC_MOTOR, TOPIC_REFERENCE,
                                    TOPIC_TABLE, WARN, Diagnostics, StartupError, declare_float, declare_str,
                                    create_batched_subscription, key_values, run_node, stamp_ns)

_UNLIMITED = 1e9  # the motor command node enforces the speed limits; here the plan only gives geometry


class ReferenceModelNode(Node):

    def __init__(self):
        super().__init__('reference_model')
        plan_file = declare_str(self, 'plan_file', '', description='test plan: radius and each leg\'s mounting')
        half_window_s = declare_float(self, 'half_window_s', 0.02, low=0.002, high=0.5,
                                      description='half width of the encoder fit window, s (also the latency floor)')
        encoder_period_s = declare_float(self, 'encoder_sample_period_s', 0.002, low=1e-4, high=0.1,
                                         description='encoder sampling period T_s, s')
        self.pending_timeout_s = declare_float(self, 'pending_timeout_s', 1.0, low=0.05, high=10.0,
                                               description='an IMU sample waiting longer for encoder data is dropped')
        if not plan_file:
            raise StartupError('reference_model: parameter plan_file is empty')
        try:
            self.plan = load_plan(plan_file, max_safe_omega_rad_s=_UNLIMITED, max_alpha_rad_s2=_UNLIMITED)
        except CalibRigError as exc:
            raise StartupError(f'reference_model: {exc}') from None
        self.transforms = [leg.transform() for leg in self.plan.legs]
        self.history = EncoderHistory(half_window_s=half_window_s, sample_period_s=encoder_period_s)
        self._last_counts: int | None = None
        # (stamp_ns, state, leg_index) in stamp order: which leg was mounted when.
        self._leg_stamps_ns: list[int] = []
        self._leg_states: list[tuple[int, int]] = []
        self._pending: deque[Imu] = deque()
        self._motor_latest_ns = -1
        self.published = 0
        self.skipped = {'not_running': 0, 'encoder_gap': 0, 'waited_too_long': 0}
        self.publisher = self.create_publisher(Imu, TOPIC_REFERENCE, SENSOR_QOS)
        create_batched_subscription(self, TableState, TOPIC_TABLE, self._on_table, SENSOR_QOS)
        create_batched_subscription(self, Imu, TOPIC_IMU, self._on_imu, SENSOR_QOS)
        self.create_subscription(MotorState, TOPIC_MOTOR, self._on_motor, RELIABLE_QOS)
        self.create_timer(0.1, self._expire_pending)
        self.diagnostics = Diagnostics(self, hardware_id='input-acceleration model', collect=self._diagnose)

    def _on_motor(self, msg: MotorState) -> None:
        key = stamp_ns(msg.header.stamp)
        state = (msg.state, msg.leg_index)
        changed = not self._leg_states or self._leg_states[-1] != state
        if changed and (not self._leg_stamps_ns or key >= self._leg_stamps_ns[-1]):
            self._leg_stamps_ns.append(key)
            self._leg_states.append(state)
        self._motor_latest_ns = max(self._motor_latest_ns, key)
        self._drain()

    def _leg_at(self, key_ns: int) -> int | None:
        """The leg index mounted and running at this stamp, or None (remount, idle, fault, unknown)."""
        k = bisect.bisect_right(self._leg_stamps_ns, key_ns) - 1
        if k < 0:
            return None
        state, leg_index = self._leg_states[k]
        if state != MotorState.STATE_RUNNING or not 0 <= leg_index < len(self.transforms):
            return None
        return leg_index

    def _on_table(self, msg: TableState) -> None:
        counts = int(round(msg.angle_rad * ENCODER_COUNTS_PER_REV / (2.0 * math.pi))) % ENCODER_COUNTS_PER_REV
        self._last_counts = unwrap_counts(self._last_counts, counts, counts_per_rev=ENCODER_COUNTS_PER_REV)
        self.history.append(stamp_ns(msg.header.stamp) * 1e-9, self._last_counts * 2.0 * math.pi / ENCODER_COUNTS_PER_REV)
        self._drain()

    def _on_imu(self, msg: Imu) -> None:
        self._pending.append(msg)
        self._drain()

    def _drain(self) -> None:
        while self._pending:
            imu = self._pending[0]
            key_ns = stamp_ns(imu.header.stamp)
            if key_ns > self._motor_latest_ns:
                # Which leg is mounted at this stamp is known only once a motor state stamped at or
                # after it has arrived: a REMOUNT still on its way must not let this sample through
                # with the previous leg's mounting (seen at 819.2 Hz under load).
                return
            leg_index = self._leg_at(key_ns)
            if leg_index is None:
                self._pending.popleft()
                self.skipped['not_running'] += 1
                continue
            try:
                motion = self.history.motion_at(key_ns * 1e-9)
            except NotReady:
                return
            except NoCoverage:
                self._pending.popleft()
                self.skipped['encoder_gap'] += 1
                continue
            self._pending.popleft()
            self._publish(imu, motion, leg_index)

    def _publish(self, imu: Imu, motion, leg_index: int) -> None:
        transform = self.transforms[leg_index]
        accel = reference_accel_sensor_mps2(motion, transform=transform, radius_m=self.plan.radius_m)
        rate = transform @ np.array([0.0, 0.0, motion.omega_rad_s])  # the table's spin in sensor axes
        msg = Imu()
        msg.header = imu.header
        msg.orientation_covariance[0] = -1.0
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (float(v) for v in rate)
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = (float(v) for v in accel)
        self.publisher.publish(msg)
        self.published += 1

    def _expire_pending(self) -> None:
        newest = self._pending[-1] if self._pending else None
        while self._pending and newest is not None:
            age_s = (stamp_ns(newest.header.stamp) - stamp_ns(self._pending[0].header.stamp)) * 1e-9
            if age_s <= self.pending_timeout_s:
                break
            self._pending.popleft()
            self.skipped['waited_too_long'] += 1

    def _diagnose(self):
        values = key_values(plan=self.plan.name, published=self.published, pending=len(self._pending),
                            half_window_s=self.history.half_window_s,
                            **{f'skipped_{k}': v for k, v in self.skipped.items()})
        if self.skipped['encoder_gap'] or self.skipped['waited_too_long']:
            return WARN, 'IMU samples without encoder coverage', values
        return OK, 'running', values


def main(args=None) -> int:
    return run_node(ReferenceModelNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
