"""The simulated rig: one clock drives the table, the encoder and the IMU.

``SimulatedRig.advance(until_time_s)`` integrates the table up to that time and
returns every encoder frame (taken at k·T_s) and IMU burst that fell due, as
the protocol dataclasses the devices would send, with the truth behind each
sample alongside (for tests and plots; never sent on a port). Motor commands
act at the rig's present time. Nothing here waits on a wall clock: a 30 s
profile runs in well under a second (``run``), and the pty server paces the
same object to real time.

The rig's clock is the true time, and the encoder's time base. The IMU's timing
errors (``imu.clock_error_ppm`` δ, ``imu.time_offset_s`` τ; docs/rig_imperfections.md):
IMU sample k is taken at t_k = k / (f_s (1 + δ)) + τ while its counter says k;
before the rig starts (t_k < 0, a negative τ) the table is at rest at angle 0,
as it is at 0. When each frame is sent (returned by ``advance``, written by the
pty server) keeps the offset visible to a host that stamps from arrival times:
both streams are sent on their counter's schedule, encoder frame j at
j·T_s + d and IMU burst k at k / (f_s (1 + δ)) + d, d = max(τ, 0), so a burst
goes out −τ after it was taken when τ < 0 and the encoder frames d late when
τ > 0 (nothing is sent before it is taken). A driver then measures the rate
f_s (1 + δ), and sees the burst's content τ away from its arrival-based stamp
relative to the encoder. All zero (the default), every sample is sent as it is taken.

Injected faults (for the interlock's tests; the control port's ``FAULT``
commands), each acting from the present time on, until ``clear_faults``:

- runaway (``inject_runaway``): the drive ignores the loop and accelerates the
  table (``TableDynamics.start_runaway``); only a brake stops it.
- encoder gain (``inject_encoder_gain``): the encoder reports
  θ_rep = θ_rep(t_f) + g (θ − θ(t_f)), wrapped to 19 bits like the true position,
  so its M-method ω is g ω while the table and the controller's ω are unchanged.
  Injected again, it re-anchors at the reported angle of that moment (continuous).
  Cleared, the absolute encoder reports the true angle again: one step in position.
- encoder freeze (``inject_encoder_freeze``): the card sends no frames; the
  sample counter runs on, so frames resume after the clear at the present k.

The truth in ``RigOutput`` (``encoder_motion``) stays the true motion of the
frames that were sent; ``imu_motion.time_s`` is each burst's true sampling time t_k.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields

import numpy as np
import numpy.typing as npt

from calib_rig.core.kinematics import mounting_transform
from calib_rig.core.parameters import SensorTruth
from calib_rig.core.rig_model import TURNED_180
from calib_rig.devices.encoder_protocol import EncoderFrame, encode_encoder_frame
from calib_rig.devices.framing import DecoderStats
from calib_rig.devices.imu_protocol import ImuBurst, encode_imu_frame
from calib_rig.devices.motor_protocol import (
    CURRENT_LSB_PER_A,
    SEQUENCE_MODULUS,
    MotorCommand,
    MotorCommandDecoder,
    MotorCommandKind,
    MotorErrorCode,
    MotorReply,
    MotorReplyKind,
    encode_reply,
)
from calib_rig.sim.config import RigConfig, SensorBlock
from calib_rig.sim.dynamics import AxisState, DriveStatus, TableDynamics
from calib_rig.sim.errors import SimError
from calib_rig.sim.sensors import EncoderModel, ImuModel, block_error_rotation

# The STATUS current field is int16 in 10 mA units (±327.67 A), well above the 39 A the
# Table 3.1 motor draws; the clip only guards the int16 field (see the devices protocol).
_MAX_REPORTED_CURRENT_A = ((1 << 15) - 1) / CURRENT_LSB_PER_A


@dataclass(frozen=True, kw_only=True)
class MotionTruth:
    """True table motion at N sample instants."""

    time_s: npt.NDArray[np.float64]
    angle_rad: npt.NDArray[np.float64]  # unwrapped
    omega_rad_s: npt.NDArray[np.float64]
    alpha_rad_s2: npt.NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class ImuOutput:
    """One sensor's IMU bursts in an interval, with the truth per sample."""

    bursts: list[ImuBurst]
    motion: MotionTruth      # the table's true motion at each burst's true sampling time t_k
    # (N, 3) true input a = T f: per axis a_i = e_iᵀ T f(p + Tᵀ l_i) with the true T and lever arms
    specific_force_sensor_mps2: npt.NDArray[np.float64]
    expected_output_mps2: npt.NDArray[np.float64]  # (N, 3) z = M a − β, before noise and quantisation
    accel_saturated: npt.NDArray[np.bool_]  # (N, 3)

    def part(self, rows: slice) -> ImuOutput:
        return ImuOutput(bursts=self.bursts[rows], motion=_motion_part(self.motion, rows),
                         specific_force_sensor_mps2=self.specific_force_sensor_mps2[rows],
                         expected_output_mps2=self.expected_output_mps2[rows],
                         accel_saturated=self.accel_saturated[rows])

    @staticmethod
    def concatenate(outputs: Sequence[ImuOutput]) -> ImuOutput:
        return ImuOutput(bursts=[b for o in outputs for b in o.bursts],
                         motion=_motion_concatenate([o.motion for o in outputs]),
                         specific_force_sensor_mps2=np.concatenate([o.specific_force_sensor_mps2 for o in outputs]),
                         expected_output_mps2=np.concatenate([o.expected_output_mps2 for o in outputs]),
                         accel_saturated=np.concatenate([o.accel_saturated for o in outputs]))


