"""Motor command node: runs the test plan on the speed controller, and is the cell's interlock.

Before anything moves it computes the largest safe table speed from the
plan's radius, the sensor's range and the table's rating
(core.kinematics.max_safe_omega_rad_s) and refuses a plan that exceeds it.
Then, leg by leg: stop, remount (in simulation by the simulator's control
port; on hardware the operator calls ``motor/confirm_remount``), settle, and
command each segment of the leg's speed profile. While the table may move it
stops it, and says why, when the encoder or IMU stream goes stale, when the
measured speed exceeds the limit, or when the controller reports a fault.
"""

from __future__ import annotations

import math
import time

from rclpy.node import Node
from std_srvs.srv import Trigger

from calib_rig.core.errors import CalibRigError
from calib_rig.core.kinematics import max_safe_omega_rad_s
from calib_rig.core.parameters import STANDARD_GRAVITY_MPS2
from calib_rig.core.plan import Hold, Leg, load_plan_for_sensor, segment_timing
from calib_rig.devices.errors import DeviceError
from calib_rig.devices.motor_driver import MotorDriver
from calib_rig.devices.motor_protocol import MOTOR_DEFAULT_BAUDRATE
from calib_rig.devices.serial_port import SerialLink
from calib_rig_msgs.msg import MotorState
from calib_rig.nodes.common import (ERROR, OK, RELIABLE_QOS, SENSOR_QOS, TOPIC_IMU, TOPIC_MOTOR, TOPIC_TABLE,
                                    Diagnostics, StartupError, declare_float, declare_int, declare_str,
                                    create_batched_subscription, key_values, run_node, stats_key_values)
from calib_rig_msgs.msg import TableState
from sensor_msgs.msg import Imu

_AT_REST_RAD_S = 0.02
_TICK_S = 0.02


class SimMountClient:
    """The simulator's control port: ``MOUNT φ ψ θ`` (rad) → ``OK``; what an operator does by hand."""

    def __init__(self, url: str):
        self._link = SerialLink(url, baudrate=115_200)
        self._link.reset_input()

    def mount(self, leg: Leg, *, timeout_s: float = 2.0) -> None:
        m = leg.mounting
        line = (f'MOUNT {math.radians(m.phi_deg):.12g} {math.radians(m.psi_deg):.12g} '
                f'{math.radians(m.theta_deg):.12g}\n')
        self._link.write(line.encode('ascii'))
        reply = b''
        deadline = time.monotonic() + timeout_s
        while not reply.endswith(b'\n') and time.monotonic() < deadline:
            reply += self._link.read(deadline - time.monotonic())
        text = reply.decode('ascii', 'replace').strip()
        if text != 'OK':
            raise DeviceError(self._link.name, f'simulator refused the remount: {text or "no reply"}')

    def close(self) -> None:
        self._link.close()


