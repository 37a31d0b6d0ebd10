import numpy as np
import pytest

from calib_rig import plan_tool
from calib_rig.core.crb import predict, scale_speeds, shortest_plan
from calib_rig.core.plan import load_plan
from core_synthetic import NOISE_SIGMA_MPS2, PLANS


def test_crb_scales_with_rate_and_noise(default_plan):
    base = predict(default_plan, rate_hz=200.0, noise_sigma_mps2=NOISE_SIGMA_MPS2)
    faster = predict(default_plan, rate_hz=800.0, noise_sigma_mps2=NOISE_SIGMA_MPS2)
    noisier = predict(default_plan, rate_hz=200.0, noise_sigma_mps2=2 * NOISE_SIGMA_MPS2)
    # The prior is negligible here, so σ ∝ σ_noise / √N.
    np.testing.assert_allclose(faster.sigma, base.sigma / 2.0, rtol=1e-3)
    np.testing.assert_allclose(noisier.sigma, base.sigma * 2.0, rtol=1e-3)


def test_shortest_plan_by_holds_reaches_target_and_no_shorter(default_plan):
    base = predict(default_plan, rate_hz=200.0, noise_sigma_mps2=NOISE_SIGMA_MPS2)
    target = base.sigma * 0.8          # needs longer holds than the default's
    found = shortest_plan(default_plan, rate_hz=200.0, noise_sigma_mps2=NOISE_SIGMA_MPS2, target_sigma=target)
    assert found.reached and found.factor > 1.0
    assert np.all(found.prediction.sigma <= target)
    assert found.plan.duration_s > default_plan.duration_s
    slightly_less = shortest_plan(default_plan, rate_hz=200.0, noise_sigma_mps2=NOISE_SIGMA_MPS2,
                                  target_sigma=target, max_factor=found.factor * 0.99)
    assert not slightly_less.reached


def test_shortest_plan_by_speed(default_plan):
    target = np.r_[np.full(6, 3.4e-4), np.full(3, 1e-3), np.full(3, 0.049)]   # a tenth of the ADIS16400 tolerances
    found = shortest_plan(default_plan, rate_hz=200.0, noise_sigma_mps2=NOISE_SIGMA_MPS2, target_sigma=target,
                          knob='speed')
    assert found.reached and found.factor < 1.0 and found.plan.duration_s < default_plan.duration_s
    assert np.max(found.prediction.sigma / target) == pytest.approx(1.0, abs=0.01)
    assert scale_speeds(default_plan, factor=0.5).max_abs_omega_rad_s == pytest.approx(7.0)


def test_unobservable_plan_never_reaches_a_target(thesis_plan):
    found = shortest_plan(thesis_plan, rate_hz=200.0, noise_sigma_mps2=NOISE_SIGMA_MPS2,
                          target_sigma=np.full(12, 1e-2))
    assert not found.reached


def test_plan_tool_cli(tmp_path, capsys):
    argv = [str(PLANS / 'default.yaml'), '--shortest', 'speed', '--write', str(tmp_path / 'p.yaml')]
    assert plan_tool.main(argv) == 0
    out = capsys.readouterr().out
    assert 'rank 12/12' in out and 'shortest by speed' in out
    written = load_plan(tmp_path / 'p.yaml')
    assert written.duration_s < 137.0
    assert plan_tool.main([str(PLANS / 'thesis_single_mounting.yaml')]) == 1
    out = capsys.readouterr().out
    assert 'rank 9/12' in out and out.count('unobservable:') == 3
    assert plan_tool.main([str(tmp_path / 'missing.yaml')]) == 2


def test_shortest_plan_by_the_extended_u_c_is_longer_than_by_the_12_state_sigma():
    """With the rig terms the judged σ is u_c; the rig plan reaches spec/10 with a surveyed site, not without."""
    from pathlib import Path

    from calib_rig.core.rig_model import load_rig_description

    repo = Path(__file__).resolve().parents[2]
    plan = load_plan(repo / 'config/plans/rig.yaml')
    rig = load_rig_description()
    target = np.r_[np.full(6, 3.4e-4), np.full(3, 1e-3), np.full(3, 0.049)]
    by_sigma = shortest_plan(plan, rate_hz=200.0, noise_sigma_mps2=NOISE_SIGMA_MPS2, target_sigma=target, knob='speed')
    by_u_c = shortest_plan(plan, rate_hz=200.0, noise_sigma_mps2=NOISE_SIGMA_MPS2, target_sigma=target, knob='speed',
                           rig=rig, gravity_uncertainty_mps2=5e-4)
    assert by_sigma.extended is None and by_u_c.extended is not None
    assert by_u_c.reached and np.all(by_u_c.judged_sigma <= target)
    assert by_u_c.plan.duration_s > by_sigma.plan.duration_s
    # misalign_xy carries the block's rotation about its normal (type-B, no mounting separates it)
    assert np.argmax(by_u_c.judged_sigma / target) in (0, 2)
    unsurveyed = shortest_plan(plan, rate_hz=200.0, noise_sigma_mps2=NOISE_SIGMA_MPS2, target_sigma=target,
                               knob='speed', rig=rig, gravity_uncertainty_mps2=0.026)
    assert not unsurveyed.reached
    with pytest.raises(ValueError, match='gravity_uncertainty_mps2'):
        shortest_plan(plan, rate_hz=200.0, noise_sigma_mps2=NOISE_SIGMA_MPS2, target_sigma=target, rig=rig)