def _motion_part(truth: MotionTruth, rows: slice) -> MotionTruth:
    return MotionTruth(**{f.name: getattr(truth, f.name)[rows] for f in fields(MotionTruth)})


def _motion_concatenate(parts: Sequence[MotionTruth]) -> MotionTruth:
    return MotionTruth(**{f.name: np.concatenate([getattr(m, f.name) for m in parts]) for f in fields(MotionTruth)})


@dataclass(frozen=True, kw_only=True)
class RigOutput:
    """What the devices produced in one ``advance`` interval, with the truth per sample.

    ``imus`` has one entry per sensor, in the rig's order; the ``imu_*`` properties are the
    first sensor's (the one sensor of a single-sensor rig).
    """

    start_time_s: float
    end_time_s: float
    encoder_frames: list[EncoderFrame]
    encoder_motion: MotionTruth
    imus: tuple[ImuOutput, ...]

    @property
    def imu_bursts(self) -> list[ImuBurst]:
        return self.imus[0].bursts

    @property
    def imu_motion(self) -> MotionTruth:
        return self.imus[0].motion

    @property
    def imu_specific_force_sensor_mps2(self) -> npt.NDArray[np.float64]:
        return self.imus[0].specific_force_sensor_mps2

    @property
    def imu_expected_output_mps2(self) -> npt.NDArray[np.float64]:
        return self.imus[0].expected_output_mps2

    @property
    def imu_accel_saturated(self) -> npt.NDArray[np.bool_]:
        return self.imus[0].accel_saturated

    @property
    def has_samples(self) -> bool:
        return bool(self.encoder_frames) or any(imu.bursts for imu in self.imus)

    def encoder_bytes(self) -> bytes:
        return b''.join(encode_encoder_frame(frame) for frame in self.encoder_frames)

    def imu_bytes(self, sensor: int = 0) -> bytes:
        return b''.join(encode_imu_frame(burst) for burst in self.imus[sensor].bursts)

    @staticmethod
    def concatenate(outputs: Sequence[RigOutput]) -> RigOutput:
        if not outputs:
            raise ValueError('nothing to concatenate')
        return RigOutput(
            start_time_s=outputs[0].start_time_s, end_time_s=outputs[-1].end_time_s,
            encoder_frames=[f for o in outputs for f in o.encoder_frames],
            encoder_motion=_motion_concatenate([o.encoder_motion for o in outputs]),
            imus=tuple(ImuOutput.concatenate([o.imus[k] for o in outputs]) for k in range(len(outputs[0].imus))))


