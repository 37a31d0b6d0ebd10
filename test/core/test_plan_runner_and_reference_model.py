"""The motor command node's plan execution and the reference model's rules, as pure core classes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from calib_rig.core.plan import load_plan
from calib_rig.core.plan_runner import TICK_S, Mount, PlanRunner, RampTo, RunState, SetSpeed, Stop
from calib_rig.core.reference import ReferenceModel

REPO = Path(__file__).resolve().parents[2]
SHORT = load_plan(REPO / 'config' / 'plans' / 'short.yaml')


class _Table:
    """A table that follows commands: ramps at the commanded α, a hold at its speed, STOP ramps at 1 rad/s²."""

    def __init__(self) -> None:
        self.omega_rad_s, self.target_rad_s, self.alpha_rad_s2 = 0.0, 0.0, 1.0

    def apply(self, command) -> None:
        if isinstance(command, SetSpeed):
            self.target_rad_s = command.omega_rad_s
        elif isinstance(command, RampTo):
            self.alpha_rad_s2, self.target_rad_s = command.alpha_rad_s2, command.omega_rad_s
        elif isinstance(command, Stop):
            self.target_rad_s = 0.0

    def step(self, dt_s: float) -> None:
        delta = self.target_rad_s - self.omega_rad_s
        self.omega_rad_s += math.copysign(min(abs(delta), self.alpha_rad_s2 * dt_s), delta)


def _run(runner: PlanRunner, *, mount_delay_ticks: int = 0, until_s: float = 120.0):
    table, log, waited = _Table(), [], 0
    for k in range(int(until_s / TICK_S)):
        now_s = k * TICK_S
        if runner.awaiting_mount and runner.remount_phase is not None:
            waited += 1
            if waited > mount_delay_ticks:
                runner.mounted()
                waited = 0
        for command in runner.tick(now_s, controller_omega_rad_s=table.omega_rad_s,
                                   encoder_omega_rad_s=table.omega_rad_s, stale_stream=''):
            table.apply(command)
            log.append((round(now_s, 6), command, runner.state))
        table.step(TICK_S)
        if runner.finished:
            break
    return log


def test_plan_runner_runs_each_leg_after_a_remount_and_ends_done():
    runner = PlanRunner(SHORT, remount_settle_s=0.5, start_delay_s=2.0, startup_timeout_s=15.0)
    log = _run(runner, mount_delay_ticks=5)
    assert runner.state == RunState.DONE and runner.fault_reason == ''
    mounts = [(t, c.leg_index) for t, c, _ in log if isinstance(c, Mount)]
    assert [leg for _, leg in mounts] == [0, 1]
    assert mounts[0][0] == pytest.approx(2.02)     # STOP at the start delay, the mount a tick later (at rest)
    # The first leg's commands: its profile, segment by segment, at the first tick of each.
    first_leg = [c for t, c, state in log if state == RunState.RUNNING and mounts[0][0] < t < mounts[1][0]]
    kinds = [type(c).__name__ for c in first_leg]
    assert kinds[:3] == ['SetSpeed', 'RampTo', 'RampTo']
    assert first_leg[1] == RampTo(SHORT.legs[0].profile[1].alpha_rad_s2, SHORT.legs[0].profile[1].ramp_to_rad_s)
    assert isinstance(log[-1][1], Stop) and log[-1][2] == RunState.DONE


def test_plan_runner_waits_for_the_operator_as_long_as_it_takes():
    runner = PlanRunner(SHORT, remount_settle_s=0.5, start_delay_s=0.0, startup_timeout_s=15.0)
    table = _Table()
    for k in range(500):   # 10 s: no confirmation, the table never moves
        for command in runner.tick(k * TICK_S, controller_omega_rad_s=0.0, encoder_omega_rad_s=0.0,
                                   stale_stream=''):
            table.apply(command)
    assert runner.awaiting_mount and runner.state == RunState.REMOUNT and table.target_rad_s == 0.0
    assert runner.confirm_remount() and not runner.confirm_remount()   # a second word is not awaited


def test_plan_runner_faults_when_the_streams_are_never_heard_and_stays_faulted():
    runner = PlanRunner(SHORT, remount_settle_s=0.5, start_delay_s=1.0, startup_timeout_s=2.0)
    commands = []
    for k in range(200):
        commands += runner.tick(k * TICK_S, controller_omega_rad_s=0.0, encoder_omega_rad_s=0.0,
                                stale_stream='IMU never heard')
    assert runner.state == RunState.FAULT and runner.fault_reason.startswith('IMU never heard at the start')
    assert commands == [Stop()]
    assert runner.tick(10.0, controller_omega_rad_s=0.0, encoder_omega_rad_s=0.0, stale_stream='') == []
    assert runner.fault('later', emergency=True) == [Stop(emergency=True)] and runner.fault_reason.startswith('IMU')


def _streams(seed: int):
    """A ramp-and-hold table angle at 500 Hz, IMU stamps at 200 Hz, motor states: remount, run, done."""
    t_enc = np.arange(0, 6.0, 0.002)
    omega = np.clip(t_enc - 1.0, 0.0, 3.0)                       # ramp from 1 s at 1 rad/s² to 3 rad/s
    angle = np.cumsum(omega) * 0.002
    t_imu = np.arange(0, 6.0, 0.005) + 0.0013
    motor = ([(0, int(RunState.REMOUNT), 0), (int(0.5e9), int(RunState.RUNNING), 0)]
             + [(int(t * 1e9), int(RunState.RUNNING), 0) for t in np.arange(0.52, 5.49, 0.02)]
             + [(int(5.5e9), int(RunState.DONE), 0), (int(5.9e9), int(RunState.DONE), 0)])
    events = ([(int(t * 1e9), 'enc', (int(t * 1e9), a)) for t, a in zip(t_enc, angle)]
              + [(int(t * 1e9), 'imu', int(t * 1e9)) for t in t_imu]
              + [(stamp, 'motor', (stamp, state, leg)) for stamp, state, leg in motor])
    rng = np.random.default_rng(seed)
    # Arrival = stamp + a latency of its own per message (up to 50 ms), as over DDS, each stream
    # in its publisher's order (DDS keeps a writer's order).
    arrival, last = [], {}
    for stamp, kind, _ in events:
        last[kind] = max(last.get(kind, 0), stamp + int(rng.uniform(0, 50e6)))
        arrival.append(last[kind])
    return [events[i] for i in np.argsort(arrival, kind='stable')]


def _feed(events):
    model = ReferenceModel(SHORT, half_window_s=0.02, encoder_sample_period_s=0.002, pending_timeout_s=1.0)
    out = []
    for _, kind, value in events:
        if kind == 'enc':
            out += model.add_encoder(stamp_ns=value[0], angle_rad=value[1])
        elif kind == 'imu':
            out += model.add_imu(stamp_ns=value, token=value)
        else:
            out += model.add_motor_state(stamp_ns=value[0], state=value[1], leg_index=value[2])
    return model, out


def test_reference_model_gives_the_same_references_whatever_the_arrival_order():
    model_a, a = _feed(_streams(seed=1))
    model_b, b = _feed(_streams(seed=2))
    assert [r.stamp_ns for r in a] == [r.stamp_ns for r in b] == sorted(r.stamp_ns for r in a)
    assert all(np.array_equal(x.accel_mps2, y.accel_mps2) for x, y in zip(a, b))
    # Only samples stamped while RUNNING (0.5–5.5 s) get a reference; every one of them does.
    stamps_s = np.array([r.stamp_ns for r in a]) * 1e-9
    assert stamps_s.min() >= 0.5 and stamps_s.max() < 5.5 and len(a) == 1000
    assert model_a.skipped == model_b.skipped and model_a.skipped['encoder_gap'] == 0
    # In the hold at 3 rad/s: centripetal ω² r through the mounting, |a|² = (ω² r)² + g².
    hold = [r for r in a if 4.5 < r.stamp_ns * 1e-9 < 5.4]
    assert np.linalg.norm(hold[0].accel_mps2) == pytest.approx(math.hypot(9.0 * SHORT.radius_m, 9.80665), rel=1e-3)


def test_reference_model_holds_a_sample_until_a_motor_state_at_or_after_it_arrives():
    model = ReferenceModel(SHORT, half_window_s=0.02, encoder_sample_period_s=0.002, pending_timeout_s=1.0)
    model.add_motor_state(stamp_ns=0, state=int(RunState.RUNNING), leg_index=0)
    for k in range(100):
        model.add_encoder(stamp_ns=k * 2_000_000, angle_rad=0.0)
    assert model.add_imu(stamp_ns=100_000_000, token='x') == [] and model.pending == 1
    out = model.add_motor_state(stamp_ns=100_000_000, state=int(RunState.RUNNING), leg_index=0)
    assert [r.token for r in out] == ['x'] and model.pending == 0


def _feed_in_batches(events, size: int):
    """As the node feeds it: runs of one stream's messages at once (PolledInputs), motor states alone."""
    model = ReferenceModel(SHORT, half_window_s=0.02, encoder_sample_period_s=0.002, pending_timeout_s=1.0)
    out, run, kind_of_run = [], [], None

    def flush():
        nonlocal run
        if kind_of_run == 'enc':
            out.extend(model.add_encoder_batch(run))
        elif kind_of_run == 'imu':
            out.extend(model.add_imu_batch(run))
        run = []
    for _, kind, value in events:
        if kind != kind_of_run or len(run) == size:
            flush()
            kind_of_run = kind
        if kind == 'motor':
            out += model.add_motor_state(stamp_ns=value[0], state=value[1], leg_index=value[2])
        else:
            run.append(value if kind == 'enc' else (value, value))
    flush()
    return model, out


