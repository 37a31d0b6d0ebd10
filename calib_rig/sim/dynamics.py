"""Motor, speed controller and turntable: one rigid axis integrated at a fixed step.

Controller, run once per step dt (1 kHz by default):

    ω_sp ← ω_sp + clip(ω_cmd − ω_sp, ±r dt)                 setpoint ramp, r = commanded ramp rate
    τ_d  = I (ω_sp − ω) / τ_loop + b ω + c sgn ω             first-order speed loop, friction fed forward
    τ    = clip(τ_d, ±G τ_rated)                             current limit at the table (G = belt ratio)

Plant:

    α = (τ − b ω − c sgn ω) / I

so unsaturated the loop is exactly first order, dω/dt = (ω_sp − ω)/τ_loop
(a ramp is tracked with lag r τ_loop and α = r), and saturated
α = (G τ_rated − b ω − c)/I, the torque limit. α is held constant over each
step, so within a step the motion is exact:

    θ(t_k + s) = θ_k + ω_k s + ½ α_k s²,   ω(t_k + s) = ω_k + α_k s.

The α of step k is decided from the state at t_k; a command arriving inside a
step takes effect at the next step (the controller's 1 ms loop latency).

Faults (ESTOP_ACTIVE, OVERCURRENT, WATCHDOG) brake the table at the configured
deceleration (fail-safe) and latch until ENABLE. ENABLE takes the table over
where it is (setpoint = ω, bumpless) with a command of 0, so after a fault the
table comes to rest unless a speed is commanded. Codes and rejections are the
speed-controller protocol's ``MotorErrorCode``.

Injected runaway (``start_runaway``, the simulator's ``FAULT RUNAWAY``): the power
stage stops following the loop and drives the table at a fixed α in the
direction it was turning at injection (+ at rest), up to the motor's no-load
limit (``table_rating_rad_s``), where it holds:

    α = d · clip((ω_max − d ω) / dt, ±α_runaway),   d = sgn ω at injection (+1 at rest)

SET_SPEED, SET_RAMP, STOP and DISABLE are still checked and answered as usual
but change nothing; only a latched fault (ESTOP, or the watchdog, which here
trips whenever the table turns with the host silent, enabled or not) brakes the
table, and the brake wins over the runaway while it is latched. ENABLE clears the
latch as usual, after which the runaway, still injected, drives again. The
reported ω is the true ω; the current is what the runaway torque I α + friction
draws; the loop's overcurrent trip does not act (the loop is not in control).
``end_runaway`` hands the table back to the loop where it is: enabled, the
setpoint and the command become the present ω (the table holds its speed until
told otherwise); disabled, it coasts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from calib_rig.devices.motor_protocol import MotorErrorCode
from calib_rig.sim.config import RigConfig


@dataclass(frozen=True, kw_only=True)
class AxisState:
    """The true motion at one instant."""

    time_s: float
    angle_rad: float  # unwrapped: counts the revolutions
    omega_rad_s: float
    alpha_rad_s2: float


@dataclass(frozen=True, kw_only=True)
class DriveStatus:
    """What the speed controller reports (a motor STATUS reply)."""

    omega_rad_s: float
    omega_setpoint_rad_s: float  # the ramped internal setpoint, not the command
    omega_command_rad_s: float
    current_a: float
    enabled: bool
    fault: MotorErrorCode


def _sign(value: float) -> float:
    return (value > 0) - (value < 0)


class TableDynamics:
    """The drive and the table. ``time_s`` moves in steps of ``step_s``; query any instant with ``state_at``."""

    def __init__(self, config: RigConfig):
        self._motor = config.motor
        self._table = config.table
        self._controller = config.controller
        self.step_s = config.controller.integration_step_s
        self.inertia_kg_m2 = config.table.inertia_kg_m2
        self.torque_limit_n_m = config.motor.table_torque_limit_n_m
        self.table_rating_rad_s = config.motor.table_rating_rad_s
        self._steps = 0  # t_k = k · dt, exact
        self._angle_rad = 0.0
        self._omega_rad_s = 0.0
        self._alpha_rad_s2 = 0.0
        self._setpoint_rad_s = 0.0
        self._command_rad_s = 0.0
        self._ramp_rad_s2 = config.controller.default_ramp_rad_s2
        self._enabled = False
        self._fault = MotorErrorCode.NONE
        self._saturated_s = 0.0
        self._current_a = 0.0
        self._last_command_s = 0.0
        self._runaway_rad_s2: float | None = None  # injected runaway's |α|, None when the drive is sound
        self._runaway_direction = 1.0
        self._plan_step()

    # --- time ----------------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        return self._steps * self.step_s

    def advance_to(self, time_s: float) -> None:
        """Integrate every whole step that ends at or before ``time_s``."""
        # The 1e-9 guards t = n·T_s landing a rounding error below a step boundary.
        target_steps = math.floor(time_s / self.step_s + 1e-9)
        while self._steps < target_steps:
            self._integrate_step()

    def state_at(self, time_s: float) -> AxisState:
        """The exact motion at ``time_s`` inside the current step (after ``advance_to(time_s)``)."""
        offset_s = time_s - self.time_s
        if not -1e-9 <= offset_s <= self.step_s * (1 + 1e-6):
            raise ValueError(f'state_at({time_s}) outside the current step starting {self.time_s}')
        return AxisState(
            time_s=time_s,
            angle_rad=self._angle_rad + self._omega_rad_s * offset_s + 0.5 * self._alpha_rad_s2 * offset_s ** 2,
            omega_rad_s=self._omega_rad_s + self._alpha_rad_s2 * offset_s,
            alpha_rad_s2=self._alpha_rad_s2,
        )

    def status(self) -> DriveStatus:
        return DriveStatus(omega_rad_s=self._omega_rad_s, omega_setpoint_rad_s=self._setpoint_rad_s,
                           omega_command_rad_s=self._command_rad_s, current_a=self._current_a,
                           enabled=self._enabled, fault=self._fault)

    @property
    def ramp_rad_s2(self) -> float:
        return self._ramp_rad_s2

    @property
    def runaway_rad_s2(self) -> float | None:
        """The injected runaway's |α|, or None when the drive follows its loop."""
        return self._runaway_rad_s2

    # --- injected faults (simulation only; see the module docstring) -----------------------------

    def start_runaway(self, alpha_rad_s2: float) -> None:
        """From the next step the drive accelerates the table at ``alpha_rad_s2`` (> 0) and ignores the loop."""
        if not (math.isfinite(alpha_rad_s2) and alpha_rad_s2 > 0):
            raise ValueError(f'runaway alpha must be a finite value > 0 rad/s^2, got {alpha_rad_s2!r}')
        if self._runaway_rad_s2 is None:
            self._runaway_direction = -1.0 if self._omega_rad_s < 0 else 1.0
        self._runaway_rad_s2 = float(alpha_rad_s2)

    def end_runaway(self) -> None:
        """The drive follows its loop again from the next step, taking the table over where it is."""
        if self._runaway_rad_s2 is None:
            return
        self._runaway_rad_s2 = None
        if self._enabled and self._fault is MotorErrorCode.NONE:
            # The runaway still drives this step; the loop takes over at the next one, at that ω.
            self._setpoint_rad_s = self._command_rad_s = self._omega_rad_s + self._alpha_rad_s2 * self.step_s
            self._saturated_s = 0.0

    # --- commands: each returns MotorErrorCode.NONE when accepted, else the NAK code ------------

    def kick(self) -> None:
        """A valid command arrived: restart the watchdog."""
        self._last_command_s = self.time_s

    def enable(self) -> MotorErrorCode:
        self._fault = MotorErrorCode.NONE
        if not self._enabled:
            # Bumpless: the loop takes the table where it is; it comes to rest unless told a speed.
            self._enabled = True
            self._setpoint_rad_s = self._omega_rad_s
            self._command_rad_s = 0.0
            self._saturated_s = 0.0
        return MotorErrorCode.NONE

    def disable(self) -> MotorErrorCode:
        """Drive output off: the table coasts down on friction."""
        if self._runaway_rad_s2 is not None:
            return MotorErrorCode.NONE  # acknowledged; the runaway drive ignores it
        self._enabled = False
        self._command_rad_s = 0.0
        return MotorErrorCode.NONE

    def set_speed(self, omega_rad_s: float) -> MotorErrorCode:
        if self._fault is MotorErrorCode.ESTOP_ACTIVE:
            return MotorErrorCode.ESTOP_ACTIVE
        if self._fault is not MotorErrorCode.NONE:
            return MotorErrorCode.FAULT_LATCHED
        if not self._enabled:
            return MotorErrorCode.NOT_ENABLED
        if not (math.isfinite(omega_rad_s) and abs(omega_rad_s) <= self.table_rating_rad_s):
            return MotorErrorCode.SPEED_OUT_OF_RANGE
        if self._runaway_rad_s2 is None:
            self._command_rad_s = float(omega_rad_s)
        return MotorErrorCode.NONE

    def set_ramp(self, ramp_rad_s2: float) -> MotorErrorCode:
        if not (math.isfinite(ramp_rad_s2) and 0 < ramp_rad_s2 <= self._controller.max_ramp_rad_s2):
            return MotorErrorCode.RAMP_OUT_OF_RANGE
        if self._runaway_rad_s2 is None:
            self._ramp_rad_s2 = float(ramp_rad_s2)
        return MotorErrorCode.NONE

    def stop(self) -> MotorErrorCode:
        """Controlled stop: ramp to rest at the ramp rate, drive stays enabled."""
        if self._runaway_rad_s2 is None:
            self._command_rad_s = 0.0
        return MotorErrorCode.NONE

    def estop(self) -> MotorErrorCode:
        self._trip(MotorErrorCode.ESTOP_ACTIVE)
        return MotorErrorCode.NONE

    # --- the step ----------------------------------------------------------------------------------

    def _trip(self, fault: MotorErrorCode) -> None:
        if self._fault is MotorErrorCode.NONE:
            self._fault = fault
        self._enabled = False
        self._command_rad_s = self._setpoint_rad_s = 0.0

    def _friction_n_m(self, omega_rad_s: float) -> float:
        return (self._table.viscous_friction_n_m_s_per_rad * omega_rad_s
                + self._table.coulomb_friction_n_m * _sign(omega_rad_s))

    def _plan_step(self) -> None:
        """Decide α_k (and the current) from the state at t_k."""
        dt, omega = self.step_s, self._omega_rad_s
        if self._fault is not MotorErrorCode.NONE:
            # Brake: constant deceleration, landing exactly at rest.
            self._current_a = 0.0
            self._alpha_rad_s2 = -_sign(omega) * min(self._controller.estop_decel_rad_s2, abs(omega) / dt)
            return
        if self._runaway_rad_s2 is not None:
            self._plan_runaway_step(self._runaway_rad_s2)
            return
        torque_n_m = 0.0
        if (self._enabled and (omega != 0.0 or self._command_rad_s != 0.0)
                and self.time_s - self._last_command_s > self._controller.watchdog_timeout_s):
            self._trip(MotorErrorCode.WATCHDOG)  # the host went silent while the table turns
            self._plan_step()
            return
        if self._enabled:
            ramp_step = self._ramp_rad_s2 * dt
            self._setpoint_rad_s += min(max(self._command_rad_s - self._setpoint_rad_s, -ramp_step), ramp_step)
            demand_n_m = (self.inertia_kg_m2 * (self._setpoint_rad_s - omega)
                          / self._controller.speed_loop_time_constant_s + self._friction_n_m(omega))
            torque_n_m = min(max(demand_n_m, -self.torque_limit_n_m), self.torque_limit_n_m)
            if abs(demand_n_m) > self.torque_limit_n_m:
                self._saturated_s += dt
                if self._saturated_s > self._controller.overcurrent_time_s:
                    self._trip(MotorErrorCode.OVERCURRENT)
                    self._plan_step()
                    return
            else:
                self._saturated_s = 0.0
        # i = i_full_load · τ_motor / τ_rated with τ_motor = τ / G (an ideal belt).
        self._current_a = self._motor.full_load_current_a * abs(torque_n_m) / self.torque_limit_n_m
        coulomb_n_m = self._table.coulomb_friction_n_m
        if omega == 0.0 and abs(torque_n_m) <= coulomb_n_m:
            self._alpha_rad_s2 = 0.0  # static friction holds the table
            return
        # At rest the breakaway friction opposes the torque; moving, it opposes ω.
        friction_n_m = (self._table.viscous_friction_n_m_s_per_rad * omega
                        + coulomb_n_m * _sign(omega if omega else torque_n_m))
        alpha = (torque_n_m - friction_n_m) / self.inertia_kg_m2
        if omega != 0.0 and abs(torque_n_m) <= coulomb_n_m and _sign(omega + alpha * dt) != _sign(omega):
            alpha = -omega / dt  # friction stops the table inside this step; it does not reverse it
        self._alpha_rad_s2 = alpha

    def _plan_runaway_step(self, runaway_rad_s2: float) -> None:
        dt, omega, direction = self.step_s, self._omega_rad_s, self._runaway_direction
        if omega != 0.0 and self.time_s - self._last_command_s > self._controller.watchdog_timeout_s:
            self._trip(MotorErrorCode.WATCHDOG)  # the table turns and the host is silent: brake
            self._plan_step()
            return
        # Towards ±ω_max at |α| ≤ α_runaway, landing on the limit exactly and holding it there.
        alpha = direction * min(max((self.table_rating_rad_s - direction * omega) / dt, -runaway_rad_s2),
                                runaway_rad_s2)
        friction_n_m = (self._table.viscous_friction_n_m_s_per_rad * omega
                        + self._table.coulomb_friction_n_m * _sign(omega if omega else direction))
        torque_n_m = self.inertia_kg_m2 * alpha + friction_n_m
        self._current_a = self._motor.full_load_current_a * abs(torque_n_m) / self.torque_limit_n_m
        self._saturated_s = 0.0
        self._alpha_rad_s2 = alpha

    def _integrate_step(self) -> None:
        dt, alpha = self.step_s, self._alpha_rad_s2
        self._angle_rad += self._omega_rad_s * dt + 0.5 * alpha * dt * dt
        self._omega_rad_s += alpha * dt
        if abs(self._omega_rad_s) < 1e-12:
            self._omega_rad_s = 0.0  # a stop computed as −ω/dt lands on exact zero
        self._steps += 1
        self._plan_step()
