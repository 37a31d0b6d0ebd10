"""Check a test plan before anything moves: safety, predicted 1σ per parameter, observability.

    python -m calib_rig.plan_tool config/plans/default.yaml
    python -m calib_rig.plan_tool config/plans/default.yaml --shortest holds --write /tmp/fast.yaml
    python -m calib_rig.plan_tool config/plans/rig.yaml --site SITE --shortest speed --rig-terms

The prediction is the Cramér–Rao bound of the eq. 2.57 model over the plan's
idealised trajectory at the IMU rate (calib_rig.core.crb), with the sensor's
Appendix C noise σ; the target is a fraction (default a tenth) of each spec
tolerance. ``--shortest`` scales the holds (or the speeds) to the shortest
plan that still reaches the target.

Then the extended state (core.rig_model, crb.predict_extended): which rig terms the plan's data
determine with the 12, which it cannot separate from them at all (one line naming the plan file,
its legs and the terms: they enter as type-B terms from the rig file's tolerances), and the
combined uncertainty u_c each parameter will have, with the site's u(g) (``--site``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from calib_rig.core.cell_config import DEFAULT_SITE_FILE, CellConfig, build_cell_config
from calib_rig.core.crb import predict, predict_extended, ramp_time_s, shortest_plan
from calib_rig.core.errors import CalibRigError
from calib_rig.core.estimator import PriorSigma
from calib_rig.core.node_params import DEFAULT_PARAMS_FILE
from calib_rig.core.observability import analyse
from calib_rig.core.parameters import PARAMETER_NAMES, PARAMETER_UNITS
from calib_rig.core.plan import dump_plan
from calib_rig.core.rig_model import ALWAYS_TYPE_B, DEFAULT_RIG_DESCRIPTION, RIG_TERMS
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
    p.add_argument('--rig-terms', action='store_true',
                   help='--shortest judges the extended model\'s combined u_c (rig terms estimated, the type-B '
                        'rest, the site\'s g), not the 12-state σ')
    p.add_argument('--rig-tolerances', type=Path, default=DEFAULT_RIG_DESCRIPTION,
                   help='the rig\'s tolerances (default: config/rig/cell_rig.yaml)')
    p.add_argument('--site', type=Path, default=DEFAULT_SITE_FILE, help='the site: local g and its uncertainty')
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        # The same checks as the cell runner's: the plan against this spec's range and the table's limits.
        config = build_cell_config(plan_file=args.plan, sensor_spec_file=args.sensor, params_file=args.params,
                                   simulated=False, site_file=args.site, rig_tolerances_file=args.rig_tolerances)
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
    if config.rig_tolerances is not None:
        _print_extended(config, rate_hz=args.rate_hz, noise_sigma_mps2=sigma_noise, prior=prior)
    if args.shortest:
        extended = args.rig_terms and config.rig_tolerances is not None
        found = shortest_plan(plan, rate_hz=args.rate_hz, noise_sigma_mps2=sigma_noise, target_sigma=target,
                              knob=args.shortest, max_speed_rad_s=limit, prior_sigma=prior,
                              rig=config.rig_tolerances if extended else None,
                              gravity_uncertainty_mps2=config.site.gravity_uncertainty_mps2 if extended else None)
        ratio = found.judged_sigma / target
        status = 'reaches' if found.reached else 'does NOT reach'
        print(f'shortest by {args.shortest}{" (u_c of the extended model)" if extended else ""}: factor '
              f'{found.factor:.3g} -> {found.plan.duration_s:.1f} s, {status} the target (worst '
              f'{"u_c" if extended else "σ"}/target {np.max(ratio):.2f}, {PARAMETER_NAMES[int(np.argmax(ratio))]})')
        if args.write:
            dump_plan(found.plan, args.write)
            print(f'  written to {args.write}')
    return 0 if report.all_observable else 1


def _print_extended(config: CellConfig, *, rate_hz: float, noise_sigma_mps2: float, prior: PriorSigma) -> None:
    """The extended state's observability and the predicted budget (module doc)."""
    plan, spec, rig = config.plan, config.spec, config.rig_tolerances
    assert rig is not None
    extended = predict_extended(plan, rate_hz=rate_hz, noise_sigma_mps2=noise_sigma_mps2, rig=rig,
                                gravity_uncertainty_mps2=config.site.gravity_uncertainty_mps2, prior_sigma=prior)
    report = extended.observability
    estimated = extended.estimated_rig_terms
    inseparable = [t for t in RIG_TERMS if t not in ALWAYS_TYPE_B and not extended.separable[t]]
    weak = [t.name for t in extended.type_b if t.name not in inseparable and t.name not in ALWAYS_TYPE_B]
    turned = [leg.name for leg in plan.legs if leg.sensor_turned_180]
    determined = [t for t in estimated if extended.determined[t]]
    print(f'extended state (rig tolerances {rig.source}): rank {report.rank}/{report.n_parameters}; '
          f'estimated with the 12: {", ".join(estimated) or "no rig term"}'
          + (f'; sensor turned 180° in the block on {", ".join(turned)}' if turned else ''))
    print(f'  determined 10x below their tolerance: {", ".join(determined) or "none"}; the others stay near '
          'their prior (the tolerance), which the 12\'s u_A carries')
    if inseparable:
        # One line naming the plan's file and key: these rig terms are not observable with this plan.
        print(f'{plan.source}: legs: {", ".join(inseparable)} cannot be separated from the sensor parameters by '
              f'these mountings; they enter as type-B terms ({rig.source})')
    if weak:
        print(f'  separable, but estimating them would leave a sensor parameter undetermined (type-B): '
              f'{", ".join(weak)}')
    print(f'  always type-B: gravity_mps2 (site u = {config.site.gravity_uncertainty_mps2:.2g} m/s^2, '
          f'{config.site.how}), encoder_rate')
    print(f'  {"parameter":<12} {"u_A":>10} {"u_c":>10} {"U (k=2)":>10} {"tolerance":>10}  largest type-B term')
    contributions = extended.type_b_contributions
    for k, name in enumerate(PARAMETER_NAMES):
        j = int(np.argmax(contributions[k])) if contributions.shape[1] else -1
        largest = extended.type_b[j].name if j >= 0 else '-'
        print(f'  {name:<12} {extended.statistical_sigma[k]:10.3g} {extended.combined_sigma[k]:10.3g} '
              f'{2 * extended.combined_sigma[k]:10.3g} {spec.limits()[k]:10.3g}  {largest}')


if __name__ == '__main__':
    sys.exit(main())
