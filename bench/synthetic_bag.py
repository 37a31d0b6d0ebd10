"""A long, realistic cell bag without running the cell: for the replay benchmark.

What the recorder of a live run holds on the three topics the replay reads,
written with the project's BagWriter (MCAP, rosbag2 layout, embedded
definitions), in the recorder's order (receive time):

- ``/cell/imu/data_raw`` (sensor_msgs/Imu) at the IMU rate over the whole run,
  z = M a − β + v (core.error_model.apply_errors, seeded Gaussian v with the
  truth file's σ = density·√(1.6·BW)), gyro = T (0, 0, ω) + noise;
- ``/cell/imu/reference`` (sensor_msgs/Imu) with the IMU sample's own stamp,
  only while a leg runs, a = T (α r, ω² r, g) from the plan's trajectory
  (core.plan.sample_trajectory / reference_input_mps2), received 25 ms after
  the stamp (the reference model's ±20 ms fit window);
- ``/cell/motor/state`` (calib_rig_msgs/MotorState) at 20 Hz: idle, then per
  leg remount → running, done at the end, as the motor command node says it.

The plan is config/plans/default.yaml with its holds stretched
(core.plan.scale_holds) to the wanted length. Messages are serialized once
by rosbags and then patched in place (stamp and vectors at their CDR
offsets); ``check`` compares the patched bytes with rosbags' serializer.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import yaml

from calib_rig.bag.qos import LATCHED, SENSOR_DATA, QosProfile
from calib_rig.bag.typestore import cell_typestore
from calib_rig.bag.writer import BagWriter
from calib_rig.core.error_model import apply_errors
from calib_rig.core.parameters import load_truth
from calib_rig.core.plan import load_plan, plan_to_mapping, reference_input_mps2, sample_trajectory, scale_holds
from calib_rig.core.run_config import EstimatorConfig, RecordedFile

REPO = Path(__file__).resolve().parents[1]
NS = '/cell'
IMU = 'sensor_msgs/msg/Imu'
MOTOR = 'calib_rig_msgs/msg/MotorState'
T0_NS = 1_800_000_000_000_000_000
START_DELAY_S = 2.0          # idle before the plan (motor node's start_delay_s)
FIRST_MOUNT_S = 0.5          # the first leg's remount state before it runs
TAIL_S = 3.0                 # data after the plan is done (the cell stops the recorder last)
REFERENCE_LATENCY_NS = 25_000_000
IMU_LATENCY_NS = 500_000
MOTOR_PERIOD_S = 0.05


def stretched_default_plan(duration_s: float):
    """config/plans/default.yaml with every hold scaled so the plan lasts at least ``duration_s``."""
    plan = load_plan(REPO / 'config' / 'plans' / 'default.yaml')
    holds = sum(s.hold_s for leg in plan.legs for s in leg.profile if hasattr(s, 'hold_s'))
    factor = max(1.0, 1.0 + (duration_s - plan.duration_s) / holds)
    return scale_holds(plan, factor=math.ceil(factor * 100) / 100)


class _ImuTemplate:
    """An Imu CDR message serialized once by rosbags; stamp and vectors patched per sample."""

    def __init__(self, ts, frame_id: str):
        self.ts = ts
        t = ts.types
        vector = t['geometry_msgs/msg/Vector3']
        self.msg = t[IMU](
            header=t['std_msgs/msg/Header'](t['builtin_interfaces/msg/Time'](0, 0), frame_id),
            orientation=t['geometry_msgs/msg/Quaternion'](0.0, 0.0, 0.0, 0.0),
            orientation_covariance=np.r_[-1.0, np.zeros(8)],
            angular_velocity=vector(0.0, 0.0, 0.0), angular_velocity_covariance=np.diag([7.6e-7] * 3).ravel(),
            linear_acceleration=vector(0.0, 0.0, 0.0), linear_acceleration_covariance=np.diag([0.0127] * 3).ravel())
        self.data = bytearray(ts.serialize_cdr(self.msg, IMU))
        base = 4 + ((12 + len(frame_id) + 1 + 7) & ~7)   # first float64 after the header, 8-aligned in CDR
        self.gyro_at, self.accel_at = base + 13 * 8, base + 25 * 8

    def bytes(self, stamp_ns: int, gyro, accel) -> bytes:
        data = self.data
        struct.pack_into('<iI', data, 4, *divmod(stamp_ns, 1_000_000_000))
        struct.pack_into('<3d', data, self.gyro_at, *gyro)
        struct.pack_into('<3d', data, self.accel_at, *accel)
        return bytes(data)

    def check(self, stamp_ns: int, gyro, accel) -> None:
        t = self.ts.types
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        msg = self.msg
        msg.header.stamp = t['builtin_interfaces/msg/Time'](sec, nsec)
        msg.angular_velocity = t['geometry_msgs/msg/Vector3'](*map(float, gyro))
        msg.linear_acceleration = t['geometry_msgs/msg/Vector3'](*map(float, accel))
        assert bytes(self.ts.serialize_cdr(msg, IMU)) == self.bytes(stamp_ns, gyro, accel), 'CDR template drifted'


def _motor_bytes(ts, stamp_ns: int, *, state: int, leg_index: int, leg_name: str, plan_time_s: float,
                 omega_rad_s: float) -> bytes:
    t = ts.types
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    msg = t[MOTOR](header=t['std_msgs/msg/Header'](t['builtin_interfaces/msg/Time'](sec, nsec), ''),
                   state=state, leg_index=leg_index, leg_name=leg_name, plan_time_s=plan_time_s,
                   omega_command_rad_s=omega_rad_s, omega_setpoint_rad_s=omega_rad_s,
                   omega_reported_rad_s=omega_rad_s, current_a=0.5, enabled=state == 1,
                   omega_limit_rad_s=18.77, fault_reason='')
    return bytes(ts.serialize_cdr(msg, MOTOR))


def write_synthetic_bag(path: Path | str, *, duration_s: float, rate_hz: float = 819.2, seed: int = 1,
                        truth_file: Path | str = REPO / 'config' / 'truth' / 'default.yaml',
                        chunk_size_bytes: int = 2**20) -> dict:
    """Write the bag; returns what went in (counts, plan duration, span)."""
    ts = cell_typestore()
    rng = np.random.default_rng(seed)
    truth = load_truth(truth_file)
    plan = stretched_default_plan(duration_s)
    traj = sample_trajectory(plan, rate_hz=rate_hz)
    accel_in = reference_input_mps2(plan, traj)
    transforms = [leg.transform() for leg in plan.legs]
    # While remounting nobody makes a reference; the IMU still reads (gravity of the last mounting).
    leg_for_input = np.maximum.accumulate(np.where(traj.leg_index >= 0, traj.leg_index, 0))
    rest_g = np.array([transforms[k] @ np.array([0.0, 0.0, 9.80665]) for k in range(len(transforms))])
    true_input = np.where(np.isnan(accel_in), rest_g[leg_for_input], accel_in)
    spin = np.einsum('kij,j->ki', np.array(transforms), np.array([0.0, 0.0, 1.0]))[leg_for_input] \
        * traj.omega_rad_s[:, None]
    sigma = truth.noise_density_mps2_per_sqrt_hz * math.sqrt(1.6 * truth.bandwidth_hz)
    measured = apply_errors(truth.state, true_input) + rng.standard_normal(true_input.shape) * sigma
    gyro = spin + rng.standard_normal(spin.shape) * 8.7e-4
    reference = accel_in + rng.standard_normal(accel_in.shape) * 2e-3   # the encoder fit's own error

    plan_t0_ns = T0_NS + int((START_DELAY_S + FIRST_MOUNT_S) * 1e9)
    period_ns = 1e9 / rate_hz
    pre = int(math.floor((START_DELAY_S + FIRST_MOUNT_S) * rate_hz))
    post = int(math.floor(TAIL_S * rate_hz))
    imu = _ImuTemplate(ts, 'imu_link')
    ref = _ImuTemplate(ts, 'imu_link')
    events: list[tuple[int, int, str, object]] = []   # (receive ns, order, topic, payload builder args)
    n_imu = pre + len(traj.time_s) + post
    for k in range(n_imu):
        stamp = T0_NS + round(k * period_ns)
        j = min(max(k - pre, 0), len(traj.time_s) - 1)
        events.append((stamp + IMU_LATENCY_NS, 0, 'imu', (stamp, j)))
        if 0 <= k - pre < len(traj.time_s) and traj.leg_index[k - pre] >= 0:
            events.append((stamp + REFERENCE_LATENCY_NS, 1, 'ref', (stamp, j)))
    end_ns = T0_NS + round(n_imu * period_ns)
    n_motor = int((end_ns - T0_NS) / (MOTOR_PERIOD_S * 1e9))
    for k in range(n_motor):
        stamp = T0_NS + int(k * MOTOR_PERIOD_S * 1e9)
        events.append((stamp + 300_000, 2, 'motor', (stamp,)))
    events.sort(key=lambda e: (e[0], e[1]))

    imu.check(T0_NS, gyro[0], measured[0])
    counts = {'imu': 0, 'ref': 0, 'motor': 0}
    topics = {'imu': f'{NS}/imu/data_raw', 'ref': f'{NS}/imu/reference', 'motor': f'{NS}/motor/state'}
    # What the estimator node records at its start (core.run_config), so the replay reads its settings.
    spec_file = REPO / 'config' / 'sensors' / 'adis16400.yaml'
    config = EstimatorConfig(noise_model='static', imu_rate_hz=rate_hz, pair_memory_s=60.0, finish_grace_s=2.0,
                             run_id=f'synthetic-{duration_s:g}s', files={
                                 'plan': RecordedFile('synthetic',
                                                      yaml.safe_dump(plan_to_mapping(plan), sort_keys=False)),
                                 'sensor_spec': RecordedFile(str(spec_file), spec_file.read_text()),
                                 'truth': RecordedFile(str(truth_file), Path(truth_file).read_text())})
    string = ts.types['std_msgs/msg/String']
    with BagWriter(path, chunk_size_bytes=chunk_size_bytes, fsync=False) as writer:
        writer.add_topic(f'{NS}/calibration/config', 'std_msgs/msg/String', offered_qos=[LATCHED])
        writer.write(f'{NS}/calibration/config', T0_NS, bytes(ts.serialize_cdr(string(data=config.to_yaml()),
                                                                                'std_msgs/msg/String')))
        writer.add_topic(topics['imu'], IMU, offered_qos=[SENSOR_DATA])
        writer.add_topic(topics['ref'], IMU, offered_qos=[SENSOR_DATA])
        writer.add_topic(topics['motor'], MOTOR, offered_qos=[QosProfile(depth=50)])   # nodes.common.RELIABLE_QOS
        for receive_ns, _, kind, args in events:
            if kind == 'imu':
                stamp, j = args
                data = imu.bytes(stamp, gyro[j], measured[j])
            elif kind == 'ref':
                stamp, j = args
                data = ref.bytes(stamp, spin[j], reference[j])
            else:
                (stamp,) = args
                plan_time_s = (stamp - plan_t0_ns) / 1e9
                if stamp < T0_NS + START_DELAY_S * 1e9:
                    state, leg, omega = 0, 0, 0.0
                elif plan_time_s < 0:
                    state, leg, omega = 2, 0, 0.0
                elif plan_time_s >= plan.duration_s:
                    state, leg, omega = 3, len(plan.legs) - 1, 0.0
                else:
                    j = min(int(plan_time_s * rate_hz), len(traj.time_s) - 1)
                    leg_now = int(traj.leg_index[j])
                    state, leg = (1, leg_now) if leg_now >= 0 else (2, int(leg_for_input[j]) + 1)
                    omega = float(traj.omega_rad_s[j])
                data = _motor_bytes(ts, stamp, state=state, leg_index=leg, leg_name=plan.legs[leg].name,
                                    plan_time_s=max(plan_time_s, 0.0), omega_rad_s=omega)
            writer.write(topics[kind], receive_ns, data)
            counts[kind] += 1
    return {'counts': counts, 'plan_duration_s': plan.duration_s, 'span_s': (end_ns - T0_NS) / 1e9,
            'rate_hz': rate_hz, 'plan': plan}