class MotorCommandNode(Node):

    def __init__(self):
        super().__init__('motor_command')
        port = declare_str(self, 'port', '', description='pyserial URL of the speed controller')
        control_port = declare_str(self, 'sim_control_port', '',
                                   description='simulator control port; empty on hardware (operator remounts)')
        plan_file = declare_str(self, 'plan_file', '', description='the test plan (config/plans/*.yaml)')
        baudrate = declare_int(self, 'baudrate', MOTOR_DEFAULT_BAUDRATE, low=9600, high=12_000_000,
                               description='serial baud rate (ignored on a pty)')
        sensor_range_g = declare_float(self, 'sensor_range_g', 18.0, low=0.5, high=1000.0,
                                       description='the sensor\'s specified range, g (ADIS16400: 18)')
        range_margin = declare_float(self, 'range_margin', 0.9, low=0.1, high=1.0,
                                     description='fraction of the sensor range the plan may use')
        table_rating_rad_s = declare_float(self, 'table_rating_rad_s', 36.6, low=0.1, high=500.0,
                                           description='the table\'s rated speed, rad/s')
        self.max_alpha_rad_s2 = declare_float(self, 'max_alpha_rad_s2', 1.2, low=0.01, high=100.0,
                                              description='largest ramp rate the plan may ask, rad/s²')
        self.stale_timeout_s = declare_float(self, 'stale_timeout_s', 0.5, low=0.05, high=10.0,
                                             description='stop the table when encoder or IMU is silent this long, s')
        self.overspeed_margin = declare_float(self, 'overspeed_margin', 0.05, low=0.0, high=0.5,
                                              description='fault when |ω| exceeds the limit by this fraction')
        self.remount_settle_s = declare_float(self, 'remount_settle_s', 0.5, low=0.0, high=60.0,
                                              description='wait after a remount before the leg starts, s')
        self.start_delay_s = declare_float(self, 'start_delay_s', 1.0, low=0.0, high=600.0,
                                           description='wait for the other nodes before the first leg, s')
        self.startup_timeout_s = declare_float(self, 'startup_timeout_s', 15.0, low=0.1, high=600.0,
                                               description='after the start delay, fault if encoder or IMU '
                                                           'are still silent this long, s')
        if not port:
            raise StartupError('motor_command: parameter port is empty: name the speed controller\'s serial port')
        if not plan_file:
            raise StartupError('motor_command: parameter plan_file is empty')
        try:
            self.plan = load_plan_for_sensor(plan_file, sensor_range_mps2=sensor_range_g * STANDARD_GRAVITY_MPS2,
                                             table_rating_rad_s=table_rating_rad_s,
                                             max_alpha_rad_s2=self.max_alpha_rad_s2, range_margin=range_margin)
            self.omega_limit_rad_s = max_safe_omega_rad_s(
                radius_m=self.plan.radius_m, sensor_range_mps2=sensor_range_g * STANDARD_GRAVITY_MPS2,
                table_rating_rad_s=table_rating_rad_s, range_margin=range_margin,
                max_alpha_rad_s2=self.max_alpha_rad_s2)
        except CalibRigError as exc:
            raise StartupError(f'motor_command: {exc}') from None
        try:
            self.driver = MotorDriver(port, max_speed_rad_s=self.omega_limit_rad_s,
                                      max_ramp_rad_s2=self.max_alpha_rad_s2, baudrate=baudrate)
            self.mount_client = SimMountClient(control_port) if control_port else None
            self.driver.enable()
        except DeviceError as exc:
            raise StartupError(f'motor_command: {exc}') from None
        self.get_logger().info(
            f'plan {self.plan.name!r}: {len(self.plan.legs)} legs, {self.plan.duration_s:.1f} s; '
            f'speed limit {self.omega_limit_rad_s:.3f} rad/s at r = {self.plan.radius_m} m')

        self.state = MotorState.STATE_IDLE
        self.leg_index = 0
        self.fault_reason = ''
        self.omega_command_rad_s = 0.0
        self.status = None
        self._t_start = time.monotonic()
        self._plan_t0 = None
        self._leg_t0 = None
        self._segment_index = -1
        self._remount_phase = None  # 'stopping' → 'mounting' → 'settling'
        self._settle_until = 0.0
        self._operator_confirmed = False
        self._last_table_s = None
        self._last_imu_s = None
        self._last_omega_rad_s = 0.0
        self.exit_status = 0

        self.state_pub = self.create_publisher(MotorState, TOPIC_MOTOR, RELIABLE_QOS)
        create_batched_subscription(self, TableState, TOPIC_TABLE, self._on_table, SENSOR_QOS)
        # Only the arrival time matters here: take the bytes, skip deserialisation.
        create_batched_subscription(self, Imu, TOPIC_IMU, self._on_imu, SENSOR_QOS, raw=True)
        self.create_service(Trigger, 'motor/confirm_remount', self._on_confirm_remount)
        self.create_service(Trigger, 'motor/stop', self._on_stop_request)
        self.create_timer(_TICK_S, self._tick)
        # 50 Hz: the reference model waits for a state stamped after each IMU sample (20 ms floor).
        self.create_timer(0.02, self._publish_state)
        self.diagnostics = Diagnostics(self, hardware_id=f'speed controller on {port}', collect=self._diagnose)

    # ------------------------------------------------------------------ inputs
    def _on_table(self, msg: TableState) -> None:
        self._last_table_s = time.monotonic()
        self._last_omega_rad_s = msg.omega_rad_s

    def _on_imu(self, _raw: bytes) -> None:
        self._last_imu_s = time.monotonic()

    def _on_confirm_remount(self, _request, response):
        if self.state == MotorState.STATE_REMOUNT and self._remount_phase == 'mounting':
            self._operator_confirmed = True
            response.success, response.message = True, f'remount for leg {self.leg_index} confirmed'
        else:
            response.success, response.message = False, 'no remount is awaited'
        return response

    def _on_stop_request(self, _request, response):
        self._fault('stopped on request (motor/stop)', emergency=False)
        response.success, response.message = True, 'table commanded to stop'
        return response

    # ------------------------------------------------------------------ loop
    def _tick(self) -> None:
        if self.state in (MotorState.STATE_DONE, MotorState.STATE_FAULT):
            self._query_quietly()
            return
        now = time.monotonic()
        try:
            self.status = self.driver.query()
        except DeviceError as exc:
            self._fault(f'speed controller: {exc}', emergency=False)
            return
        if self.status.faulted:
            self._fault(f'speed controller reports fault {self.status.fault_code.name}', emergency=True)
            return
        if abs(self._last_omega_rad_s) > self.omega_limit_rad_s * (1.0 + self.overspeed_margin):
            self._fault(f'measured speed {self._last_omega_rad_s:.3f} rad/s exceeds the limit '
                        f'{self.omega_limit_rad_s:.3f} rad/s', emergency=True)
            return
        if self.state == MotorState.STATE_IDLE:
            # Start once both streams are live; DDS discovery of a node started last can take a
            # few seconds on a loaded machine, so silence is a fault only after startup_timeout_s.
            if now - self._t_start < self.start_delay_s:
                return
            if self._streams_fresh(now):
                self._plan_t0 = now
                self._begin_remount(0)
            elif now - self._t_start >= self.start_delay_s + self.startup_timeout_s:
                self._check_streams(now)
            return
        self._check_streams(now)
        if self.state == MotorState.STATE_FAULT:
            return
        if self.state == MotorState.STATE_REMOUNT:
            self._advance_remount(now)
        elif self.state == MotorState.STATE_RUNNING:
            self._advance_leg(now)

    def _streams_fresh(self, now: float) -> bool:
        return all(last is not None and now - last <= self.stale_timeout_s
                   for last in (self._last_table_s, self._last_imu_s))

    def _check_streams(self, now: float) -> None:
        for name, last in (('encoder (table/state)', self._last_table_s), ('IMU (imu/data_raw)', self._last_imu_s)):
            if last is None or now - last > self.stale_timeout_s:
                age = 'never heard' if last is None else f'silent for {now - last:.2f} s'
                self._fault(f'{name} stale: {age} (timeout {self.stale_timeout_s} s)', emergency=False)
                return

    def _begin_remount(self, leg_index: int) -> None:
        self.leg_index = leg_index
        self.state = MotorState.STATE_REMOUNT
        self._remount_phase = 'stopping'
        self._operator_confirmed = False
        self.omega_command_rad_s = 0.0
        self._command(lambda: self.driver.stop())
        self._publish_state()

    def _advance_remount(self, now: float) -> None:
        leg = self.plan.legs[self.leg_index]
        if self._remount_phase == 'stopping':
            if abs(self.status.omega_rad_s) < _AT_REST_RAD_S and abs(self._last_omega_rad_s) < _AT_REST_RAD_S:
                self._remount_phase = 'mounting'
                if self.mount_client is None:
                    self.get_logger().info(f'leg {self.leg_index} ({leg.name}): mount the sensor as '
                                           f'{leg.mounting}, then call motor/confirm_remount')
        if self._remount_phase == 'mounting':
            if self.mount_client is not None:
                try:
                    self.mount_client.mount(leg)
                except DeviceError as exc:
                    self._fault(f'remount: {exc}', emergency=False)
                    return
                self._operator_confirmed = True
            if self._operator_confirmed:
                self._remount_phase = 'settling'
                self._settle_until = now + self.remount_settle_s
        if self._remount_phase == 'settling' and now >= self._settle_until:
            self.state = MotorState.STATE_RUNNING
            self._leg_t0 = now
            self._segment_index = -1
            self._publish_state()
            self.get_logger().info(f'leg {self.leg_index} ({leg.name}) running')

    def _advance_leg(self, now: float) -> None:
        leg = self.plan.legs[self.leg_index]
        durations, _, _ = segment_timing(leg.profile)
        t_leg = now - self._leg_t0
        elapsed, index = 0.0, len(durations)
        for k, duration in enumerate(durations):
            if t_leg < elapsed + duration:
                index = k
                break
            elapsed += duration
        if index < len(durations):
            if index != self._segment_index:
                self._segment_index = index
                self._command_segment(leg.profile[index])
            return
        # Profile done: wait for rest, then the next leg or the end.
        if abs(self.status.omega_rad_s) >= _AT_REST_RAD_S:
            if self.omega_command_rad_s != 0.0:
                self.omega_command_rad_s = 0.0
                self._command(lambda: self.driver.stop())
            return
        if self.leg_index + 1 < len(self.plan.legs):
            self._begin_remount(self.leg_index + 1)
        else:
            self.state = MotorState.STATE_DONE
            self._command(lambda: self.driver.stop())
            self._publish_state()
            self.get_logger().info('plan complete')

    def _command_segment(self, segment) -> None:
        if isinstance(segment, Hold):
            target = segment.omega_rad_s
            self._command(lambda: self.driver.set_speed(target))
        else:
            target = segment.ramp_to_rad_s
            self._command(lambda: (self.driver.set_ramp(segment.alpha_rad_s2), self.driver.set_speed(target)))
        self.omega_command_rad_s = target

    def _command(self, action) -> None:
        try:
            action()
        except CalibRigError as exc:
            self._fault(f'speed controller refused a command: {exc}', emergency=True)

    def _fault(self, reason: str, *, emergency: bool) -> None:
        if self.state == MotorState.STATE_FAULT:
            return
        self.state = MotorState.STATE_FAULT
        self.fault_reason = reason
        self.omega_command_rad_s = 0.0
        self.exit_status = 1
        self.get_logger().error(f'stopping the table: {reason}')
        try:
            self.driver.emergency_stop() if emergency else self.driver.stop()
        except CalibRigError as exc:
            self.get_logger().error(f'the stop command itself failed: {exc}')
        self._publish_state()

    def _query_quietly(self) -> None:
        try:
            self.status = self.driver.query()  # keeps the controller's watchdog fed while stopped
        except CalibRigError:
            pass

    # ------------------------------------------------------------------ outputs
    def _publish_state(self) -> None:
        msg = MotorState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.state = self.state
        msg.leg_index = self.leg_index
        msg.leg_name = self.plan.legs[self.leg_index].name
        msg.plan_time_s = 0.0 if self._plan_t0 is None else time.monotonic() - self._plan_t0
        msg.omega_command_rad_s = float(self.omega_command_rad_s)
        msg.omega_limit_rad_s = float(self.omega_limit_rad_s)
        msg.fault_reason = self.fault_reason
        if self.status is not None:
            msg.omega_setpoint_rad_s = float(self.status.omega_setpoint_rad_s)
            msg.omega_reported_rad_s = float(self.status.omega_rad_s)
            msg.current_a = float(self.status.current_a)
            msg.enabled = bool(self.status.enabled)
        self.state_pub.publish(msg)

    def _diagnose(self):
        values = key_values(port=self.driver.port, connected=self.driver.connected,
                            omega_limit_rad_s=self.omega_limit_rad_s, state=self.state, leg=self.leg_index,
                            omega_command_rad_s=self.omega_command_rad_s) + stats_key_values(self.driver.stats)
        if self.state == MotorState.STATE_FAULT:
            return ERROR, self.fault_reason, values
        return OK, {0: 'idle', 1: 'running', 2: 'remounting', 3: 'plan complete'}.get(self.state, '?'), values

    def close(self) -> None:
        # Whatever ended the node, the last word to the controller is: stop.
        try:
            self.driver.stop()
        except CalibRigError:
            pass
        self.driver.close()
        if self.mount_client is not None:
            self.mount_client.close()


def main(args=None) -> int:
    return run_node(MotorCommandNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
