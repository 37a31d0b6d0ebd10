import numpy as np
import pytest
import yaml

from calib_rig.core.errors import ParameterFileError
from calib_rig.core.spec import Verdict, judge, judge_parameter, load_spec, overall_verdict
from core_synthetic import SENSORS


def test_adis16400_spec(adis_spec):
    assert adis_spec.range_mps2 == pytest.approx(18 * 9.80665, rel=1e-6)
    assert adis_spec.limit('bias_y') == pytest.approx(0.05 * 9.80665)
    assert adis_spec.limit('scale_z') == 0.01 and adis_spec.limit('misalign_zx') == 0.0034
    assert adis_spec.noise_sigma_mps2 == pytest.approx(0.1127, rel=1e-3)


@pytest.mark.parametrize('deviation, sigma, expected', [
    (0.0020, 0.0005, Verdict.PASS),          # [0.0010, 0.0030] inside ±0.0034
    (-0.0020, 0.0006, Verdict.PASS),         # [−0.0032, −0.0008]
    (0.0050, 0.0005, Verdict.FAIL),          # [0.0040, 0.0060] beyond +0.0034
    (-0.0050, 0.0005, Verdict.FAIL),
    (0.0030, 0.0005, Verdict.INCONCLUSIVE),  # [0.0020, 0.0040] straddles +0.0034
    (0.0040, 0.0005, Verdict.INCONCLUSIVE),  # [0.0030, 0.0050] straddles too
    (0.0, 0.01, Verdict.INCONCLUSIVE),       # σ too large to say anything
])
def test_parameter_rule(deviation, sigma, expected):
    assert judge_parameter(deviation=deviation, sigma=sigma, limit=0.0034) is expected
    assert judge_parameter(deviation=deviation, sigma=sigma, limit=0.0034, observable=False) is Verdict.NOT_OBSERVABLE


def _state(bias_x=0.3, scale_y=1.004, misalign_xz=0.001):
    state = np.array([0.001, misalign_xz, -0.001, 0.002, 0.0, -0.002, 1.002, scale_y, 0.997, bias_x, -0.2, 0.1])
    return state


def test_overall_verdicts(adis_spec):
    sigma = np.r_[np.full(6, 1e-4), np.full(3, 1e-4), np.full(3, 1e-3)]
    everything = [True] * 12
    assert judge(state=_state(), sigma=sigma, observable=everything, spec=adis_spec).overall is Verdict.PASS
    failed = judge(state=_state(bias_x=0.8), sigma=sigma, observable=everything, spec=adis_spec)
    assert failed.overall is Verdict.FAIL and failed.by_name()['bias_x'].verdict is Verdict.FAIL
    unsure = judge(state=_state(scale_y=1.0099), sigma=sigma, observable=everything, spec=adis_spec)
    assert unsure.overall is Verdict.INCONCLUSIVE and unsure.by_name()['scale_y'].verdict is Verdict.INCONCLUSIVE
    partly = [True] * 9 + [False] * 3
    hidden = judge(state=_state(), sigma=sigma, observable=partly, spec=adis_spec)
    assert hidden.overall is Verdict.NOT_OBSERVABLE
    assert hidden.by_name()['bias_z'].value is None and hidden.by_name()['bias_z'].sigma is None
    # A failure among the observable ones is still a failure.
    assert judge(state=_state(misalign_xz=0.01), sigma=sigma, observable=partly, spec=adis_spec).overall is Verdict.FAIL
    # Even an absurd value of an unobservable parameter is not judged.
    assert judge(state=_state(bias_x=50.0), sigma=sigma, observable=[True] * 6 + [True] * 3 + [False, True, True],
                 spec=adis_spec).by_name()['bias_x'].verdict is Verdict.NOT_OBSERVABLE


def test_overall_rule_order():
    assert overall_verdict([Verdict.PASS] * 12) is Verdict.PASS
    assert overall_verdict([Verdict.PASS] * 11 + [Verdict.INCONCLUSIVE]) is Verdict.INCONCLUSIVE
    assert overall_verdict([Verdict.INCONCLUSIVE, Verdict.NOT_OBSERVABLE]) is Verdict.NOT_OBSERVABLE
    assert overall_verdict([Verdict.NOT_OBSERVABLE, Verdict.FAIL]) is Verdict.FAIL


def test_spec_file_errors(tmp_path):
    good = yaml.safe_load((SENSORS / 'adis16400.yaml').read_text())
    for change, words in [(lambda d: d.update(colour=1), 'unknown key colour'),
                          (lambda d: d['tolerances'].pop('scale'), 'missing key tolerances.scale'),
                          (lambda d: d['noise'].update(bandwidth_hz='wide'), 'noise.bandwidth_hz')]:
        document = yaml.safe_load(yaml.safe_dump(good))
        change(document)
        path = tmp_path / 'spec.yaml'
        path.write_text(yaml.safe_dump(document))
        with pytest.raises(ParameterFileError, match=words):
            load_spec(path)
