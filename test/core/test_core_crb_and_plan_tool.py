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
