"""A whole calibration run offline: the simulated rig in fast mode, then the cell's own data path.

No processes, ports or rclpy; the same steps the nodes take, in one call:

1. motor commands from the plan, as the motor command node sends them: ENABLE
   once; per leg the block is mounted (``SimulatedRig.mount``), and at each
   segment's start SET_SPEED (a hold) or SET_RAMP then SET_SPEED (a ramp);
   at the profile's end STOP, and the leg ends when the table is at rest
   (|ω| < ``AT_REST_RAD_S``, the node's test); the next leg starts
   ``plan.remount_s`` later (the operator's remount), the first ``settle_s``
   after the start;
2. ``SimulatedRig.run`` (fast mode, keep-alive QUERYs included) produces the
   encoder frames and IMU bursts with the truth behind each;
3. the encoder frames are stamped k·T_s and unwrapped (core.reference.unwrap_counts),
   the IMU bursts k / f_s (the drivers' clocks, here without an offset);
4. for every IMU sample inside a leg, the input-acceleration model's step:
   the windowed quadratic fit of the encoder angle (core.reference.EncoderHistory,
   fed in time order with a bounded history, as the node does) gives ω, α, and
   the leg's mounting gives a = T (α r, ω² r, g) (reference_accel_sensor_mps2);
   samples the fit cannot cover are counted and skipped;
5. the measured side is the burst's counts in m/s² (devices.imu_protocol.accel_mps2_from_counts);
6. the pairs (same stamp by construction) go to core.calibration.calibrate.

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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib_rig.core.calibration import PairedSamples, RunOutcome, calibrate
from calib_rig.core.estimator import PriorSigma
from calib_rig.core.parameters import SensorTruth
from calib_rig.core.plan import Hold, Leg, Plan, segment_timing
from calib_rig.core.reference import (EncoderHistory, NoCoverage, NotReady, reference_accel_sensor_mps2,
                                      unwrap_counts)
from calib_rig.core.spec import SensorSpec
from calib_rig.devices.framing import COUNTER_MODULUS
from calib_rig.devices.imu_protocol import accel_mps2_from_counts
from calib_rig.devices.motor_protocol import SEQUENCE_MODULUS, MotorCommand, MotorCommandKind, MotorReplyKind
from calib_rig.sim.config import RigConfig
from calib_rig.sim.errors import SimError
from calib_rig.sim.rig import RigOutput, SimulatedRig

# The motor command node's test for "the table is at rest" before it remounts (rad/s).
AT_REST_RAD_S = 0.02
# The cell's defaults (config/cell.yaml): reference fit half window, remount settle time.
DEFAULT_HALF_WINDOW_S = 0.02
DEFAULT_SETTLE_S = 0.5
_REST_POLL_S = 0.02          # the node's tick
_MAX_REST_WAIT_S = 30.0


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
    output: RigOutput | None = None    # everything the rig produced (only with keep_output=True)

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
        return self.samples.reference_mps2 - self.true_input_mps2

    def calibrate(self, *, spec: SensorSpec, plan: Plan | None, noise_model: str = 'static',
                  prior_sigma: PriorSigma = PriorSigma(), out_dir: str | Path | None = None,
                  history_points: int = 400) -> RunOutcome:
        """core.calibration.calibrate on these pairs, with the truth attached (calibration.yaml's simulation:)."""
        return calibrate(self.samples, spec=spec, plan=plan, noise_model=noise_model, imu_rate_hz=self.imu_rate_hz,
                         truth_state=self.truth.state, prior_sigma=prior_sigma, out_dir=out_dir,
                         history_points=history_points)


class _Sequencer:
    def __init__(self) -> None:
        self._next = 0

    def __call__(self, kind: MotorCommandKind, value: float = 0.0) -> MotorCommand:
        command = MotorCommand(kind=kind, sequence=self._next, value=float(value))
        self._next = (self._next + 1) % SEQUENCE_MODULUS
        return command


def leg_schedule(leg: Leg, *, start_s: float, command=None) -> list[tuple[float, MotorCommand]]:
    """(time, command) for one leg's profile, as the motor command node sends them; ends with STOP.

    A segment of zero duration is never current in the node's loop, so it sends nothing.
    """
    command = command or _Sequencer()
    schedule, t = [], start_s
    for segment, duration in zip(leg.profile, segment_timing(leg.profile)[0]):
        if duration > 0:
            if isinstance(segment, Hold):
                schedule.append((t, command(MotorCommandKind.SET_SPEED, segment.omega_rad_s)))
            else:
                schedule.append((t, command(MotorCommandKind.SET_RAMP, segment.alpha_rad_s2)))
                schedule.append((t, command(MotorCommandKind.SET_SPEED, segment.ramp_to_rad_s)))
        t += duration
    schedule.append((t, command(MotorCommandKind.STOP)))
    return schedule


def _run_checked(rig: SimulatedRig, schedule, *, until_time_s: float) -> RigOutput:
    output, replies = rig.run(schedule, until_time_s=until_time_s)
    for (time_s, command), reply in zip(schedule, replies):
        if reply.kind not in (MotorReplyKind.ACK, MotorReplyKind.STATUS):
            raise SimError(f'the simulated controller refused {command.kind.name} {command.value:g} at '
                           f'{time_s:.3f} s: {reply.error_code.name}')
    status = rig.drive_status()
    if status.fault.value:
        raise SimError(f'the simulated drive faulted ({status.fault.name}) by {rig.time_s:.3f} s')
    return output


def simulate_plan(plan: Plan, *, config: RigConfig, truth: SensorTruth, seed: int,
                  settle_s: float = DEFAULT_SETTLE_S, tail_s: float = 0.1) -> tuple[RigOutput, tuple]:
    """Steps 1–2 of the module doc: the rig's whole output and each leg's [start, end) on its clock.

    Between the node's commands the rig's keep-alive QUERYs (every 0.25 s) stand in for its 20 ms
    polling (a 1 s watchdog sees no difference); ``tail_s`` of rest after the last leg lets the
    last samples' fit windows fill.
    """
    rig = SimulatedRig(config=config, truth=truth, seed=seed)
    command = _Sequencer()
    outputs, windows = [], []
    rig.handle_motor_command(command(MotorCommandKind.ENABLE))
    start_s = settle_s
    for index, leg in enumerate(plan.legs):
        m = leg.mounting
        rig.mount(phi_rad=math.radians(m.phi_deg), psi_rad=math.radians(m.psi_deg), theta_rad=math.radians(m.theta_deg))
        if index > 0:
            # The remount: the table at rest, the sensor being turned; nothing is paired.
            outputs.append(_run_checked(rig, [], until_time_s=start_s))
        schedule = leg_schedule(leg, start_s=start_s, command=command)
        profile_end_s = schedule[-1][0]
        outputs.append(_run_checked(rig, schedule, until_time_s=profile_end_s))
        waited = 0.0
        while abs(rig.drive_status().omega_rad_s) >= AT_REST_RAD_S:   # the node waits for rest, then remounts
            if waited > _MAX_REST_WAIT_S:
                raise SimError(f'leg {leg.name}: the table did not come to rest within {_MAX_REST_WAIT_S:g} s')
            poll_s = rig.time_s + _REST_POLL_S    # the node queries every tick, which feeds the watchdog
            outputs.append(_run_checked(rig, [(poll_s, command(MotorCommandKind.QUERY))], until_time_s=poll_s))
            waited += _REST_POLL_S
        windows.append((start_s, rig.time_s))
        start_s = rig.time_s + plan.remount_s
    # The rig runs on after the plan (the node is done, the table at rest), so the last samples' fit windows fill.
    outputs.append(_run_checked(rig, [], until_time_s=rig.time_s + tail_s))
    return RigOutput.concatenate(outputs), tuple(windows)


@dataclass(frozen=True, kw_only=True, eq=False)
class _ReferenceStream:
    """What the input-acceleration model makes of one encoder stream, for given IMU stamps and legs."""

    key: tuple
    encoder_counts: np.ndarray
    imu_counter: np.ndarray
    keep: np.ndarray              # indices of the IMU samples that got a reference
    reference_mps2: np.ndarray    # (len(keep), 3)
    omega_rad_s: np.ndarray       # (len(keep),) |ω| of the fit
    leg_index: np.ndarray         # (len(keep),)
    skipped: dict[str, int]


class ReferenceCache:
    """Reuses the reference of a previous run when its inputs are identical, compared in full, not assumed.

    The reference depends only on the encoder frames, the IMU stamps, the legs'
    windows and mountings and the fit window. The simulated table and encoder
    are deterministic (the seed drives only the IMU's noise), so runs of one plan
    on one rig config give the same encoder stream whatever the seed or truth;
    a benchmark over many seeds then fits the stream once. Any difference
    (another plan, a drive fault, a changed config) simply recomputes.
    """

    def __init__(self) -> None:
        self._streams: dict[tuple, _ReferenceStream] = {}
        self.hits = 0
        self.misses = 0

    def lookup(self, key: tuple, encoder_counts: np.ndarray, imu_counter: np.ndarray) -> _ReferenceStream | None:
        stream = self._streams.get(key)
        if (stream is not None and np.array_equal(stream.encoder_counts, encoder_counts)
                and np.array_equal(stream.imu_counter, imu_counter)):
            self.hits += 1
            return stream
        self.misses += 1
        return None

    def store(self, stream: _ReferenceStream) -> None:
        self._streams[stream.key] = stream


def _reference_stream(*, key: tuple, encoder_counts: np.ndarray, encoder_counter: np.ndarray,
                      imu_counter: np.ndarray, plan: Plan, leg_windows_s, config: RigConfig,
                      half_window_s: float) -> _ReferenceStream:
    """Step 4 of the module doc, sample by sample in time order as the node does it."""
    period_s = config.encoder.sample_period_s
    counts_per_rev = config.encoder.counts_per_rev
    enc_stamp_s = encoder_counter * period_s
    enc_angle_rad = np.empty(len(encoder_counts))
    unwrapped = None
    for i, counts in enumerate(encoder_counts.tolist()):
        unwrapped = unwrap_counts(unwrapped, counts, counts_per_rev=counts_per_rev)
        enc_angle_rad[i] = unwrapped * 2.0 * math.pi / counts_per_rev
    imu_stamp_s = imu_counter / config.imu.sample_rate_hz
    starts = np.array([w[0] for w in leg_windows_s])
    ends = np.array([w[1] for w in leg_windows_s])
    leg_of = np.searchsorted(starts, imu_stamp_s, side='right') - 1
    in_leg = (leg_of >= 0) & (imu_stamp_s < ends[np.clip(leg_of, 0, None)])
    transforms = [leg.transform() for leg in plan.legs]

    history = EncoderHistory(half_window_s=half_window_s, sample_period_s=period_s)
    skipped = {'encoder_gap': 0, 'not_ready': 0}
    keep, reference, omega = [], [], []
    e, n_enc = 0, len(enc_stamp_s)
    for i in np.flatnonzero(in_leg):
        stamp = imu_stamp_s[i]
        # The node answers a sample once encoder data reach stamp + w (one period of slack for rounding).
        while e < n_enc and enc_stamp_s[e] <= stamp + half_window_s + period_s:
            history.append(enc_stamp_s[e], enc_angle_rad[e])
            e += 1
        try:
            motion = history.motion_at(stamp)
        except NotReady:
            skipped['not_ready'] += 1
            continue
        except NoCoverage:
            skipped['encoder_gap'] += 1
            continue
        keep.append(i)
        reference.append(reference_accel_sensor_mps2(motion, transform=transforms[leg_of[i]], radius_m=plan.radius_m))
        omega.append(abs(motion.omega_rad_s))      # |T (0, 0, ω)| = |ω|: the reference's spin magnitude
    keep = np.asarray(keep, dtype=int)
    return _ReferenceStream(key=key, encoder_counts=encoder_counts, imu_counter=imu_counter, keep=keep,
                            reference_mps2=np.asarray(reference, dtype=float).reshape(-1, 3),
                            omega_rad_s=np.asarray(omega, dtype=float), leg_index=leg_of[keep], skipped=skipped)


def _unwrapped_counter(counters: list[int]) -> np.ndarray:
    """Unwrap a uint32 sample counter (2³² samples is months of data, but it costs nothing to be right)."""
    if not counters:
        return np.empty(0, dtype=np.int64)
    return np.unwrap(np.asarray(counters, dtype=float), period=COUNTER_MODULUS).astype(np.int64)


def pair_output(output: RigOutput, *, plan: Plan, leg_windows_s, config: RigConfig,
                half_window_s: float = DEFAULT_HALF_WINDOW_S,
                cache: ReferenceCache | None = None) -> tuple[PairedSamples, np.ndarray, dict[str, int]]:
    """Steps 3–5 of the module doc: the pairs, the true input at each, and the skip counts."""
    encoder_counts = np.array([f.position_counts for f in output.encoder_frames], dtype=np.int64)
    encoder_counter = _unwrapped_counter([f.sample_counter for f in output.encoder_frames])
    imu_counter = _unwrapped_counter([b.sample_counter for b in output.imu_bursts])
    key = (plan.radius_m, tuple(leg.mounting for leg in plan.legs), tuple(leg_windows_s),
           half_window_s, config.encoder, config.imu.sample_rate_hz)
    stream = cache.lookup(key, encoder_counts, imu_counter) if cache is not None else None
    if stream is None:
        stream = _reference_stream(key=key, encoder_counts=encoder_counts, encoder_counter=encoder_counter,
                                   imu_counter=imu_counter, plan=plan, leg_windows_s=leg_windows_s, config=config,
                                   half_window_s=half_window_s)
        if cache is not None:
            cache.store(stream)
    keep = stream.keep
    accel_counts = np.array([output.imu_bursts[i].accel_counts for i in keep.tolist()], dtype=float).reshape(-1, 3)
    stamp_ns = np.rint(imu_counter[keep] * (1e9 / config.imu.sample_rate_hz)).astype(np.int64)
    samples = PairedSamples.from_lists(stamp_ns=stamp_ns, measured_mps2=accel_mps2_from_counts(accel_counts),
                                       reference_mps2=stream.reference_mps2, table_omega_rad_s=stream.omega_rad_s,
                                       leg_index=stream.leg_index)
    return samples, output.imu_specific_force_sensor_mps2[keep], dict(stream.skipped)


def run_offline(plan: Plan, *, config: RigConfig, truth: SensorTruth, seed: int,
                half_window_s: float = DEFAULT_HALF_WINDOW_S, settle_s: float = DEFAULT_SETTLE_S,
                keep_output: bool = False, cache: ReferenceCache | None = None) -> OfflineRun:
    """Steps 1–5 of the module doc; ``OfflineRun.calibrate`` is step 6. ``cache``: see ReferenceCache."""
    output, windows = simulate_plan(plan, config=config, truth=truth, seed=seed, settle_s=settle_s)
    samples, true_input, skipped = pair_output(output, plan=plan, leg_windows_s=windows, config=config,
                                               half_window_s=half_window_s, cache=cache)
    if len(samples) == 0:
        raise SimError(f'plan {plan.name}: no IMU sample could be paired with a reference')
    return OfflineRun(samples=samples, true_input_mps2=true_input, leg_windows_s=windows, end_time_s=windows[-1][1],
                      skipped=skipped, imu_rate_hz=config.imu.sample_rate_hz, truth=truth,
                      output=output if keep_output else None)