def _split_output(output: RigOutput, n_encoder: int, n_imus: Sequence[int]) -> tuple[RigOutput, RigOutput]:
    """The first ``n_encoder`` frames and ``n_imus[k]`` bursts of sensor k (with their truth), and the rest."""
    def part(enc: slice, imus: Sequence[slice]) -> RigOutput:
        return RigOutput(
            start_time_s=output.start_time_s, end_time_s=output.end_time_s,
            encoder_frames=output.encoder_frames[enc], encoder_motion=_motion_part(output.encoder_motion, enc),
            imus=tuple(imu.part(rows) for imu, rows in zip(output.imus, imus, strict=True)))

    return (part(slice(None, n_encoder), [slice(None, n) for n in n_imus]),
            part(slice(n_encoder, None), [slice(n, None) for n in n_imus]))


_NO_MOTION = MotionTruth(time_s=np.empty(0), angle_rad=np.empty(0), omega_rad_s=np.empty(0),
                         alpha_rad_s2=np.empty(0))


_NO_INDICES: npt.NDArray[np.int64] = np.empty(0, dtype=np.int64)


def _empty_output(start_s: float, end_s: float, n_sensors: int) -> RigOutput:
    empty = np.empty((0, 3))
    no_imu = ImuOutput(bursts=[], motion=_NO_MOTION, specific_force_sensor_mps2=empty, expected_output_mps2=empty,
                       accel_saturated=empty.astype(bool))
    return RigOutput(start_time_s=start_s, end_time_s=end_s, encoder_frames=[], encoder_motion=_NO_MOTION,
                     imus=(no_imu,) * n_sensors)


class _SensorChannel:
    """One sensor on its block: its IMU model, its block's error and mounting, its sample counter."""

    def __init__(self, block: SensorBlock, *, truth: SensorTruth, seed_sequence: np.random.SeedSequence,
                 gravity_mps2: float):
        self.block = block
        self.truth = truth
        # Independent streams, so adding draws to one source never shifts another's.
        accel_seq, gyro_seq, temp_seq = seed_sequence.spawn(3)
        self.imu = ImuModel(config=block.imu, geometry=block.geometry, truth=truth,
                            rng_streams=(np.random.default_rng(accel_seq), np.random.default_rng(gyro_seq),
                                         np.random.default_rng(temp_seq)),
                            gravity_mps2=gravity_mps2)
        self.block_error = block_error_rotation(block.geometry.block_angle_error_rad)
        self.next_index = 0
        self.silent = False    # injected: the IMU sends nothing (its samples fall due all the same)
        self.transform = self.true_transform = np.eye(3)

    def mount(self, transform: npt.NDArray[np.float64], *, sensor_turned_180: bool) -> None:
        self.transform = transform
        # The block's own error turns the sensor about the block's (= sensor) axes: on the left of T.
        block_error = self.block_error
        if block_error is not None and sensor_turned_180:
            block_error = TURNED_180 @ block_error @ TURNED_180.T
        self.true_transform = transform if block_error is None else block_error @ transform


