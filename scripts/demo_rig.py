#!/usr/bin/env python3
"""Demo: the simulated rig on ptys, driven by the real drivers through pyserial.

Spins the table up (enable, ramp 1 rad/s² towards 5 rad/s) for a few seconds
and prints, for every 0.25 s window: the controller's reported ω (queried just
after the window, so it leads by α·0.175 s), ω from the encoder (M-method, eq. 3.1),
α (slope of those ω over the window), the reference acceleration in the
sensor frame from ω, α and the mounting (core.kinematics), and the mean
IMU reading over the same window. The difference is the injected sensor
error (config/truth/default.yaml: biases 0.1–0.3 m/s², scale 0.3–0.6 %) plus
noise σ/√N ≈ 0.11/√50 m/s².

    .venv/bin/python scripts/demo_rig.py [--seconds 6]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from calib_rig.core.kinematics import (  # noqa: E402
    m_method_omega_rad_s,
    max_safe_omega_rad_s,
    mounting_transform,
    sensor_frame_input_mps2,
    specific_force_table_frame_mps2,
    wrapped_count_difference,
)
from calib_rig.core.parameters import load_truth  # noqa: E402
from calib_rig.devices.encoder_driver import EncoderDriver  # noqa: E402
from calib_rig.devices.imu_driver import ImuDriver  # noqa: E402
from calib_rig.devices.imu_protocol import ACCEL_RANGE_MPS2  # noqa: E402
from calib_rig.devices.motor_driver import MotorDriver  # noqa: E402
from calib_rig.sim.config import load_rig_config  # noqa: E402
from calib_rig.sim.pty_server import RigPtyServer  # noqa: E402
from calib_rig.sim.rig import SimulatedRig  # noqa: E402

WINDOW_S = 0.25


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=6.0)
    parser.add_argument('--truth', type=Path, default=REPO / 'config/truth/default.yaml')
    args = parser.parse_args()

    config = load_rig_config(REPO / 'config/rig/sim_rig.yaml')
    geometry, period_s = config.geometry, config.encoder.sample_period_s
    transform = mounting_transform(phi_rad=geometry.mount.phi_rad, psi_rad=geometry.mount.psi_rad,
                                   theta_rad=geometry.mount.theta_rad)
    limit_rad_s = max_safe_omega_rad_s(radius_m=geometry.radius_m, sensor_range_mps2=ACCEL_RANGE_MPS2,
                                       table_rating_rad_s=config.motor.table_rating_rad_s)
    rig = SimulatedRig(config=config, truth=load_truth(args.truth), seed=1)
    print(f'rig: I = {config.table.inertia_kg_m2:.2f} kg·m², α_max = {config.max_alpha_rad_s2:.2f} rad/s², '
          f'r = {geometry.radius_m} m, safe ω ≤ {limit_rad_s:.1f} rad/s; truth {args.truth.name}')
    with RigPtyServer(rig) as server:
        ports = server.ports
        print(f'ports: {ports.as_dict()}')
        with MotorDriver(ports.motor, max_speed_rad_s=limit_rad_s, max_ramp_rad_s2=config.max_alpha_rad_s2) as motor, \
                EncoderDriver(ports.encoder, sample_period_s=period_s) as encoder, \
                ImuDriver(ports.imu, sample_rate_hz=config.imu.sample_rate_hz) as imu:
            motor.enable()
            motor.set_ramp(1.0)
            motor.set_speed(5.0)
            print(f'{"t_s":>5} {"ω_motor":>8} {"ω_enc":>7} {"α_enc":>6} | {"reference a (sensor) m/s²":^26} |'
                  f' {"measured a (IMU) m/s²":^26} | max|Δ|')
            enc_samples, imu_samples = [], []
            start = time.time()
            window_end = start + 2 * WINDOW_S  # the first window starts once both streams run
            while time.time() < start + args.seconds:
                enc_samples += encoder.read_samples(0.02)
                imu_samples += imu.read_samples(0.0)
                if time.time() < window_end + 0.05:  # let the window's last samples arrive
                    continue
                status = motor.query()  # also the host's keep-alive for the controller's watchdog
                lo = window_end - WINDOW_S
                enc = [s for s in enc_samples if lo - period_s <= s.stamp_s < window_end]
                acc = np.array([s.accel_mps2 for s in imu_samples if lo <= s.stamp_s < window_end])
                enc_samples = [s for s in enc_samples if s.stamp_s >= window_end - period_s]
                imu_samples = [s for s in imu_samples if s.stamp_s >= window_end]
                window_end += WINDOW_S
                if len(enc) < 3 or len(acc) == 0:
                    continue
                counts = np.array([s.position_counts for s in enc])
                omega = m_method_omega_rad_s(wrapped_count_difference(counts[1:], counts[:-1]),
                                             sample_period_s=period_s)
                stamps = np.array([s.stamp_s for s in enc[1:]])
                alpha = np.polyfit(stamps - stamps[0], omega, 1)[0]  # one-step α is ±Q_v/T_s = ±3 rad/s² noise
                reference = sensor_frame_input_mps2(
                    transform, specific_force_table_frame_mps2(omega, alpha, radius_m=geometry.radius_m)).mean(axis=0)
                measured = acc.mean(axis=0)
                print(f'{lo - start:5.2f} {status.omega_rad_s:8.3f} {omega.mean():7.3f} {alpha:6.2f} | '
                      + ' '.join(f'{v:8.3f}' for v in reference) + ' | '
                      + ' '.join(f'{v:8.3f}' for v in measured) + f' | {np.abs(measured - reference).max():.3f}')
            motor.stop()
        stats = server.port_stats()
        print('dropped frames: ' + ', '.join(f'{name} {s.frames_dropped_overrun}' for name, s in stats.items())
              + f'; encoder driver lost {encoder.stats.lost_frames}, imu driver lost {imu.stats.lost_frames}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
