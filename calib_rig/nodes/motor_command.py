"""Motor command node: runs the test plan on the speed controller, and is the cell's interlock.

The plan comes checked from the runner (core.cell_config: the speed limit
follows from the plan's radius, the sensor spec's range and the table's
rating; an unsafe plan never reaches this node) and the driver refuses any
setpoint above that limit again. The plan's execution is
core.plan_runner.PlanRunner, ticked every 20 ms: leg by leg stop, remount (in
simulation by the simulator's control port; on hardware the operator, at the
runner's terminal), settle, and each segment of the leg's speed
profile. While the table may move the node stops it, and says why, when the
encoder or IMU stream goes stale, when either speed channel (the encoder's ω,
the controller's reported ω) exceeds the limit or the two disagree, or when the
controller reports a fault. On hardware a remount is confirmed by the operator
at the runner's terminal only (OperatorChannel); ``motor/stop`` and
``motor/estop`` are the only requests the node takes.
"""

from __future__ import annotations

import collections
import math
import sys
import threading
import time

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from calib_rig.bag.fields import stamp_ns, table_omega_rad_s
from calib_rig.core.errors import CalibRigError
from calib_rig.core.plan import Leg
from calib_rig.core.plan_runner import TICK_S, Mount, PlanRunner, RampTo, RunState, SetSpeed, Stop
from calib_rig.devices.errors import DeviceError
from calib_rig.devices.motor_driver import MotorDriver
from calib_rig.devices.serial_port import SerialLink
from calib_rig.nodes.common import (
    ERROR,
    MOTOR_STATE_QOS,
    NEWEST_ONLY_QOS,
    OK,
    WARN,
    Diagnostics,
    PolledInputs,
    PublisherGuard,
    StartupError,
    SteadyLoop,
    device_configuration,
    key_values,
    node_configuration,
    run_node,
    stats_key_values,
)
from calib_rig.topics import TOPIC_IMU, TOPIC_MOTOR, TOPIC_TABLE, sensor_topic
from calib_rig_msgs.msg import MotorState, TableState


class SimMountClient:
    """The simulator's control port: ``MOUNT φ ψ θ [TURNED]`` (rad) → ``OK``; what an operator does by hand."""

    def __init__(self, url: str):
        self._link = SerialLink(url, baudrate=115_200)
        self._link.reset_input()

    def mount(self, leg: Leg, *, timeout_s: float = 2.0) -> None:
        m = leg.mounting
        line = (f'MOUNT {math.radians(m.phi_deg):.12g} {math.radians(m.psi_deg):.12g} '
                f'{math.radians(m.theta_deg):.12g}{" TURNED" if leg.sensor_turned_180 else ""}\n')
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


class OperatorChannel:
    """Lines "CONFIRM <leg index>" on this node's standard input: the runner passes the operator's Enter.

    A pipe held by the runner only: no participant of any DDS domain can write to it.
    """

    def __init__(self, stream) -> None:
        self._stream = stream
        self._legs: list[int] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._read, name='operator-channel', daemon=True).start()

    def _read(self) -> None:
        for line in self._stream:
            words = line.split()
            if len(words) == 2 and words[0] == 'CONFIRM' and words[1].isdigit():
                with self._lock:
                    self._legs.append(int(words[1]))

    def confirmed_legs(self) -> list[int]:
        with self._lock:
            legs, self._legs = self._legs, []
        return legs


# The motor state's period (MotorState, 50 Hz): a state newer than each IMU sample reaches the reference model
# within it, under its 20 ms encoder window.
STATE_PERIOD_S = 0.02