class SimulatedRig:
    """Table dynamics, encoder and every sensor's IMU on one simulated clock starting at 0 s.

    ``truth``: one per sensor of ``config.sensor_blocks``, in order, or one for all of them.
    Sensor k's noise streams are the seed's k-th three children: the first sensor's are those
    of a single-sensor rig, and no sensor's draws depend on how many others there are.
    """

    def __init__(self, *, config: RigConfig, truth: SensorTruth | Sequence[SensorTruth], seed: int):
        blocks = config.sensor_blocks
        truths = (truth,) * len(blocks) if isinstance(truth, SensorTruth) else tuple(truth)
        if len(truths) != len(blocks):
            raise SimError(f'{len(truths)} truths for {len(blocks)} sensors: give one per sensor, or one for all')
        self.config = config
        self.truths = truths
        self.truth = truths[0]
        self.seed = seed
        self._dynamics = TableDynamics(config)
        self._encoder = EncoderModel(config.encoder)
        root = np.random.SeedSequence(seed)
        self._sensors = tuple(_SensorChannel(block, truth=t, seed_sequence=root, gravity_mps2=config.site.gravity_mps2)
                              for block, t in zip(blocks, truths, strict=True))
        self._imu = self._sensors[0].imu   # the first sensor's IMU paces the pty server's ticks
        # Sent on the counters' schedule, d = max(τ_k, 0) late over the sensors (module doc); samples
        # taken, not yet sent, wait here with their indices.
        offsets_s = [block.imu.time_offset_s for block in blocks]
        self._send_delay_s = max(*offsets_s, 0.0)
        self._holds_samples = any(offset != 0.0 for offset in offsets_s)
        self._held: tuple[RigOutput, npt.NDArray[np.int64], tuple[npt.NDArray[np.int64], ...]] | None = None
        self._decoder = MotorCommandDecoder()
        self._time_s = 0.0
        self._next_encoder_index = 0
        # Encoder gain fault: (gain, true angle at the anchor, reported angle at the anchor).
        self._encoder_gain: tuple[float, float, float] | None = None
        self._encoder_frozen = False
        self.sensor_turned_180 = False
        mount = config.geometry.mount
        self.mount(phi_rad=mount.phi_rad, psi_rad=mount.psi_rad, theta_rad=mount.theta_rad)
        for channel in self._sensors:    # a block listed with a first mounting of its own keeps it
            m = channel.block.geometry.mount
            if m != mount:
                channel.mount(mounting_transform(phi_rad=m.phi_rad, psi_rad=m.psi_rad, theta_rad=m.theta_rad),
                              sensor_turned_180=False)

    # --- state -------------------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        return self._time_s

    @property
    def n_sensors(self) -> int:
        return len(self._sensors)

    @property
    def sensor_ids(self) -> tuple[str, ...]:
        return tuple(channel.block.sensor_id for channel in self._sensors)

    def imu_send_time_s(self, k: int) -> float:
        """When the first sensor's IMU burst k goes out: k / (f_s (1 + δ)) + max(τ, 0) (module doc)."""
        return k / self._imu.true_sample_rate_hz + self._send_delay_s

    def imu_bursts_sent_by(self, time_s: float) -> int:
        """The index of the first sensor's last IMU burst sent by ``time_s`` (−1 before the first)."""
        return math.floor((time_s - self._send_delay_s) * self._imu.true_sample_rate_hz + 1e-9)

    @property
    def transform(self) -> npt.NDArray[np.float64]:
        """The present mounting as the operator set it, T = R3(φ) R1(ψ) R2(θ) (a copy)."""
        return self._sensors[0].transform.copy()

    @property
    def true_transform(self) -> npt.NDArray[np.float64]:
        """The first sensor's true orientation, R_err T with its block's angle error (a copy)."""
        return self.sensor_true_transform(0)

    def sensor_true_transform(self, sensor: int) -> npt.NDArray[np.float64]:
        """Sensor ``sensor``'s true orientation, R_err T with its block's angle error (a copy)."""
        return self._sensors[sensor].true_transform.copy()

    @property
    def mount_angles_rad(self) -> tuple[float, float, float]:
        return self._mount_angles_rad

    @property
    def imu_noise_sigma_mps2(self) -> float:
        return self._imu.accel_sigma_mps2

    def sensor_noise_sigma_mps2(self, sensor: int) -> float:
        return self._sensors[sensor].imu.accel_sigma_mps2

    @property
    def motor_decoder_stats(self) -> DecoderStats:
        return self._decoder.stats

    def drive_status(self) -> DriveStatus:
        return self._dynamics.status()

    def true_state(self) -> AxisState:
        """The true motion now (angle unwrapped)."""
        return self._dynamics.state_at(self._time_s)

    # --- injected faults ---------------------------------------------------------------------------

    @property
    def injected_faults(self) -> tuple[str, ...]:
        """Names of the active injected faults, in a fixed order: RUNAWAY, ENCODER_GAIN, ENCODER_FREEZE,
        then IMU_SILENT:<sensor_id> in the sensors' order."""
        active = (('RUNAWAY', self._dynamics.runaway_rad_s2 is not None),
                  ('ENCODER_GAIN', self._encoder_gain is not None), ('ENCODER_FREEZE', self._encoder_frozen),
                  *((f'IMU_SILENT:{c.block.sensor_id}', c.silent) for c in self._sensors))
        return tuple(name for name, on in active if on)

    def inject_imu_silence(self, sensor_id: str) -> None:
        """That sensor's IMU stops sending (a cable pulled, a dead sensor); its counter runs on."""
        for channel in self._sensors:
            if channel.block.sensor_id == sensor_id:
                channel.silent = True
                return
        raise SimError(f'no sensor {sensor_id!r} on this rig (its sensors: {", ".join(self.sensor_ids)})')

    def inject_runaway(self, alpha_rad_s2: float) -> None:
        """The drive ignores SET_SPEED/SET_RAMP/STOP/DISABLE and accelerates the table at ``alpha_rad_s2``."""
        alpha = float(alpha_rad_s2)
        if not (math.isfinite(alpha) and alpha > 0):
            raise SimError(f'runaway alpha must be a finite number > 0 rad/s^2, got {alpha_rad_s2!r}')
        self._dynamics.start_runaway(alpha)

    def inject_encoder_gain(self, gain: float) -> None:
        """The encoder reports angles as if the table turned ``gain`` times as fast, from now on."""
        gain = float(gain)
        if not math.isfinite(gain):
            raise SimError(f'encoder gain must be a finite number, got {gain!r}')
        angle_rad = self.true_state().angle_rad
        self._encoder_gain = (gain, angle_rad, self._reported_angle_rad(angle_rad))

    def inject_encoder_freeze(self) -> None:
        """The encoder card stops sending frames (a hung decoder card)."""
        self._encoder_frozen = True

    def clear_faults(self) -> tuple[str, ...]:
        """Undo every injected fault; the names of those that were active. A runaway's speed stays."""
        cleared = self.injected_faults
        self._dynamics.end_runaway()
        self._encoder_gain = None
        self._encoder_frozen = False
        for channel in self._sensors:
            channel.silent = False
        return cleared

    def _reported_angle_rad(self, angle_rad: float) -> float:
        if self._encoder_gain is None:
            return angle_rad
        gain, anchor_true_rad, anchor_reported_rad = self._encoder_gain
        return anchor_reported_rad + gain * (angle_rad - anchor_true_rad)

    def mount(self, *, phi_rad: float, psi_rad: float, theta_rad: float, sensor_turned_180: bool = False) -> None:
        """The operator remounts every block the same way (between legs of a run).

        ``sensor_turned_180``: the sensor sits in the block turned 180° about the block's normal (z),
        the block placed so that the sensor has the same φ, ψ, θ on the table (core.plan). The
        block's own error R_err then acts in the sensor's axes as C R_err Cᵀ, C = diag(−1, −1, 1)
        (core.rig_model): what separates the block's x and y angle from the sensor's misalignment.
        """
        angles = (float(phi_rad), float(psi_rad), float(theta_rad))
        if not all(math.isfinite(a) for a in angles):
            raise SimError(f'mount angles must be finite, got {angles}')
        self._mount_angles_rad = angles
        self.sensor_turned_180 = bool(sensor_turned_180)
        transform = mounting_transform(phi_rad=angles[0], psi_rad=angles[1], theta_rad=angles[2])
        for channel in self._sensors:
            channel.mount(transform, sensor_turned_180=self.sensor_turned_180)

    # --- the speed controller ------------------------------------------------------------------------

    def handle_motor_command(self, command: MotorCommand) -> MotorReply:
        """Act on one decoded command at the present time; the reply the controller sends."""
        dynamics = self._dynamics
        dynamics.kick()
        kind = MotorCommandKind(command.kind)
        if kind is MotorCommandKind.QUERY:
            status = dynamics.status()
            current_a = min(status.current_a, _MAX_REPORTED_CURRENT_A)
            return MotorReply(kind=MotorReplyKind.STATUS, sequence=command.sequence,
                              omega_rad_s=status.omega_rad_s, omega_setpoint_rad_s=status.omega_setpoint_rad_s,
                              current_a=current_a, enabled=status.enabled, fault_code=status.fault)
        actions = {
            MotorCommandKind.ENABLE: dynamics.enable,
            MotorCommandKind.DISABLE: dynamics.disable,
            MotorCommandKind.SET_SPEED: lambda: dynamics.set_speed(command.value),
            MotorCommandKind.SET_RAMP: lambda: dynamics.set_ramp(command.value),
            MotorCommandKind.STOP: dynamics.stop,
            MotorCommandKind.ESTOP: dynamics.estop,
        }
        code = actions[kind]()
        if code is MotorErrorCode.NONE:
            return MotorReply(kind=MotorReplyKind.ACK, sequence=command.sequence)
        return MotorReply(kind=MotorReplyKind.NAK, sequence=command.sequence, error_code=code)

    def handle_motor_bytes(self, data: bytes) -> bytes:
        """Bytes from the host's motor port in, the controller's reply bytes out."""
        return b''.join(encode_reply(self.handle_motor_command(cmd)) for cmd in self._decoder.feed(data))

    # --- the clock ----------------------------------------------------------------------------------

    def advance(self, until_time_s: float) -> RigOutput:
        """Run the rig to ``until_time_s``; the samples sent in (previous time, until_time_s].

        Without an IMU time offset those are the samples taken in that interval (module doc).
        """
        start_s = self._time_s
        until_s = max(float(until_time_s), start_s)
        taken, encoder_idx, imu_idx = self._take_samples(start_s, until_s)
        if not self._holds_samples:
            return taken
        return self._send_due(taken, encoder_idx, imu_idx, until_s)

    def _send_due(self, taken: RigOutput, encoder_idx: npt.NDArray[np.int64],
                  imu_idx: tuple[npt.NDArray[np.int64], ...], until_s: float) -> RigOutput:
        """The held and newly taken samples whose send time has come; the rest stay held."""
        if self._held is not None:
            held, held_encoder_idx, held_imu_idx = self._held
            taken = dataclasses.replace(RigOutput.concatenate([held, taken]), start_time_s=taken.start_time_s)
            encoder_idx = np.concatenate([held_encoder_idx, encoder_idx])
            imu_idx = tuple(np.concatenate([h, i]) for h, i in zip(held_imu_idx, imu_idx, strict=True))
        # Frame j is sent at j·T_s + d, burst k at k/(f_s (1 + δ)) + d; 1e-9 as for the sampling.
        sent_s = until_s - self._send_delay_s
        last_encoder = math.floor(sent_s / self._encoder.sample_period_s + 1e-9)
        n_encoder = int(np.sum(encoder_idx <= last_encoder))
        n_imus = [int(np.sum(idx <= math.floor(sent_s * channel.imu.true_sample_rate_hz + 1e-9)))
                  for idx, channel in zip(imu_idx, self._sensors, strict=True)]
        sent, rest = _split_output(taken, n_encoder, n_imus)
        self._held = ((rest, encoder_idx[n_encoder:], tuple(idx[n:] for idx, n in zip(imu_idx, n_imus, strict=True)))
                      if rest.has_samples else None)
        return sent

    def _take_samples(self, start_s: float, until_s: float) -> tuple[RigOutput, npt.NDArray[np.int64],
                                                                    tuple[npt.NDArray[np.int64], ...]]:
        """Integrate to ``until_s``; the samples taken in (start_s, until_s], their encoder and IMU indices."""
        period_s = self._encoder.sample_period_s
        channels = self._sensors
        # Sample k is due at k·T_s (encoder) and k/(f_s (1 + δ)) + τ (IMU); 1e-9 absorbs rounding at the boundary.
        encoder_end = math.floor(until_s / period_s + 1e-9) + 1
        imu_ends = [math.floor((until_s - c.imu.time_offset_s) * c.imu.true_sample_rate_hz + 1e-9) + 1
                    for c in channels]
        dynamics = self._dynamics
        if encoder_end <= self._next_encoder_index and all(end <= c.next_index for end, c in zip(imu_ends, channels)):
            # Nothing fell due (most ticks of the pty server): skip the array work.
            dynamics.advance_to(until_s)
            self._time_s = until_s
            return _empty_output(start_s, until_s, len(channels)), _NO_INDICES, (_NO_INDICES,) * len(channels)
        encoder_idx = np.arange(self._next_encoder_index, encoder_end)
        if self._encoder_frozen:
            encoder_idx = encoder_idx[:0]  # the card is hung: the samples fall due, nothing is sent
        imu_idx = tuple(np.arange(c.next_index, end)[:0 if c.silent else None] for c, end in zip(channels, imu_ends))
        self._next_encoder_index = max(encoder_end, self._next_encoder_index)
        for c, end in zip(channels, imu_ends):
            c.next_index = max(end, c.next_index)
        times_s = np.concatenate([encoder_idx * period_s] + [idx / c.imu.true_sample_rate_hz + c.imu.time_offset_s
                                                              for idx, c in zip(imu_idx, channels)])
        angle, omega, alpha = (np.empty(len(times_s)) for _ in range(3))
        for i in np.argsort(times_s, kind='stable'):
            if times_s[i] < 0.0:  # taken before the rig started (τ < 0): at rest at angle 0, as at t = 0
                angle[i] = omega[i] = alpha[i] = 0.0
                continue
            dynamics.advance_to(times_s[i])
            state = dynamics.state_at(times_s[i])
            angle[i], omega[i], alpha[i] = state.angle_rad, state.omega_rad_s, state.alpha_rad_s2
        dynamics.advance_to(until_s)
        self._time_s = until_s

        def motion(rows: slice) -> MotionTruth:
            return MotionTruth(time_s=times_s[rows], angle_rad=angle[rows], omega_rad_s=omega[rows],
                               alpha_rad_s2=alpha[rows])

        n_enc = len(encoder_idx)
        enc_motion = motion(slice(0, n_enc))
        imus, row = [], n_enc
        for idx, channel in zip(imu_idx, channels):
            truth = motion(slice(row, row + len(idx)))
            row += len(idx)
            signals = channel.imu.sample(sample_indices=idx, transform=channel.true_transform,
                                         angle_rad=truth.angle_rad, omega_rad_s=truth.omega_rad_s,
                                         alpha_rad_s2=truth.alpha_rad_s2)
            imus.append(ImuOutput(bursts=signals.bursts, motion=truth,
                                  specific_force_sensor_mps2=signals.specific_force_sensor_mps2,
                                  expected_output_mps2=signals.expected_output_mps2,
                                  accel_saturated=signals.accel_saturated))
        encoder_angle_rad = enc_motion.angle_rad
        if self._encoder_gain is not None:
            gain, anchor_true_rad, anchor_reported_rad = self._encoder_gain
            encoder_angle_rad = anchor_reported_rad + gain * (encoder_angle_rad - anchor_true_rad)
        return RigOutput(
            start_time_s=start_s, end_time_s=until_s,
            encoder_frames=self._encoder.frames(encoder_idx, encoder_angle_rad), encoder_motion=enc_motion,
            imus=tuple(imus),
        ), encoder_idx, imu_idx

    def run(self, schedule: Iterable[tuple[float, MotorCommand]], *, until_time_s: float,
            keepalive_period_s: float = 0.25) -> tuple[RigOutput, list[MotorReply]]:
        """Fast mode: apply ``(time_s, command)`` pairs in time order and run to ``until_time_s``.

        Between commands a QUERY goes every ``keepalive_period_s``, as a host would
        poll, so the controller's watchdog sees a live host; 0 sends none. Returns
        the output and the replies to the scheduled commands (not the keepalives').
        """
        events = [(time_s, command, True) for time_s, command in schedule]
        if keepalive_period_s > 0:
            n = math.floor((until_time_s - self._time_s) / keepalive_period_s)
            events += [(self._time_s + (i + 1) * keepalive_period_s,
                        MotorCommand(kind=MotorCommandKind.QUERY, sequence=i % SEQUENCE_MODULUS), False)
                       for i in range(n)]
        # Stable: at equal times the schedule's commands go before a keepalive.
        events.sort(key=lambda item: item[0])
        outputs, replies = [], []
        for time_s, command, scheduled in events:
            if time_s > until_time_s:
                break
            outputs.append(self.advance(time_s))
            reply = self.handle_motor_command(command)
            if scheduled:
                replies.append(reply)
        outputs.append(self.advance(until_time_s))
        return RigOutput.concatenate(outputs), replies
