"""Check a test plan before anything moves: safety, predicted 1σ per parameter, observability.

    python -m calib_rig.plan_tool config/plans/default.yaml
    python -m calib_rig.plan_tool config/plans/default.yaml --shortest holds --write /tmp/fast.yaml

The prediction is the Cramér–Rao bound of the eq. 2.57 model over the plan's
idealised trajectory at the IMU rate (calib_rig.core.crb), with the sensor's
Appendix C noise σ; the target is a fraction (default a tenth) of each spec
tolerance. ``--shortest`` scales the holds (or the speeds) to the shortest
plan that still reaches the target.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from calib_rig.core.cell_config import build_cell_config
from calib_rig.core.crb import predict, ramp_time_s, shortest_plan
from calib_rig.core.errors import CalibRigError
from calib_rig.core.estimator import PriorSigma
from calib_rig.core.node_params import DEFAULT_PARAMS_FILE
from calib_rig.core.observability import analyse
from calib_rig.core.parameters import PARAMETER_NAMES, PARAMETER_UNITS
from calib_rig.core.plan import dump_plan
from calib_rig.sim.config import load_rig_config

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SENSOR = REPO / 'config' / 'sensors' / 'adis16400.yaml'
DEFAULT_RIG = REPO / 'config' / 'rig' / 'sim_rig.yaml'


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='plan_tool', description=__doc__.split('\n\n')[0])
    p.add_argument('plan', type=Path)
    p.add_argument('--sensor', type=Path, default=DEFAULT_SENSOR, help='sensor spec YAML (default: ADIS16400)')
    p.add_argument('--params', type=Path, default=DEFAULT_PARAMS_FILE,
                   help='the cell\'s params file: the table\'s limits (default: config/cell.yaml, as the runner)')
    p.add_argument('--rate-hz', type=float, default=None,
                   help='IMU sample rate (default: the simulated IMU\'s, config/rig/sim_rig.yaml)')
    p.add_argument('--noise-sigma-mps2', type=float, default=None, help='per-sample σ (default: from the spec)')
    p.add_argument('--target-fraction', type=float, default=0.1, help='target 1σ as a fraction of the tolerance')
    p.add_argument('--shortest', choices=('holds', 'speed'), default=None,
                   help='find the shortest plan reaching the target by scaling the holds or the speeds')
    p.add_argument('--write', type=Path, default=None, help='write the --shortest plan here')
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        # The same checks as the cell runner's: the plan against this spec's range and the table's limits.
        config = build_cell_config(plan_file=args.plan, sensor_spec_file=args.sensor, params_file=args.params,
                                   simulated=False)
        if args.rate_hz is None:
            args.rate_hz = load_rig_config(DEFAULT_RIG).imu.sample_rate_hz
    except (CalibRigError, ValueError, OSError) as exc:
        print(f'plan_tool: {exc}', file=sys.stderr)
        return 2
    plan, spec, limits = config.plan, config.spec, config.limits
    limit = config.omega_limit_rad_s
    sigma_noise = args.noise_sigma_mps2 if args.noise_sigma_mps2 is not None else spec.noise_sigma_mps2
    target = args.target_fraction * spec.limits()
    prior = PriorSigma()

    remounts = len(plan.legs) - 1
    print(f'plan {plan.name} ({plan.source}): {len(plan.legs)} leg(s), {plan.duration_s:.1f} s '
          f'including {remounts} remount(s) of {plan.remount_s:g} s; ramps {ramp_time_s(plan):.1f} s')
    print(f'  top speed {plan.max_abs_omega_rad_s:.3g} rad/s of {limit:.4g} rad/s allowed '
          f'(r = {plan.radius_m} m, range {spec.range_mps2:.4g} m/s^2 x {limits.range_margin}, '
          f'table {limits.table_rating_rad_s:g} rad/s); peak centripetal '
          f'{plan.max_abs_omega_rad_s ** 2 * plan.radius_m:.4g} m/s^2')
    for leg in plan.legs:
        m = leg.mounting
        print(f'  leg {leg.name}: phi {m.phi_deg:.4g}, psi {m.psi_deg:.4g}, theta {m.theta_deg:.4g} deg; '
              f'{leg.duration_s:.1f} s, static {leg.static_hold_s:.1f} s')
    prediction = predict(plan, rate_hz=args.rate_hz, noise_sigma_mps2=sigma_noise, prior_sigma=prior)
    report = analyse(prediction.information_matrix, prior_covariance=prediction.prior_covariance, plan=plan,
                     rate_hz=args.rate_hz, noise_sigma_mps2=sigma_noise)
    print(f'observability: rank {report.rank}/12, condition number '
          f'{report.condition_number:.3g}' + ('' if report.all_observable else ' — NOT all parameters determined'))
    for d in report.directions:
        print(f'  unobservable: {d.text}')
    for line in report.advice:
        print(f'  advice: {line}')
    print(f'predicted 1σ at {args.rate_hz:g} Hz, noise σ {sigma_noise:.4g} m/s^2 ({prediction.n_samples} samples):')
    print(f'  {"parameter":<12} {"1σ":>10} {"target":>10} {"tolerance":>10}  unit')
    determined = report.determined
    for k, name in enumerate(PARAMETER_NAMES):
        flag = '' if determined[name] else '  undetermined'
        flag = flag or ('' if prediction.sigma[k] <= target[k] else '  above target')
        print(f'  {name:<12} {prediction.sigma[k]:10.3g} {target[k]:10.3g} {spec.limits()[k]:10.3g}  '
              f'{PARAMETER_UNITS[name]}{flag}')
    if args.shortest:
        found = shortest_plan(plan, rate_hz=args.rate_hz, noise_sigma_mps2=sigma_noise, target_sigma=target,
                              knob=args.shortest, max_speed_rad_s=limit, prior_sigma=prior)
        worst = np.max(found.prediction.sigma / target)
        status = 'reaches' if found.reached else 'does NOT reach'
        print(f'shortest by {args.shortest}: factor {found.factor:.3g} -> {found.plan.duration_s:.1f} s, '
              f'{status} the target (worst σ/target {worst:.2f})')
        if args.write:
            dump_plan(found.plan, args.write)
            print(f'  written to {args.write}')
    return 0 if report.all_observable else 1


if __name__ == '__main__':
    sys.exit(main())
