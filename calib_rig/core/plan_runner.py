"""Running a test plan on the table: the state machine of the motor command node, without ROS.

The motor command node calls ``tick`` every 20 ms with what it knows (the
controller's reported speed, the encoder's speed, whether both streams are
alive) and sends the commands it gets back; the offline pipeline
(calib_rig.sim.offline) calls the same ``tick`` on the simulated rig's clock,
so the benchmark runs exactly the plan execution the cell runs.

Per leg: stop and wait for rest (both speed channels below ``at_rest_rad_s``),
remount (a ``Mount`` command: the simulator's control port, or on hardware the
operator, who confirms with ``confirm_remount``), settle ``remount_settle_s``,
then each segment of the profile at the first tick at or after its start: a
hold is SET_SPEED, a ramp SET_RAMP then SET_SPEED. After the profile: STOP and
wait for rest, then the next leg or DONE. A fault (``fault``) is final.

States carry the values of calib_rig_msgs/MotorState (a test keeps them equal).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from calib_rig.core.plan import Hold, Plan, segment_timing

AT_REST_RAD_S = 0.02    # |ω| below this on both channels: the table is at rest
TICK_S = 0.02           # the motor command node's loop period


class RunState(enum.IntEnum):
    IDLE = 0
    RUNNING = 1
    REMOUNT = 2
    DONE = 3
    FAULT = 4


class RemountPhase(enum.Enum):
    STOPPING = 'stopping'     # STOP sent, waiting for rest
    MOUNTING = 'mounting'     # Mount sent, waiting for it to be done (simulator) or confirmed (operator)
    SETTLING = 'settling'     # mounted, waiting remount_settle_s


@dataclass(frozen=True)
class SetSpeed:
    omega_rad_s: float


@dataclass(frozen=True)
class RampTo:
    alpha_rad_s2: float
    omega_rad_s: float


@dataclass(frozen=True)
class Stop:
    emergency: bool = False


@dataclass(frozen=True)
class Mount:
    """Mount the sensor for ``leg_index``; then ``mounted()`` (or ``confirm_remount()`` by the operator)."""

    leg_index: int


Command = SetSpeed | RampTo | Stop | Mount


class PlanRunner:
    """The plan as commands for the speed controller and the remount, one tick at a time."""

    def __init__(self, plan: Plan, *, remount_settle_s: float, start_delay_s: float, startup_timeout_s: float,
                 at_rest_rad_s: float = AT_REST_RAD_S):
        self.plan = plan
        self.remount_settle_s = remount_settle_s
        self.start_delay_s = start_delay_s
        self.startup_timeout_s = startup_timeout_s
        self.at_rest_rad_s = at_rest_rad_s
        self.state = RunState.IDLE
        self.leg_index = 0
        self.segment_index = -1
        self.remount_phase: RemountPhase | None = None
        self.fault_reason = ''
        self.omega_command_rad_s = 0.0
        self.plan_t0_s: float | None = None
        self.start_s: float | None = None
        self._leg_t0_s = 0.0
        self._settle_until_s = 0.0
        self._mounted = False
        self._durations = [segment_timing(leg.profile)[0] for leg in plan.legs]

    @property
    def finished(self) -> bool:
        return self.state in (RunState.DONE, RunState.FAULT)

    @property
    def awaiting_mount(self) -> bool:
        return self.state == RunState.REMOUNT and self.remount_phase == RemountPhase.MOUNTING and not self._mounted

    def plan_time_s(self, now_s: float) -> float:
        return 0.0 if self.plan_t0_s is None else now_s - self.plan_t0_s

    # ------------------------------------------------------------------ events from outside
    def mounted(self) -> bool:
        """The mount for the current leg is done; False if none was awaited."""
        if not self.awaiting_mount:
            return False
        self._mounted = True
        return True

    confirm_remount = mounted   # the operator's word, on hardware

    def fault(self, reason: str, *, emergency: bool) -> list[Command]:
        """Stop for good; the first reason is kept. The stop command is returned even when already faulted."""
        if self.state != RunState.FAULT:
            self.state = RunState.FAULT
            self.fault_reason = reason
        self.omega_command_rad_s = 0.0
        return [Stop(emergency=emergency)]

    def next_event_s(self, now_s: float) -> float:
        """The earliest time after ``now_s`` at which a tick could act with unchanged inputs.

        Waiting for rest, for the streams or for a mount: the next tick. Inside a segment or a
        settle: its end. The offline pipeline jumps there instead of ticking through a hold.
        """
        if self.finished:
            return float('inf')
        if self.state == RunState.IDLE and self.start_s is not None and now_s - self.start_s < self.start_delay_s:
            return self.start_s + self.start_delay_s
        if self.state == RunState.REMOUNT and self.remount_phase == RemountPhase.SETTLING:
            return max(self._settle_until_s, now_s + TICK_S)
        if self.state == RunState.RUNNING and 0 <= self.segment_index < len(self._durations[self.leg_index]):
            end_s = self._leg_t0_s + sum(self._durations[self.leg_index][:self.segment_index + 1])
            return max(end_s, now_s + TICK_S)
        return now_s + TICK_S

    # ------------------------------------------------------------------ the loop
    def tick(self, now_s: float, *, controller_omega_rad_s: float, encoder_omega_rad_s: float,
             stale_stream: str) -> list[Command]:
        """The commands due at ``now_s``. ``stale_stream``: why encoder or IMU is not fresh, '' if both are."""
        if self.start_s is None:
            self.start_s = now_s
        if self.finished:
            return []
        at_rest = abs(controller_omega_rad_s) < self.at_rest_rad_s and abs(encoder_omega_rad_s) < self.at_rest_rad_s
        if self.state == RunState.IDLE:
            # Start once both streams are live; discovery of a node started last can take a few
            # seconds on a loaded machine, so silence becomes a fault only after startup_timeout_s.
            if now_s - self.start_s < self.start_delay_s:
                return []
            if not stale_stream:
                self.plan_t0_s = now_s
                return self._begin_remount(0)
            if now_s - self.start_s >= self.start_delay_s + self.startup_timeout_s:
                return self.fault(f'{stale_stream} at the start (startup_timeout_s {self.startup_timeout_s:g} s)',
                                  emergency=False)
            return []
        if self.state == RunState.REMOUNT:
            return self._advance_remount(now_s, at_rest=at_rest)
        return self._advance_leg(now_s, controller_omega_rad_s=controller_omega_rad_s)

    def _begin_remount(self, leg_index: int) -> list[Command]:
        self.leg_index = leg_index
        self.state = RunState.REMOUNT
        self.remount_phase = RemountPhase.STOPPING
        self._mounted = False
        self.omega_command_rad_s = 0.0
        return [Stop()]

    def _advance_remount(self, now_s: float, *, at_rest: bool) -> list[Command]:
        commands: list[Command] = []
        if self.remount_phase == RemountPhase.STOPPING and at_rest:
            self.remount_phase = RemountPhase.MOUNTING
            commands.append(Mount(self.leg_index))
            return commands    # the mount happens between ticks (simulator) or takes the operator's time
        if self.remount_phase == RemountPhase.MOUNTING and self._mounted:
            self.remount_phase = RemountPhase.SETTLING
            self._settle_until_s = now_s + self.remount_settle_s
        if self.remount_phase == RemountPhase.SETTLING and now_s >= self._settle_until_s:
            self.state = RunState.RUNNING
            self.remount_phase = None
            self._leg_t0_s = now_s
            self.segment_index = -1
            return self._advance_leg(now_s, controller_omega_rad_s=0.0)
        return commands

    def _advance_leg(self, now_s: float, *, controller_omega_rad_s: float) -> list[Command]:
        leg = self.plan.legs[self.leg_index]
        durations = self._durations[self.leg_index]
        t_leg = now_s - self._leg_t0_s
        elapsed, index = 0.0, len(durations)
        for k, duration in enumerate(durations):
            if t_leg < elapsed + duration:
                index = k
                break
            elapsed += duration
        if index < len(durations):
            if index == self.segment_index:
                return []
            self.segment_index = index
            segment = leg.profile[index]
            if isinstance(segment, Hold):
                self.omega_command_rad_s = segment.omega_rad_s
                return [SetSpeed(segment.omega_rad_s)]
            self.omega_command_rad_s = segment.ramp_to_rad_s
            return [RampTo(segment.alpha_rad_s2, segment.ramp_to_rad_s)]
        # Profile done: STOP, wait for rest, then the next leg or the end.
        if abs(controller_omega_rad_s) >= self.at_rest_rad_s:
            # A profile ends with a ramp to 0; only one that did not (or a table still coasting
            # on a non-zero command) gets an explicit STOP.
            if self.omega_command_rad_s != 0.0:
                self.omega_command_rad_s = 0.0
                return [Stop()]
            return []
        if self.leg_index + 1 < len(self.plan.legs):
            return self._begin_remount(self.leg_index + 1)
        self.state = RunState.DONE
        self.omega_command_rad_s = 0.0
        return [Stop()]
