"""Input-acceleration model node: the reference specific force in the sensor frame.

For every IMU sample it publishes, with the IMU's own stamp, on
``imu/reference`` (sensor_msgs/Imu) the input the sensor should have felt:
a = T (α r, ω² r, g), with ω and α fitted from the encoder angle stream
around that stamp (core.reference) and T the current leg's mounting
(core.kinematics, eq. 3.7). Samples taken while the table is being
remounted, or where the encoder stream has a gap, get no reference: they are
counted, and so the estimator never pairs them. The rules are
core.reference.ReferenceModel's, which the offline pipeline runs too; this
node only converts messages.
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Imu

from calib_rig.core.reference import Reference, ReferenceModel
from calib_rig.nodes.common import (
    ERROR,
    OK,
    RELIABLE_QOS,
    SENSOR_QOS,
    WARN,
    Diagnostics,
    PublisherGuard,
    create_batched_subscription,
    device_configuration,
    key_values,
    node_configuration,
    run_node,
    stamp_ns,
)
from calib_rig.topics import TOPIC_IMU, TOPIC_MOTOR, TOPIC_REFERENCE, TOPIC_TABLE
from calib_rig_msgs.msg import MotorState, TableState


class ReferenceModelNode(Node):

    def __init__(self):
        super().__init__('reference_model')
        config, params = node_configuration(self)
        sampling, _ = device_configuration(config)
        self.plan = config.plan
        self.model = ReferenceModel(config.plan, half_window_s=params['half_window_s'],
                                    encoder_sample_period_s=sampling.encoder_sample_period_s,
                                    pending_timeout_s=params['pending_timeout_s'],
                                    gravity_mps2=config.site.gravity_mps2)
        self.publisher = self.create_publisher(Imu, TOPIC_REFERENCE, SENSOR_QOS)
        create_batched_subscription(self, TableState, TOPIC_TABLE, self._on_table, SENSOR_QOS)
        create_batched_subscription(self, Imu, TOPIC_IMU, self._on_imu, SENSOR_QOS)
        self.create_subscription(MotorState, TOPIC_MOTOR, self._on_motor, RELIABLE_QOS)
        self.create_timer(0.1, self.model.expire)
        self.guard = PublisherGuard(self, (TOPIC_TABLE, TOPIC_IMU, TOPIC_MOTOR), on_foreign=self._on_foreign_publisher)
        self.diagnostics = Diagnostics(self, hardware_id='input-acceleration model', collect=self._diagnose)

    def _on_foreign_publisher(self, topic: str, names: list[str]) -> None:
        self.get_logger().error(f'a second publisher on {topic}: {", ".join(names)}; its samples may be in the '
                                'reference from now on')

    def _on_motor(self, msg: MotorState) -> None:
        self._publish(self.model.add_motor_state(stamp_ns=stamp_ns(msg.header.stamp), state=msg.state,
                                                 leg_index=msg.leg_index))

    def _on_table(self, msg: TableState) -> None:
        self._publish(self.model.add_encoder(stamp_ns=stamp_ns(msg.header.stamp), angle_rad=msg.angle_rad))

    def _on_imu(self, msg: Imu) -> None:
        self._publish(self.model.add_imu(stamp_ns=stamp_ns(msg.header.stamp), token=msg.header))

    def _publish(self, references: list[Reference]) -> None:
        for reference in references:
            msg = Imu()
            msg.header = reference.token
            msg.orientation_covariance[0] = -1.0
            rate, accel = np.asarray(reference.rate_rad_s, dtype=float), np.asarray(reference.accel_mps2, dtype=float)
            msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (float(v) for v in rate)
            msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = (float(v) for v in accel)
            self.publisher.publish(msg)

    def _diagnose(self):
        skipped = self.model.skipped
        values = key_values(plan=self.plan.name, published=self.model.published, pending=self.model.pending,
                            half_window_s=self.model.history.half_window_s,
                            **{f'skipped_{k}': v for k, v in skipped.items()})
        if self.guard.foreign:
            return ERROR, self.guard.summary, values
        if skipped['encoder_gap'] or skipped['waited_too_long']:
            return WARN, 'IMU samples without encoder coverage', values
        return OK, 'running', values


def main(args=None) -> int:
    return run_node(ReferenceModelNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
