"""A whole calibration run offline: the simulated rig in fast mode, then the cell's own data path.

No processes, ports or rclpy; the same code the nodes run, in one call:

1. the plan's execution is core.plan_runner.PlanRunner, the motor command node's
   state machine: ticked every 20 ms (or straight to its next event, which is
   the same) on the rig's clock with the controller's reported speed; its
   commands go to the simulated controller (ENABLE once; SET_SPEED, SET_RAMP,
   STOP) and its Mount to ``SimulatedRig.mount``, as the simulator's control
   port does live; its state changes are the run's motor states;
2. ``SimulatedRig.run`` (fast mode, keep-alive QUERYs included) produces the
   encoder frames and IMU bursts with the truth behind each;
3. the encoder frames are stamped k·T_s, the IMU bursts k / f_s (the drivers'
   clocks, here without an offset);
4. core.reference.ReferenceModel, the input-acceleration model node's rules
   (leg by motor-state stamp, the windowed quadratic fit of the encoder angle,
   a = T (α r, ω² r, g)), gives the reference at each IMU stamp;
5. the measured side is the burst's counts in m/s² (devices.imu_protocol.accel_mps2_from_counts);
6. the pairs (same stamp by construction) go to core.calibration.calibrate.

The node settings (settle time, start delay, fit window) are the cell's
(core.node_params.load_node_params: config/cell.yaml unless told otherwise).
So the estimate sees the table's real response (the speed loop's lag, the
torque limit, friction), the encoder's 19-bit quantisation through the real
fit, and the IMU's 14-bit quantisation and noise: not the plan's idealised
trajectory, which is what core.crb predicts from.

    from calib_rig.sim.offline import run_offline
    run = run_offline(plan, config=config, truth=truth, seed=1)
    outcome = run.calibrate(spec=spec, plan=plan)       # core.calibration.RunOutcome

Many seeds of one plan: pass one ``ReferenceCache`` to every ``run_offline``;
the rig still runs in full each time, and the encoder fit is redone only when
the encoder stream differs (see ReferenceCache).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from calib_rig.core.calibration import PairedSamples, RunOutcome, calibrate
from calib_rig.core.estimator import PriorSigma
from calib_rig.core.node_params import load_node_params
from calib_rig.core.parameters import STANDARD_GRAVITY_MPS2, SensorTruth
from calib_rig.core.plan import Plan
from calib_rig.core.plan_runner import TICK_S, Mount, PlanRunner, RampTo, RunState, SetSpeed, Stop
from calib_rig.core.reference import ReferenceModel
from calib_rig.core.rig_model import AXES, RigDescription
from calib_rig.core.site import Site
from calib_rig.core.spec import SensorSpec
from calib_rig.devices.framing import COUNTER_MODULUS
from calib_rig.devices.imu_protocol import accel_mps2_from_counts
from calib_rig.devices.motor_protocol import SEQUENCE_MODULUS, MotorCommand, MotorCommandKind, MotorReplyKind
from calib_rig.sim.config import RigConfig
from calib_rig.sim.errors import SimError
from calib_rig.sim.rig import RigOutput, SimulatedRig

_MAX_PLAN_OVERRUN_S = 120.0   # a plan that has not finished this long after its nominal duration is stuck

# (stamp_s, state, leg_index): a motor state as the node publishes it, at each change.
MotorStateEvent = tuple[float, int, int]


@dataclass(frozen=True, kw_only=True, eq=False)
class OfflineRun:
    """The paired samples of one simulated run, with what lies behind them."""

    samples: PairedSamples
    true_input_mps2: np.ndarray        # (N, 3) the specific force the sensor really felt, per pair
    leg_windows_s: tuple[tuple[float, float], ...]   # [start, end) of each leg on the rig clock
    end_time_s: float                  # the last leg's end: the run's total time
    skipped: dict[str, int]            # IMU samples inside a leg that got no reference, by reason
    imu_rate_hz: float
    truth: SensorTruth
    motor_states: tuple[MotorStateEvent, ...] = ()
    output: RigOutput | None = None    # everything the rig produced (only with keep_output=True)
    rig_truth: dict[str, float] = field(default_factory=dict)   # the rig terms' true values (rig_truth())

    @property
    def data_time_s(self) -> float:
        """Time inside legs (the table running the plan); excludes remounts and the first settle."""
        return sum(end - start for start, end in self.leg_windows_s)

    @property
    def total_time_s(self) -> float:
        """From the first leg's start to the last leg's end, remounts included."""
        return self.end_time_s - self.leg_windows_s[0][0]

    @property
    def reference_error_mps2(self) -> np.ndarray:
        """Reference minus true input, per pair: what the encoder fit gets wrong (errors in variables)."""
        error: npt.NDArray[np.float64] = self.samples.reference_mps2 - self.true_input_mps2
        return error

    def calibrate(self, *, spec: SensorSpec, plan: Plan | None, noise_model: str = 'static',
                  prior_sigma: PriorSigma = PriorSigma(), out_dir: str | Path | None = None,
                  history_points: int = 400, rig: RigDescription | None = None,
                  site: Site | None = None) -> RunOutcome:
        """core.calibration.calibrate on these pairs, with the truth attached (calibration.yaml's simulation:).

        ``rig``/``site``: the extended estimate (core.rig_model), its rig terms compared with ``rig_truth``.
        """
        return calibrate(self.samples, spec=spec, plan=plan, noise_model=noise_model, imu_rate_hz=self.imu_rate_hz,
                         truth_state=self.truth.state, prior_sigma=prior_sigma, out_dir=out_dir,
                         history_points=history_points, rig=rig, site=site,
                         rig_truth=self.rig_truth if rig is not None else None)


class _Sequencer:
    def __init__(self) -> None:
        self._next = 0

    def __call__(self, kind: MotorCommandKind, value: float = 0.0) -> MotorCommand:
        command = MotorCommand(kind=kind, sequence=self._next, value=float(value))
        self._next = (self._next + 1) % SEQUENCE_MODULUS
        return command


def _run_checked(rig: SimulatedRig, schedule: list[tuple[float, MotorCommand]], *, until_time_s: float) -> RigOutput:
    output, replies = rig.run(schedule, until_time_s=until_time_s)
    for (time_s, command), reply in zip(schedule, replies):
        if reply.kind not in (MotorReplyKind.ACK, MotorReplyKind.STATUS):
            raise SimError(f'the simulated controller refused {command.kind.name} {command.value:g} at '
                           f'{time_s:.3f} s: {reply.error_code.name}')
    status = rig.drive_status()
    if status.fault.value:
        raise SimError(f'the simulated drive faulted ({status.fault.name}) by {rig.time_s:.3f} s')
    return output


def plan_runner(plan: Plan, *, motor_params: Mapping[str, Any]) -> PlanRunner:
    """The PlanRunner the motor command node builds, from its parameters."""
    return PlanRunner(plan, remount_settle_s=motor_params['remount_settle_s'],
                      start_delay_s=motor_params['start_delay_s'], startup_timeout_s=motor_params['startup_timeout_s'])


def _next_tick_s(time_s: float) -> float:
    """The first tick of the node's 20 ms grid at or after ``time_s``."""
    return math.ceil(time_s / TICK_S - 1e-9) * TICK_S


def simulate_plan(plan: Plan, *, config: RigConfig, truth: SensorTruth, seed: int,
                  motor_params: Mapping[str, Any],
                  tail_s: float = 0.1) -> tuple[RigOutput, tuple[MotorStateEvent, ...]]:
    """Steps 1–2 of the module doc: the rig's whole output and the motor states (one per change).

    Between the runner's commands the rig's keep-alive QUERYs (every 0.25 s) stand in for the
    node's 20 ms polling (a 1 s watchdog sees no difference); ``tail_s`` of rest after the plan
    lets the last samples' fit windows fill.
    """
    rig = SimulatedRig(config=config, truth=truth, seed=seed)
    runner = plan_runner(plan, motor_params=motor_params)
    command = _Sequencer()
    rig.handle_motor_command(command(MotorCommandKind.ENABLE))
    outputs: list[RigOutput] = []
    states: list[MotorStateEvent] = [(0.0, int(runner.state), runner.leg_index)]
    deadline_s = plan.duration_s + _MAX_PLAN_OVERRUN_S
    time_s = 0.0
    while not runner.finished:
        if time_s > deadline_s:
            raise SimError(f'plan {plan.name}: not finished {_MAX_PLAN_OVERRUN_S:g} s after its '
                           f'{plan.duration_s:.1f} s (state {runner.state.name}, leg {runner.leg_index})')
        omega_rad_s = rig.drive_status().omega_rad_s    # the encoder and the controller see the same table
        schedule: list[tuple[float, MotorCommand]] = []
        for action in runner.tick(time_s, controller_omega_rad_s=omega_rad_s, encoder_omega_rad_s=omega_rad_s,
                                  stale_stream=''):
            if isinstance(action, Mount):
                leg = plan.legs[action.leg_index]
                m = leg.mounting
                # As the motor command node's MOUNT φ ψ θ [TURNED] to the live simulator.
                rig.mount(phi_rad=math.radians(m.phi_deg), psi_rad=math.radians(m.psi_deg),
                          theta_rad=math.radians(m.theta_deg), sensor_turned_180=leg.sensor_turned_180)
                runner.mounted()
            elif isinstance(action, SetSpeed):
                schedule.append((time_s, command(MotorCommandKind.SET_SPEED, action.omega_rad_s)))
            elif isinstance(action, RampTo):
                schedule.append((time_s, command(MotorCommandKind.SET_RAMP, action.alpha_rad_s2)))
                schedule.append((time_s, command(MotorCommandKind.SET_SPEED, action.omega_rad_s)))
            elif isinstance(action, Stop):
                kind = MotorCommandKind.ESTOP if action.emergency else MotorCommandKind.STOP
                schedule.append((time_s, command(kind)))
        if runner.state == RunState.FAULT:
            raise SimError(f'plan {plan.name}: the plan runner faulted at {time_s:.3f} s: {runner.fault_reason}')
        if (int(runner.state), runner.leg_index) != states[-1][1:]:
            states.append((time_s, int(runner.state), runner.leg_index))
        next_s = time_s + tail_s if runner.finished else _next_tick_s(runner.next_event_s(time_s))
        outputs.append(_run_checked(rig, schedule, until_time_s=next_s))
        time_s = next_s
    # The node keeps publishing its final state: the latest stamp covers every sample until the end.
    states.append((time_s, int(runner.state), runner.leg_index))
    return RigOutput.concatenate(outputs), tuple(states)


def leg_windows(states: tuple[MotorStateEvent, ...]) -> tuple[tuple[float, float], ...]:
    """[start, end) of each RUNNING stretch of the motor states."""
    windows = []
    for (t0, state, _), (t1, _, _) in zip(states, states[1:]):
        if state == RunState.RUNNING:
            windows.append((t0, t1))
    return tuple(windows)


@dataclass(frozen=True, kw_only=True, eq=False)
class _ReferenceStream:
    """What the input-acceleration model makes of one encoder stream, for given IMU stamps and legs."""

    key: tuple[Any, ...]
    encoder_counts: np.ndarray
    imu_counter: np.ndarray
    keep: np.ndarray              # indices of the IMU samples that got a reference
    reference_mps2: np.ndarray    # (len(keep), 3)
    omega_rad_s: np.ndarray       # (len(keep),) |ω| of the fit
    leg_index: np.ndarray         # (len(keep),)
    skipped: dict[str, int]


class ReferenceCache:
    """Reuses the reference of a previous run when its inputs are identical, compared in full, not assumed.

    The reference depends only on the encoder frames, the IMU stamps, the motor
    states, the mountings and the fit window. The simulated table and encoder
    are deterministic (the seed drives only the IMU's noise), so runs of one plan
    on one rig config give the same encoder stream whatever the seed or truth;
    a benchmark over many seeds then fits the stream once. Any difference
    (another plan, a drive fault, a changed config) simply recomputes.
    """

    def __init__(self) -> None:
        self._streams: dict[tuple[Any, ...], _ReferenceStream] = {}
        self.hits = 0
        self.misses = 0

    def lookup(self, key: tuple[Any, ...], encoder_counts: np.ndarray,
               imu_counter: np.ndarray) -> _ReferenceStream | None:
        stream = self._streams.get(key)
        if (stream is not None and np.array_equal(stream.encoder_counts, encoder_counts)
                and np.array_equal(stream.imu_counter, imu_counter)):
            self.hits += 1
            return stream
        self.misses += 1
        return None

    def store(self, stream: _ReferenceStream) -> None:
        self._streams[stream.key] = stream


def _reference_stream(*, key: tuple[Any, ...], encoder_counts: np.ndarray, encoder_counter: np.ndarray,
                      imu_counter: np.ndarray, plan: Plan, motor_states: tuple[MotorStateEvent, ...],
                      config: RigConfig, reference_params: Mapping[str, Any],
                      gravity_mps2: float) -> _ReferenceStream:
    """Step 4 of the module doc: core.reference.ReferenceModel fed in time order."""
    period_s = config.encoder.sample_period_s
    half_window_s = reference_params['half_window_s']
    model = ReferenceModel(plan, half_window_s=half_window_s, encoder_sample_period_s=period_s,
                           gravity_mps2=gravity_mps2, pending_timeout_s=reference_params['pending_timeout_s'],
                           counts_per_rev=config.encoder.counts_per_rev)
    for stamp_s, state, leg_index in motor_states:
        model.add_motor_state(stamp_ns=int(round(stamp_s * 1e9)), state=state, leg_index=leg_index)
    enc_stamp_ns = np.rint(encoder_counter * (period_s * 1e9)).astype(np.int64).tolist()
    imu_stamp_ns = np.rint(imu_counter * (1e9 / config.imu.sample_rate_hz)).astype(np.int64).tolist()
    counts = encoder_counts.tolist()
    # Encoder data reach stamp + w (and a period of slack) before each IMU sample is offered: the
    # live order, without the model's pending queue growing (its answers do not depend on it).
    lead_ns = int(round((half_window_s + period_s) * 1e9))
    keep, reference, omega, legs = [], [], [], []
    e, n_enc = 0, len(enc_stamp_ns)
    for i, stamp_ns in enumerate(imu_stamp_ns):
        out = []
        while e < n_enc and enc_stamp_ns[e] <= stamp_ns + lead_ns:
            out += model.add_encoder_counts(stamp_ns=enc_stamp_ns[e], counts=counts[e])
            e += 1
        out += model.add_imu(stamp_ns=stamp_ns, token=i)
        for ref in out:
            keep.append(ref.token)
            reference.append(ref.accel_mps2)
            omega.append(float(np.linalg.norm(ref.rate_rad_s)))   # |T (0, 0, ω)| = |ω|, as the estimator takes it
            legs.append(ref.leg_index)
    while e < n_enc:   # the rest of the stream answers the last samples
        for ref in model.add_encoder_counts(stamp_ns=enc_stamp_ns[e], counts=counts[e]):
            keep.append(ref.token)
            reference.append(ref.accel_mps2)
            omega.append(float(np.linalg.norm(ref.rate_rad_s)))
            legs.append(ref.leg_index)
        e += 1
    skipped = {'encoder_gap': model.skipped['encoder_gap'], 'not_ready': model.pending}
    return _ReferenceStream(key=key, encoder_counts=encoder_counts, imu_counter=imu_counter,
                            keep=np.asarray(keep, dtype=int),
                            reference_mps2=np.asarray(reference, dtype=float).reshape(-1, 3),
                            omega_rad_s=np.asarray(omega, dtype=float), leg_index=np.asarray(legs, dtype=int),
                            skipped=skipped)


def _unwrapped_counter(counters: list[int]) -> np.ndarray:
    """Unwrap a uint32 sample counter (2³² samples is months of data, but it costs nothing to be right)."""
    if not counters:
        return np.empty(0, dtype=np.int64)
    return np.unwrap(np.asarray(counters, dtype=float), period=COUNTER_MODULUS).astype(np.int64)


def pair_output(output: RigOutput, *, plan: Plan, motor_states: tuple[MotorStateEvent, ...], config: RigConfig,
                reference_params: Mapping[str, Any], gravity_mps2: float = STANDARD_GRAVITY_MPS2,
                cache: ReferenceCache | None = None) -> tuple[PairedSamples, np.ndarray, dict[str, int]]:
    """Steps 3–5 of the module doc: the pairs, the true input at each, and the skip counts."""
    encoder_counts = np.array([f.position_counts for f in output.encoder_frames], dtype=np.int64)
    encoder_counter = _unwrapped_counter([f.sample_counter for f in output.encoder_frames])
    imu_counter = _unwrapped_counter([b.sample_counter for b in output.imu_bursts])
    key = (plan.radius_m, gravity_mps2, tuple(leg.mounting for leg in plan.legs), motor_states,
           tuple(sorted(reference_params.items())), config.encoder, config.imu.sample_rate_hz)
    stream = cache.lookup(key, encoder_counts, imu_counter) if cache is not None else None
    if stream is None:
        stream = _reference_stream(key=key, encoder_counts=encoder_counts, encoder_counter=encoder_counter,
                                   imu_counter=imu_counter, plan=plan, motor_states=motor_states, config=config,
                                   reference_params=reference_params, gravity_mps2=gravity_mps2)
        if cache is not None:
            cache.store(stream)
    keep = stream.keep
    accel_counts = np.array([output.imu_bursts[i].accel_counts for i in keep.tolist()], dtype=float).reshape(-1, 3)
    stamp_ns = np.rint(imu_counter[keep] * (1e9 / config.imu.sample_rate_hz)).astype(np.int64)
    samples = PairedSamples.from_lists(stamp_ns=stamp_ns, measured_mps2=accel_mps2_from_counts(accel_counts),
                                       reference_mps2=stream.reference_mps2, table_omega_rad_s=stream.omega_rad_s,
                                       leg_index=stream.leg_index)
    return samples, output.imu_specific_force_sensor_mps2[keep], dict(stream.skipped)


def rig_truth(config: RigConfig, *, first_stamp_s: float, first_angle_rad: float = 0.0) -> dict[str, float]:
    """The rig terms of core.rig_model as the simulated rig has them (docs/rig_imperfections.md).

    The time offset is the one at the first pair's stamp s0 (the estimate's convention): the true
    time minus the stamp is τ − δ·1e-6·s for a host stamping k / f_s, so at s0 it is τ − δ·1e-6·s0.
    The tilt is in the frame of the table's angle at the first pair, ``first_angle_rad`` (the
    estimate's): t = λ (cos(ψ_t − θ0), sin(ψ_t − θ0)).
    """
    geometry, imu = config.geometry, config.imu
    truth = {'radius_error_m': geometry.radius_error_m}
    for axis, row in zip(AXES, geometry.lever_arms_m.as_rows()):
        for comp, value in zip(AXES, row):
            truth[f'lever_arm_{axis}{comp}_m'] = float(value)
    truth['time_offset_s'] = imu.time_offset_s - imu.clock_error_ppm * 1e-6 * first_stamp_s
    truth['clock_error_ppm'] = imu.clock_error_ppm
    for axis, value in zip(AXES, geometry.block_angle_error_rad):
        truth[f'block_angle_{axis}_rad'] = float(value)
    azimuth = geometry.tilt_azimuth_rad - first_angle_rad
    truth['tilt_x_rad'] = geometry.tilt_rad * math.cos(azimuth)
    truth['tilt_y_rad'] = geometry.tilt_rad * math.sin(azimuth)
    return truth


def run_offline(plan: Plan, *, config: RigConfig, truth: SensorTruth, seed: int,
                node_params: Mapping[str, Mapping[str, Any]] | None = None,
                gravity_mps2: float = STANDARD_GRAVITY_MPS2,
                keep_output: bool = False, cache: ReferenceCache | None = None) -> OfflineRun:
    """Steps 1–5 of the module doc; ``OfflineRun.calibrate`` is step 6. ``cache``: see ReferenceCache.

    ``node_params``: the nodes' settings (core.node_params), by default the cell's config/cell.yaml;
    ``gravity_mps2``: the g the cell's reference uses (its site's, core.site).
    """
    nodes = node_params if node_params is not None else load_node_params()
    output, states = simulate_plan(plan, config=config, truth=truth, seed=seed, motor_params=nodes['motor_command'])
    samples, true_input, skipped = pair_output(output, plan=plan, motor_states=states, config=config,
                                               reference_params=nodes['reference_model'], gravity_mps2=gravity_mps2,
                                               cache=cache)
    if len(samples) == 0:
        raise SimError(f'plan {plan.name}: no IMU sample could be paired with a reference')
    windows = leg_windows(states)
    first_s = float(samples.stamp_ns[0]) * 1e-9     # the first pair: the table at rest in the first hold
    return OfflineRun(samples=samples, true_input_mps2=true_input, leg_windows_s=windows, end_time_s=windows[-1][1],
                      skipped=skipped, imu_rate_hz=config.imu.sample_rate_hz, truth=truth, motor_states=states,
                      output=output if keep_output else None,
                      rig_truth=rig_truth(config, first_stamp_s=first_s,
                                          first_angle_rad=float(np.interp(first_s, output.imu_motion.time_s,
                                                                          output.imu_motion.angle_rad))))