@pytest.mark.parametrize('size', [1, 7, 500])
def test_batches_give_the_references_one_by_one_gives(size):
    events = _streams(seed=3)
    model_a, a = _feed(events)
    model_b, b = _feed_in_batches(events, size)
    assert [r.stamp_ns for r in a] == [r.stamp_ns for r in b] and len(a) == 1000
    assert [r.token for r in b] == [r.stamp_ns for r in b] and [r.leg_index for r in a] == [r.leg_index for r in b]
    # Bit for bit: the live node (batches) and the offline pipeline (one by one) make the same references.
    assert all(np.array_equal(x.accel_mps2, y.accel_mps2) and np.array_equal(x.rate_rad_s, y.rate_rad_s)
               for x, y in zip(a, b))
    assert model_a.skipped == model_b.skipped and model_a.published == model_b.published


def _feed_in_polls(events, per_poll: int):
    """As the node feeds it since its inputs only add (drain=False): each poll's motor states, encoder and IMU
    batches in that order, then one drain_batch."""
    model = ReferenceModel(SHORT, half_window_s=0.02, encoder_sample_period_s=0.002, pending_timeout_s=1.0)
    out = []
    for start in range(0, len(events), per_poll):
        poll = events[start:start + per_poll]
        for _, kind, value in poll:
            if kind == 'motor':
                assert model.add_motor_state(stamp_ns=value[0], state=value[1], leg_index=value[2], drain=False) == []
        encoder = [value for _, kind, value in poll if kind == 'enc']
        imu = [(value, value) for _, kind, value in poll if kind == 'imu']
        out += model.add_encoder_batch(encoder, drain=False)   # drains only between chunks of a large batch
        assert model.add_imu_batch(imu, drain=False) == []
        out += model.drain_batch()
    return model, out


@pytest.mark.parametrize('per_poll', [1, 9, 40, 1500])
def test_one_drain_per_poll_gives_the_references_one_by_one_gives(per_poll):
    events = _streams(seed=4)
    model_a, a = _feed(events)
    model_b, b = _feed_in_polls(events, per_poll)
    assert [r.stamp_ns for r in a] == [r.stamp_ns for r in b] and len(a) == 1000
    assert all(np.array_equal(x.accel_mps2, y.accel_mps2) and np.array_equal(x.rate_rad_s, y.rate_rad_s)
               for x, y in zip(a, b))
    assert model_a.skipped == model_b.skipped and model_a.published == model_b.published
