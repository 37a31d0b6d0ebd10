"""Motor, controller and table against hand-worked values.

Defaults: I = ½ (2700 π 0.45² 0.04) 0.45² + 0.5 · 0.45² = 6.9565 + 0.10125 = 7.0578 kg·m²,
G τ = 5 · 2.03373 = 10.1686 N·m, b = 0.01 N·m·s/rad, c = 0.05 N·m, τ_loop = 0.2 s.
"""

import dataclasses
import math

import pytest

from calib_rig.devices.motor_protocol import MotorErrorCode
from calib_rig.sim.config import RigConfig
from calib_rig.sim.dynamics import TableDynamics

I_KG_M2 = 7.0578
TORQUE_N_M = 10.1686
B, C, TAU_S = 0.01, 0.05, 0.2


def quiet_config(**controller) -> RigConfig:
    """Defaults with the watchdog out of the way: these tests call the dynamics directly."""
    config = RigConfig()
    return dataclasses.replace(config, controller=dataclasses.replace(
        config.controller, **{'watchdog_timeout_s': 1e9, **controller}))


def spun_up(config: RigConfig, *, ramp_rad_s2: float, omega_rad_s: float) -> TableDynamics:
    dynamics = TableDynamics(config)
    assert dynamics.enable() is MotorErrorCode.NONE
    assert dynamics.set_ramp(ramp_rad_s2) is MotorErrorCode.NONE
    assert dynamics.set_speed(omega_rad_s) is MotorErrorCode.NONE
    return dynamics


def first_time_reaching(dynamics: TableDynamics, omega_rad_s: float, *, limit_s: float) -> float:
    while dynamics.state_at(dynamics.time_s).omega_rad_s < omega_rad_s:
        assert dynamics.time_s < limit_s, 'never reached'
        dynamics.advance_to(dynamics.time_s + dynamics.step_s)
    return dynamics.time_s


def test_derived_defaults_match_the_hand_values():
    config = RigConfig()
    assert config.table.inertia_kg_m2 == pytest.approx(I_KG_M2, abs=1e-4)
    assert config.motor.table_torque_limit_n_m == pytest.approx(TORQUE_N_M, abs=1e-4)
    assert config.max_alpha_rad_s2 == pytest.approx((TORQUE_N_M - C) / I_KG_M2, rel=1e-4)  # 1.4337
    assert config.motor.table_rating_rad_s == pytest.approx(1750 * 2 * math.pi / 60 / 5)  # 36.65 rad/s


def test_ramp_limited_spin_up_time():
    # Setpoint reaches 15 rad/s at 15 s; the first-order loop lags a ramp by r τ = 0.2 rad/s and
    # then closes the gap as 0.2 e^{−(t−15)/τ}: |ω − 15| < 0.01 at t = 15 + 0.2 ln(20) = 15.599 s.
    dynamics = spun_up(quiet_config(), ramp_rad_s2=1.0, omega_rad_s=15.0)
    dynamics.advance_to(15.0)
    assert dynamics.state_at(15.0).omega_rad_s == pytest.approx(15.0 - 0.2, abs=2e-3)
    assert first_time_reaching(dynamics, 15.0 - 0.01, limit_s=20) == pytest.approx(15.599, abs=0.01)


def test_alpha_during_a_ramp_equals_the_ramp_rate_and_the_speed_settles():
    dynamics = spun_up(quiet_config(), ramp_rad_s2=1.0, omega_rad_s=15.0)
    for t in (5.0, 8.0, 12.0):  # the start transient is r e^{−t/τ}: < 1e-10 after 25 τ
        dynamics.advance_to(t)
        assert dynamics.state_at(t).alpha_rad_s2 == pytest.approx(1.0, abs=1e-9)
    dynamics.advance_to(25.0)
    state, status = dynamics.state_at(25.0), dynamics.status()
    assert state.omega_rad_s == pytest.approx(15.0, abs=1e-6)
    assert state.alpha_rad_s2 == pytest.approx(0.0, abs=1e-6)
    # Steady state: the drive supplies the friction, b ω + c = 0.2 N·m → 39 A · 0.2 / 10.1686.
    assert status.current_a == pytest.approx(39.0 * (B * 15 + C) / TORQUE_N_M, rel=1e-4)


def test_torque_limit_caps_alpha():
    # Ramp 5 rad/s² asks for more than the drive has: α = (G τ − b ω − c) / I instead.
    dynamics = spun_up(quiet_config(overcurrent_time_s=60.0), ramp_rad_s2=5.0, omega_rad_s=15.0)
    for t in (1.0, 4.0, 8.0):
        dynamics.advance_to(t)
        state = dynamics.state_at(t)
        assert state.alpha_rad_s2 == pytest.approx((TORQUE_N_M - B * state.omega_rad_s - C) / I_KG_M2, rel=1e-4)
        assert dynamics.status().current_a == pytest.approx(39.0)
    # Until the loop saturates it is first order on a 5 rad/s² ramp, α = r (1 − e^{−t/τ}), which
    # reaches α0 = (G τ − c)/I at t_s = −τ ln(1 − α0/r) = 0.068 s with ω_s = r t_s − τ α0 = 0.051 rad/s.
    # Saturated, I dω/dt = A − b ω (A = G τ − c) gives t = t_s + (I/b) ln((A − b ω_s)/(A − b ω)):
    # 0 → 14 rad/s in 9.866 s (9.834 s at full torque from rest plus 0.032 s for the soft start).
    dynamics = spun_up(quiet_config(overcurrent_time_s=60.0), ramp_rad_s2=5.0, omega_rad_s=15.0)
    a_n_m, r = TORQUE_N_M - C, 5.0
    alpha0 = a_n_m / I_KG_M2
    t_s = -TAU_S * math.log(1 - alpha0 / r)
    omega_s = r * t_s - TAU_S * alpha0
    expected_s = t_s + (I_KG_M2 / B) * math.log((a_n_m - B * omega_s) / (a_n_m - B * 14.0))
    assert expected_s == pytest.approx(9.866, abs=1e-3)
    assert first_time_reaching(dynamics, 14.0, limit_s=20) == pytest.approx(expected_s, abs=0.003)