class MotorCommandNode(Node):

    def __init__(self):
        # No /rosout: a log line from the interlock's thread must not become a DDS write that can block.
        super().__init__('motor_command', enable_rosout=False)
        config, params = node_configuration(self)
        _, ports = device_configuration(config)
        self.plan = config.plan
        self.omega_limit_rad_s = config.omega_limit_rad_s
        self.max_alpha_rad_s2 = params['max_alpha_rad_s2']
        self.stale_timeout_s = params['stale_timeout_s']
        self.overspeed_margin = params['overspeed_margin']
        self.disagreement_rad_s = params['speed_disagreement_rad_s']
        self.runner = PlanRunner(self.plan, remount_settle_s=params['remount_settle_s'],
                                 start_delay_s=params['start_delay_s'], startup_timeout_s=params['startup_timeout_s'])
        try:
            self.driver = MotorDriver(ports.motor, max_speed_rad_s=self.omega_limit_rad_s,
                                      max_ramp_rad_s2=self.max_alpha_rad_s2, baudrate=params['baudrate'])
            self.mount_client = SimMountClient(ports.control) if ports.control else None
            self.driver.enable()
        except DeviceError as exc:
            raise StartupError(f'motor_command: {exc}') from None
        self.get_logger().info(
            f'plan {self.plan.name!r}: {len(self.plan.legs)} legs, {self.plan.duration_s:.1f} s; '
            f'speed limit {self.omega_limit_rad_s:.3f} rad/s at r = {config.radius_m} m')
        self.status = None
        self._last_table_s = None
        # How old the encoder's newest sample is when a tick judges it (now − its stamp, on the host's clock):
        # the overspeed and disagreement rules react that much later than the table does. The largest since
        # the last diagnostics status, and of the whole run, in ms.
        self._table_stamp_ns: int | None = None
        self.encoder_view_age_max_ms = 0.0
        self.encoder_view_age_run_max_ms = 0.0
        # Each sensor's IMU stream (one without several sensors): when it was last heard.
        self.imu_topics = tuple(sensor_topic(TOPIC_IMU, sensor_id) for sensor_id in config.sensor_ids) or (TOPIC_IMU,)
        self._last_imu_s: dict[str, float | None] = dict.fromkeys(self.imu_topics)
        self.silent_imus: list[str] = []    # of several, those gone stale while the others go on
        self._last_omega_rad_s = 0.0
        self._published_state = (self.runner.state, self.runner.leg_index)
        self.exit_status = 0
        # The interlock runs on a thread of its own (a SteadyLoop): a publish that blocks (a DDS peer
        # killed mid-write holds a writer for up to a second) or a busy executor never delays a
        # check or a command. State changes it makes wait here, stamped when they happened, for the
        # state thread (_state_loop) to publish.
        self._lock = threading.RLock()
        self._changes: collections.deque[MotorState] = collections.deque()

        self.state_pub = self.create_publisher(MotorState, TOPIC_MOTOR, MOTOR_STATE_QOS)
        # Both streams are read by the interlock's own thread at each tick (PolledInputs without a
        # timer): the speed channel and the liveness it checks never wait for the executor. Of the
        # IMU only the arrival matters, of the encoder the newest ω: bytes, no deserialisation, and the
        # readers keep the newest message only (NEWEST_ONLY_QOS: one take a tick, not every sample).
        self.inputs = PolledInputs(self, period_s=None)
        self.inputs.add(TableState, TOPIC_TABLE, self._on_table, qos=NEWEST_ONLY_QOS)
        for topic in self.imu_topics:
            self.inputs.add(Imu, topic, lambda _batch, topic=topic: self._on_imu(topic), qos=NEWEST_ONLY_QOS)
        self._table_checked = False
        # Stopping is the only request anyone may make; a remount is confirmed at the runner's
        # terminal, which writes "CONFIRM <leg>" to this node's standard input (OperatorChannel).
        self.create_service(Trigger, 'motor/stop', self._on_stop_request)
        self.create_service(Trigger, 'motor/estop', self._on_estop_request)
        self.operator = OperatorChannel(sys.stdin) if self.mount_client is None else None
        # The interlock trusts one encoder and one IMU a sensor: a second writer on any stops the table.
        self.guard = PublisherGuard(self, (TOPIC_TABLE, *self.imu_topics), on_foreign=self._on_foreign_publisher)
        # 50 Hz: the reference model waits for a state stamped after each IMU sample (20 ms floor). On a
        # thread of its own (an executor timer at 50 Hz costs ~3 % of a core in rclpy's wait-set rebuild alone,
        # bench/RESULTS.md), with its own lock: a publish that blocks never holds the interlock's.
        self._state_loop = SteadyLoop(self, name='motor-state', period_s=STATE_PERIOD_S, work=self._publish_state)
        self.diagnostics = Diagnostics(self, hardware_id=f'speed controller on {ports.motor}', collect=self._diagnose)
        # _tick every TICK_S on the monotonic clock, whatever the executor does; an error ends the node.
        self._interlock = SteadyLoop(self, name='interlock', period_s=TICK_S, work=self._tick, lock=self._lock,
                                     on_error=self._interlock_failed)
        self._interlock.start()
        self._state_loop.start()

    def _interlock_failed(self, exc: BaseException) -> None:
        """An error in the interlock's tick stops the table; the loop re-raises it on the executor."""
        with self._lock:
            self._fault(f'interlock failed: {exc!r}', emergency=True)

    # ------------------------------------------------------------------ inputs
    def _on_table(self, batch: list[bytes]) -> None:
        if not self._table_checked:   # the offset (bag.fields) must read what rclpy reads
            msg = deserialize_message(batch[-1], TableState)
            if table_omega_rad_s(batch[-1]) != msg.omega_rad_s:
                raise StartupError(f'{TOPIC_TABLE}: the fast TableState reader disagrees with rclpy')
            self._table_checked = True
        self._last_table_s = time.monotonic()
        self._last_omega_rad_s = table_omega_rad_s(batch[-1])
        self._table_stamp_ns = stamp_ns(batch[-1])

    def _on_imu(self, topic: str) -> None:
        self._last_imu_s[topic] = time.monotonic()

    def _confirmations(self) -> None:
        """The operator's word from the runner's terminal: confirm the awaited remount, refuse any other."""
        if self.operator is None:
            return
        for leg_index in self.operator.confirmed_legs():
            if leg_index == self.runner.leg_index and self.runner.confirm_remount():
                self.get_logger().info(f'remount for leg {leg_index} confirmed by the operator')
            else:
                self.get_logger().warning(f'confirmation for leg {leg_index} refused: no such remount is awaited')

    def _on_foreign_publisher(self, topic: str, names: list[str]) -> None:
        with self._lock:
            self._fault(f'a second publisher on {topic}: {", ".join(names)}', emergency=False)
        # At once, not at the next second: the runner may end the run before then, and the bag must say why.
        self.diagnostics.force_update()

    def _on_stop_request(self, _request, response):
        with self._lock:
            self._fault('stopped on request (motor/stop)', emergency=False)
        response.success, response.message = True, 'table commanded to stop'
        return response

    def _on_estop_request(self, _request, response):
        with self._lock:
            self._fault('emergency stop on request (motor/estop)', emergency=True)
            if self.runner.state == RunState.FAULT:   # already faulted: brake all the same
                self._execute([Stop(emergency=True)])
        response.success, response.message = True, 'table braked (ESTOP)'
        return response

    # ------------------------------------------------------------------ loop
    def _tick(self) -> None:
        self.inputs.poll()
        if self._table_stamp_ns is not None and self.runner.state == RunState.RUNNING:
            age_ms = (time.time_ns() - self._table_stamp_ns) / 1e6
            self.encoder_view_age_max_ms = max(self.encoder_view_age_max_ms, age_ms)
            self.encoder_view_age_run_max_ms = max(self.encoder_view_age_run_max_ms, age_ms)
        if self.runner.finished:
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
        speed_fault = self._speed_fault(now)
        if speed_fault:
            self._fault(speed_fault, emergency=True)
            return
        self._confirmations()
        stale = self._stale_stream(now)
        if stale and self.runner.state != RunState.IDLE:
            self._fault(stale, emergency=False)
            return
        commands = self.runner.tick(now, controller_omega_rad_s=self.status.omega_rad_s,
                                    encoder_omega_rad_s=self._last_omega_rad_s, stale_stream=stale)
        self._execute(commands)
        if self.runner.state == RunState.FAULT and not self.exit_status:
            self.exit_status = 1
            self.get_logger().error(f'stopping the table: {self.runner.fault_reason}')
        if (self.runner.state, self.runner.leg_index) != self._published_state:
            self._record_change()
            if self.runner.state == RunState.RUNNING:
                leg = self.plan.legs[self.runner.leg_index]
                self.get_logger().info(f'leg {self.runner.leg_index} ({leg.name}) running')
            elif self.runner.state == RunState.DONE:
                self.get_logger().info('plan complete')

    def _speed_fault(self, now: float) -> str:
        """Two channels: the encoder's ω and the controller's. Either over the limit, or both fresh and apart."""
        limit = self.omega_limit_rad_s * (1.0 + self.overspeed_margin)
        controller = self.status.omega_rad_s
        for name, omega in (('encoder', self._last_omega_rad_s), ('controller', controller)):
            if abs(omega) > limit:
                return (f'{name} speed {omega:.3f} rad/s exceeds the limit {self.omega_limit_rad_s:.3f} rad/s '
                        f'(+{self.overspeed_margin:.0%})')
        encoder_fresh = self._last_table_s is not None and now - self._last_table_s <= self.stale_timeout_s
        if encoder_fresh and abs(self._last_omega_rad_s - controller) > self.disagreement_rad_s:
            return (f'speed channels disagree: encoder {self._last_omega_rad_s:.3f} rad/s, controller '
                    f'{controller:.3f} rad/s (tolerance {self.disagreement_rad_s:g} rad/s)')
        return ''

    def _stale_stream(self, now: float) -> str:
        """Why the run cannot go on ('' if it can): the encoder stale, or every IMU.

        With several sensors one IMU gone silent costs that sensor's result, not the run's: the
        table goes on for the others (its estimator names it), and stops once no IMU is heard.
        """
        def stale(last: float | None) -> str:
            if last is None:
                return 'never heard'
            return f'silent for {now - last:.2f} s' if now - last > self.stale_timeout_s else ''

        encoder = stale(self._last_table_s)
        imus = {topic: stale(last) for topic, last in self._last_imu_s.items()}
        silent = [topic for topic, why in imus.items() if why]
        # Every stream that stops the run is named: they may fall silent together, and the first alone
        # would mislead (seen: an IMU driver killed outright, every stream the recorder and this node
        # heard stopped for 1.0 s, Fast DDS's shared-memory lock timeout; the encoder was named, not the IMU).
        reasons = [f'encoder ({TOPIC_TABLE}) stale: {encoder}'] if encoder else []
        # Before the plan starts every sensor must be heard: one that does not answer is not tested.
        if silent and (len(silent) == len(imus) or self.runner.state == RunState.IDLE):
            which = ', '.join(f'{topic} {imus[topic]}' for topic in silent)
            reasons.append(f'IMU{"s" if len(silent) > 1 else ""} stale: {which}')
        if reasons:
            return f'{"; ".join(reasons)} (timeout {self.stale_timeout_s} s)'
        if silent != self.silent_imus:
            newly = [topic for topic in silent if topic not in self.silent_imus]
            if newly:
                self.get_logger().error(f'{", ".join(newly)} stale ({", ".join(imus[t] for t in newly)}): that '
                                        'sensor\'s result is lost; the table goes on for the others')
            self.silent_imus = silent
        return ''

    def _execute(self, commands) -> None:
        for command in commands:
            try:
                if isinstance(command, SetSpeed):
                    self.driver.set_speed(command.omega_rad_s)
                elif isinstance(command, RampTo):
                    self.driver.set_ramp(command.alpha_rad_s2)
                    self.driver.set_speed(command.omega_rad_s)
                elif isinstance(command, Stop):
                    self.driver.emergency_stop() if command.emergency else self.driver.stop()
                elif isinstance(command, Mount):
                    self._mount(command.leg_index)
            except CalibRigError as exc:
                if isinstance(command, Stop):
                    self.get_logger().error(f'the stop command itself failed: {exc}')
                else:
                    self._fault(f'speed controller refused a command: {exc}', emergency=True)
                return

    def _mount(self, leg_index: int) -> None:
        leg = self.plan.legs[leg_index]
        if self.mount_client is None:
            self.get_logger().info(f'leg {leg_index} ({leg.name}): mount the sensor as {leg.mounting}; '
                                   'waiting for the operator to confirm at the runner\'s terminal')
            return
        try:
            self.mount_client.mount(leg)
        except DeviceError as exc:
            self._fault(f'remount: {exc}', emergency=False)
            return
        self.runner.mounted()

    def _fault(self, reason: str, *, emergency: bool) -> None:
        if self.runner.state == RunState.FAULT:
            return
        self.exit_status = 1
        self.get_logger().error(f'stopping the table: {reason}')
        self._execute(self.runner.fault(reason, emergency=emergency))
        self._record_change()

    def _query_quietly(self) -> None:
        try:
            self.status = self.driver.query()  # keeps the controller's watchdog fed while stopped
        except CalibRigError:
            pass

    # ------------------------------------------------------------------ outputs
    def _state_message(self) -> MotorState:
        runner = self.runner
        msg = MotorState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.state = int(runner.state)
        msg.leg_index = runner.leg_index
        msg.leg_name = self.plan.legs[runner.leg_index].name
        msg.plan_time_s = runner.plan_time_s(time.monotonic())
        msg.omega_command_rad_s = float(runner.omega_command_rad_s)
        msg.omega_limit_rad_s = float(self.omega_limit_rad_s)
        msg.fault_reason = runner.fault_reason
        msg.omega_encoder_rad_s = float(self._last_omega_rad_s)
        msg.awaiting_remount = bool(self.operator is not None and runner.awaiting_mount)
        if self.status is not None:
            msg.omega_setpoint_rad_s = float(self.status.omega_setpoint_rad_s)
            msg.omega_reported_rad_s = float(self.status.omega_rad_s)
            msg.current_a = float(self.status.current_a)
            msg.enabled = bool(self.status.enabled)
        return msg

    def _record_change(self) -> None:
        """A state change, stamped now (on the interlock's thread), for the executor to publish in order.

        The stamp, not the publish, tells the reference model from when a leg runs or a remount
        began, so a late publish cannot let a sample through with the wrong mounting.
        """
        self._published_state = (self.runner.state, self.runner.leg_index)
        self._changes.append(self._state_message())

    def _publish_state(self) -> None:
        """Every STATE_PERIOD_S on its thread: the changes the interlock recorded, then the present state."""
        while self._changes:
            self.state_pub.publish(self._changes.popleft())
        with self._lock:
            msg = self._state_message()
        self.state_pub.publish(msg)

    def _diagnose(self):
        runner = self.runner
        with self._lock:   # the tick (the interlock's thread) raises the maximum that this status resets
            view_age_max_ms, self.encoder_view_age_max_ms = self.encoder_view_age_max_ms, 0.0
        values = key_values(port=self.driver.port, connected=self.driver.connected,
                            omega_limit_rad_s=self.omega_limit_rad_s, state=int(runner.state), leg=runner.leg_index,
                            omega_command_rad_s=runner.omega_command_rad_s,
                            encoder_view_age_max_ms=round(view_age_max_ms, 1),
                            encoder_view_age_run_max_ms=round(self.encoder_view_age_run_max_ms, 1)) \
            + stats_key_values(self.driver.stats)
        if runner.state == RunState.FAULT:
            return ERROR, runner.fault_reason, values
        if self.silent_imus:
            return WARN, f'going on without {", ".join(self.silent_imus)} (stale)', values
        return OK, {RunState.IDLE: 'idle', RunState.RUNNING: 'running', RunState.REMOUNT: 'remounting',
                    RunState.DONE: 'plan complete'}.get(runner.state, '?'), values

    def close(self) -> None:
        self._interlock.stop(1.0)
        self._state_loop.stop(1.0)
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
