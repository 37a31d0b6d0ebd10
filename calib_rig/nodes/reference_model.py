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

It also says where the sensor is: a tf2 static transform ``table`` (the encoder's frame_id) →
``imu_link`` (the IMU driver's) on ``/tf_static`` (reliable, transient local, depth 1: tf2's
static convention), the nominal pose of core.frames for the first leg at start and for each new
leg once the motor state shows it RUNNING. The pip wheels do not ship ``tf2_msgs``: scripts/setup.sh
builds its TFMessage (third_party/tf2_msgs/, upstream's definition) where no real one is importable.
Where ``tf2_msgs`` is not importable all the same, nothing is published and the diagnostics say so.

Several sensors (the table's configuration lists them): one node for the table, in the cell's
namespace, with one ReferenceModel per sensor (its block's radius and azimuth) fed the same encoder
and motor streams: ``<id>/imu/data_raw`` in, ``<id>/imu/reference`` out, ``table`` →
``<id>/imu_link`` on /tf_static. The encoder is read and decoded once for all of them.
"""

from __future__ import annotations

from dataclasses import replace

from geometry_msgs.msg import TransformStamped  # type: ignore[import-untyped, import-not-found]
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from calib_rig.bag.fields import ImuPacker, imu_fields, table_fields
from calib_rig.core.frames import sensor_pose_in_table
from calib_rig.core.reference import STATE_RUNNING, Reference, ReferenceModel
from calib_rig.nodes.common import (
    ERROR,
    LATCHED_QOS,
    MOTOR_STATE_QOS,
    OK,
    SENSOR_QOS,
    WARN,
    Diagnostics,
    PolledInputs,
    PublisherGuard,
    StartupError,
    device_configuration,
    key_values,
    node_configuration,
    run_node,
    stamp_ns,
)
from calib_rig.topics import TOPIC_IMU, TOPIC_MOTOR, TOPIC_REFERENCE, TOPIC_TABLE, TOPIC_TF_STATIC, sensor_topic
from calib_rig_msgs.msg import MotorState, TableState

try:
    from tf2_msgs.msg import TFMessage  # type: ignore[import-not-found, import-untyped]
    HAVE_TF2_MSGS = True
except ImportError:   # not among the pinned wheels: scripts/setup.sh not run, or a process without .install/env.sh
    HAVE_TF2_MSGS = False


# How often the input streams are read (PolledInputs): the latency it adds at most, s.
POLL_PERIOD_S = 0.005


class _SensorStream:
    """One sensor's side of the node: its IMU input, its model, its reference publisher, its tf leg."""

    def __init__(self, *, sensor_id: str, model: ReferenceModel, imu_frame: str, radius_m: float,
                 azimuth_rad: float) -> None:
        self.sensor_id = sensor_id
        self.imu_topic = sensor_topic(TOPIC_IMU, sensor_id)
        self.reference_topic = sensor_topic(TOPIC_REFERENCE, sensor_id)
        self.model = model
        self.imu_frame = imu_frame
        self.radius_m = radius_m
        self.azimuth_rad = azimuth_rad     # where its block stands on the table (core.frames)
        self.publisher = None
        self.packer: ImuPacker | None = None
        self.tf_leg: int | None = None


class ReferenceModelNode(Node):

    def __init__(self):
        super().__init__('reference_model')
        config, params = node_configuration(self)
        sampling, _ = device_configuration(config)
        self.plan = config.plan
        base_frame = str(config.nodes['imu_driver']['frame_id'])

        def model(radius_m: float) -> ReferenceModel:
            return ReferenceModel(replace(config.plan, radius_m=radius_m), half_window_s=params['half_window_s'],
                                  encoder_sample_period_s=sampling.encoder_sample_period_s,
                                  pending_timeout_s=params['pending_timeout_s'], gravity_mps2=config.site.gravity_mps2)

        if config.sensors:
            self.streams = [_SensorStream(sensor_id=place.sensor_id, model=model(place.radius_m),
                                          imu_frame=config.sensor_frame_id(k), radius_m=place.radius_m,
                                          azimuth_rad=place.azimuth_rad) for k, place in enumerate(config.sensors)]
        else:
            azimuth = config.sensor.azimuth_rad if config.sensor is not None else 0.0
            self.streams = [_SensorStream(sensor_id='', model=model(config.plan.radius_m), imu_frame=base_frame,
                                          radius_m=config.plan.radius_m, azimuth_rad=azimuth)]
        for stream in self.streams:
            stream.publisher = self.create_publisher(Imu, stream.reference_topic, SENSOR_QOS)
        # Both streams in batches (PolledInputs), the encoder's first so that its samples are in before
        # the IMU samples they answer; the references go out as bytes packed into a template
        # (bag.fields.ImuPacker) made from the first IMU sample's frame_id.
        # The motor state is polled too, first: a leg's RUNNING is in before the samples it concerns.
        # The encoder's arrival makes references decidable: the polls lock to its bursts (phase_lock).
        # The inputs only add; one drain per poll publishes what they made decidable.
        self.inputs = PolledInputs(self, period_s=POLL_PERIOD_S, after_poll=self._drain)
        self.inputs.add(MotorState, TOPIC_MOTOR, self._on_motor_batch, qos=MOTOR_STATE_QOS)
        self.inputs.add(TableState, TOPIC_TABLE, self._on_table, phase_lock=True)
        for stream in self.streams:
            self.inputs.add(Imu, stream.imu_topic, lambda batch, stream=stream: self._on_imu(stream, batch))
        self._table_checked = False
        self.create_timer(0.1, self.inputs.locked(self._expire))
        # Samples that waited too long while a leg ran are lost to the calibration; those dropped
        # before the first motor state or after the plan ended (nothing runs) are not.
        self._running_leg: int | None = None
        self.dropped_while_running = dict.fromkeys((s.sensor_id for s in self.streams), 0)
        self.guard = PublisherGuard(self, (TOPIC_TABLE, TOPIC_MOTOR, *(s.imu_topic for s in self.streams)),
                                    on_foreign=self._on_foreign_publisher)
        self.table_frame = str(config.nodes['encoder']['frame_id'])
        self.tf_publisher = self.create_publisher(TFMessage, TOPIC_TF_STATIC, LATCHED_QOS) if HAVE_TF2_MSGS else None
        if self.tf_publisher is None:
            self.get_logger().info(f'tf2_msgs is not installed: no {self.table_frame} -> '
                                   f'{", ".join(s.imu_frame for s in self.streams)} transform on {TOPIC_TF_STATIC}')
        self._publish_leg_transform(0, stamp=self.get_clock().now().to_msg())
        self.diagnostics = Diagnostics(self, hardware_id='input-acceleration model',
                                       collect=self.inputs.locked(self._diagnose))
        self.inputs.start()

    def _publish_leg_transform(self, leg_index: int, *, stamp) -> None:
        """The leg's nominal table → imu_link pose of each sensor (core.frames) on /tf_static, latched."""
        if not 0 <= leg_index < len(self.plan.legs):
            return
        transforms = []
        for stream in self.streams:
            if leg_index == stream.tf_leg:
                continue
            stream.tf_leg = leg_index
            pose = sensor_pose_in_table(stream.model.transforms[leg_index], radius_m=stream.radius_m,
                                        azimuth_rad=stream.azimuth_rad)
            transform = TransformStamped()
            transform.header.stamp = stamp
            transform.header.frame_id = self.table_frame
            transform.child_frame_id = stream.imu_frame
            t, q = transform.transform.translation, transform.transform.rotation
            t.x, t.y, t.z = pose.translation_m
            q.x, q.y, q.z, q.w = pose.rotation_xyzw
            transforms.append(transform)
        if transforms and self.tf_publisher is not None:
            # One message with every sensor's frame: a latched depth-1 topic keeps only the last message.
            self.tf_publisher.publish(TFMessage(transforms=transforms))

    def _expire(self) -> None:
        for stream in self.streams:
            dropped = stream.model.expire()
            if dropped and self._running_leg is not None:
                self.dropped_while_running[stream.sensor_id] += dropped

    def _on_foreign_publisher(self, topic: str, names: list[str]) -> None:
        self.get_logger().error(f'a second publisher on {topic}: {", ".join(names)}; its samples may be in the '
                                'reference from now on')
        self.diagnostics.force_update()   # the guard has recorded it: the status names the publishers

    def _on_motor_batch(self, batch: list[bytes]) -> None:
        for raw in batch:
            self._on_motor(deserialize_message(raw, MotorState))

    def _on_motor(self, msg: MotorState) -> None:
        self._running_leg = int(msg.leg_index) if msg.state == STATE_RUNNING else None
        if self._running_leg is not None:
            self._publish_leg_transform(self._running_leg, stamp=msg.header.stamp)
        for stream in self.streams:
            stream.model.add_motor_state(stamp_ns=stamp_ns(msg.header.stamp), state=msg.state,
                                         leg_index=msg.leg_index, drain=False)

    def _on_table(self, batch: list[bytes]) -> None:
        if not self._table_checked:
            msg = deserialize_message(batch[0], TableState)
            if table_fields(batch[0]) != (stamp_ns(msg.header.stamp), msg.angle_rad):
                raise StartupError(f'{TOPIC_TABLE}: the fast TableState reader disagrees with rclpy')
            self._table_checked = True
        fields = [table_fields(raw) for raw in batch]    # decoded once for every sensor's model
        for stream in self.streams:
            self._publish(stream, stream.model.add_encoder_batch(fields, drain=False))

    def _on_imu(self, stream: _SensorStream, batch: list[bytes]) -> None:
        if stream.packer is None:
            stream.packer = self._make_packer(stream, batch[0])
        stream.model.add_imu_batch([(imu_fields(raw)[0], None) for raw in batch], drain=False)

    def _drain(self) -> None:
        for stream in self.streams:
            self._publish(stream, stream.model.drain_batch())

    @staticmethod
    def _make_packer(stream: _SensorStream, first: bytes) -> ImuPacker:
        """The reference's template: the IMU's frame_id, no orientation (covariance[0] = −1, REP-145)."""
        msg = deserialize_message(first, Imu)
        a, w = msg.linear_acceleration, msg.angular_velocity
        if imu_fields(first) != (stamp_ns(msg.header.stamp), (a.x, a.y, a.z), (w.x, w.y, w.z)):
            raise StartupError(f'{stream.imu_topic}: the fast sensor_msgs/Imu reader disagrees with rclpy')
        template = Imu()
        template.header.frame_id = msg.header.frame_id
        template.orientation_covariance[0] = -1.0
        packer = ImuPacker(serialize_message(template))
        check = deserialize_message(packer.pack(stamp_ns(msg.header.stamp), (1.0, 2.0, 3.0), (4.0, 5.0, 6.0)), Imu)
        if (check.header.frame_id != msg.header.frame_id or check.angular_velocity.z != 3.0
                or check.linear_acceleration.x != 4.0 or check.header.stamp != msg.header.stamp):
            raise StartupError(f'{stream.reference_topic}: the packed reference does not read back as written')
        return packer

    @staticmethod
    def _publish(stream: _SensorStream, references: list[Reference]) -> None:
        if not references:
            return
        if stream.packer is None:   # a reference can only follow an IMU sample, which made the packer
            raise StartupError(f'{stream.reference_topic}: a reference before any IMU sample')
        pack, publish = stream.packer.pack, stream.publisher.publish
        for reference in references:
            publish(pack(reference.stamp_ns, tuple(reference.rate_rad_s.tolist()),
                         tuple(reference.accel_mps2.tolist())))

    def _diagnose(self):
        level, messages, values = OK, [], []
        if self.tf_publisher is None:
            tf_static = 'not published (tf2_msgs not installed)'
        else:
            tf_static = ', '.join(f'{self.table_frame} -> {s.imu_frame}, leg {s.tf_leg}' for s in self.streams)
        values += key_values(plan=self.plan.name, tf_static=tf_static, poll_after_encoder_s=self.inputs.phase_lag_value)
        for stream in self.streams:
            model, prefix = stream.model, f'{stream.sensor_id}.' if stream.sensor_id else ''
            skipped = model.skipped
            dropped = self.dropped_while_running[stream.sensor_id]
            # skipped_not_running (remounts, before and after the plan) and waits outside a running
            # leg are expected: only a sample lost while a leg ran is a warning.
            values += key_values(**{f'{prefix}{k}': v for k, v in dict(
                published=model.published, pending=model.pending, half_window_s=model.history.half_window_s,
                **{f'skipped_{k}': v for k, v in skipped.items()}, waited_too_long_while_running=dropped).items()})
            if skipped['encoder_gap'] or dropped:
                level = WARN
                messages.append(f'{stream.sensor_id + ": " if stream.sensor_id else ""}'
                                f'{skipped["encoder_gap"] + dropped} IMU samples of a running leg got no reference '
                                f'({skipped["encoder_gap"]} in encoder gaps, {dropped} waited too long)')
        if self.guard.foreign:
            return ERROR, self.guard.summary, values
        return level, '; '.join(messages) or 'running', values


def main(args=None) -> int:
    return run_node(ReferenceModelNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