def test_overcurrent_trips_brakes_and_latches_until_enable():
    # Demand exceeds the limit once the setpoint leads by α_max τ ≈ 0.29 rad/s (t ≈ 0.08 s);
    # 5 s later the drive trips and brakes at 5 rad/s².
    dynamics = spun_up(quiet_config(), ramp_rad_s2=5.0, omega_rad_s=15.0)
    dynamics.advance_to(5.0)
    assert dynamics.status().fault is MotorErrorCode.NONE
    dynamics.advance_to(5.2)
    assert dynamics.status().fault is MotorErrorCode.OVERCURRENT
    assert dynamics.state_at(5.2).alpha_rad_s2 == pytest.approx(-5.0)
    assert dynamics.set_speed(1.0) is MotorErrorCode.FAULT_LATCHED
    dynamics.advance_to(8.0)  # ω ≈ 7.2 rad/s at the trip, at rest 1.5 s later
    assert dynamics.state_at(8.0).omega_rad_s == 0.0
    assert dynamics.enable() is MotorErrorCode.NONE
    assert dynamics.status().fault is MotorErrorCode.NONE
    assert dynamics.set_speed(1.0) is MotorErrorCode.NONE


def test_estop_brakes_at_the_configured_deceleration_and_latches():
    dynamics = spun_up(quiet_config(), ramp_rad_s2=1.0, omega_rad_s=10.0)
    dynamics.advance_to(12.0)
    omega0 = dynamics.state_at(12.0).omega_rad_s
    assert dynamics.estop() is MotorErrorCode.NONE
    dynamics.advance_to(12.5)
    assert dynamics.state_at(12.5).omega_rad_s == pytest.approx(omega0 - 5.0 * 0.5, abs=5.0 * 0.0011)
    assert dynamics.set_speed(3.0) is MotorErrorCode.ESTOP_ACTIVE
    dynamics.advance_to(12.0 + omega0 / 5.0 + 0.01)
    assert dynamics.state_at(dynamics.time_s).omega_rad_s == 0.0
    assert dynamics.status().fault is MotorErrorCode.ESTOP_ACTIVE
    assert dynamics.enable() is MotorErrorCode.NONE
    assert dynamics.status().enabled and dynamics.status().omega_command_rad_s == 0.0


def test_watchdog_trips_when_the_host_is_silent_while_turning():
    dynamics = spun_up(RigConfig(), ramp_rad_s2=1.0, omega_rad_s=5.0)
    dynamics.kick()
    dynamics.advance_to(0.9)
    dynamics.kick()
    dynamics.advance_to(1.8)
    assert dynamics.status().fault is MotorErrorCode.NONE
    dynamics.advance_to(2.0)
    assert dynamics.status().fault is MotorErrorCode.WATCHDOG


def test_disable_coasts_on_friction_and_stops_without_reversing():
    dynamics = spun_up(quiet_config(), ramp_rad_s2=1.0, omega_rad_s=0.5)
    dynamics.advance_to(3.0)
    omega0 = dynamics.state_at(3.0).omega_rad_s
    dynamics.disable()
    dynamics.advance_to(3.0 + 0.002)
    # Coasting: α = −(b ω + c) / I.
    assert dynamics.state_at(3.002).alpha_rad_s2 == pytest.approx(-(B * omega0 + C) / I_KG_M2, rel=1e-3)
    dynamics.advance_to(200.0)
    assert dynamics.state_at(200.0).omega_rad_s == 0.0
    assert dynamics.state_at(200.0).alpha_rad_s2 == 0.0


def test_commands_out_of_range_are_refused():
    dynamics = TableDynamics(RigConfig())
    assert dynamics.set_speed(1.0) is MotorErrorCode.NOT_ENABLED
    dynamics.enable()
    assert dynamics.set_speed(37.0) is MotorErrorCode.SPEED_OUT_OF_RANGE  # rating 36.65 rad/s
    assert dynamics.set_speed(float('nan')) is MotorErrorCode.SPEED_OUT_OF_RANGE
    assert dynamics.set_ramp(0.0) is MotorErrorCode.RAMP_OUT_OF_RANGE
    assert dynamics.set_ramp(5.1) is MotorErrorCode.RAMP_OUT_OF_RANGE
    assert dynamics.set_speed(-36.0) is MotorErrorCode.NONE


def test_motion_is_continuous_across_steps():
    dynamics = spun_up(quiet_config(), ramp_rad_s2=1.0, omega_rad_s=5.0)
    dynamics.advance_to(0.5)
    t_k = dynamics.time_s
    end_of_step = dynamics.state_at(t_k + dynamics.step_s)
    dynamics.advance_to(t_k + dynamics.step_s)
    start_of_next = dynamics.state_at(dynamics.time_s)
    assert start_of_next.angle_rad == pytest.approx(end_of_step.angle_rad, abs=1e-12)
    assert start_of_next.omega_rad_s == pytest.approx(end_of_step.omega_rad_s, abs=1e-12)
