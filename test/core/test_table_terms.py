"""core.table_terms: the table's tilt once from every block, each block's own against it, the files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib_rig.core.parameters import N_PARAMETERS
from calib_rig.core.rig_model import TILT_TERMS, estimate_extended
from calib_rig.core.shared_rig import estimate_shared
from calib_rig.core.table_terms import (
    BlockInformation,
    TableBlock,
    TableTermsError,
    chi2_survival_even_dof,
    estimate_table,
    load_block_information,
    save_block_information,
)
from test_shared_rig import PRIOR, RIG, SITE_U_MPS2, _plan, _sums_with_tilt

TILT_RAD, TILT_AZIMUTH_RAD = 1.2e-3, 0.7
AZIMUTHS_RAD = (0.0, 2.0, 4.0)


@pytest.fixture(scope='module')
def block_sums():
    plan = _plan('rig_fast')
    return [_sums_with_tilt(plan, azimuth_rad=az, tilt_rad=TILT_RAD, tilt_azimuth_rad=TILT_AZIMUTH_RAD)
            for az in AZIMUTHS_RAD]


def _information(sums, *, shift=None, site_u=SITE_U_MPS2):
    return BlockInformation(totals=sums.totals(), rig_shift=dict(shift or {}), sensor_prior_sigma=PRIOR,
                            gravity_uncertainty_mps2=site_u, rig_half_width=dict(RIG.half_width), run_complete=True)


def _blocks(block_sums, configured_rad=AZIMUTHS_RAD):
    return [TableBlock(sensor_id=f'sensor_{k + 1}', azimuth_rad=az, information=_information(s))
            for k, (s, az) in enumerate(zip(block_sums, configured_rad))]


def test_the_tilt_once_from_every_block_agrees_with_each_block_alone(block_sums):
    document = estimate_table(_blocks(block_sums), run_id='r1')
    tilt = document['tilt']
    truth = TILT_RAD * np.array([math.cos(TILT_AZIMUTH_RAD), math.sin(TILT_AZIMUTH_RAD)])
    value, sigma = np.array(tilt['value_rad']), np.array(tilt['statistical_rad'])
    assert np.all(np.abs(value - truth) < 0.2 * sigma), (value, truth, sigma)
    assert tilt['from_sensors'] == 3 and document['sensors'] == ['sensor_1', 'sensor_2', 'sensor_3']
    # three blocks' data: the common σ about 1/√3 of one block's
    one = np.array(tilt['per_sensor']['sensor_1']['sigma_rad'])
    assert np.all(np.abs(sigma / one - 1 / math.sqrt(3)) < 0.03), sigma / one
    consistency = tilt['consistency']
    assert consistency['consistent'] and consistency['dof'] == 4 and consistency['chi2'] < 0.1
    for sensor_id, entry in tilt['per_sensor'].items():
        assert abs(entry['direction_from_common_rad']) < 0.2 * entry['direction_sigma_rad'], sensor_id
        assert np.allclose(entry['table_frame_rad'], truth, atol=0.3 * float(np.max(entry['sigma_rad'])))
    for entry in document['sharing'].values():
        ratios = np.array(list(entry['u_c_shared_over_own'].values()))
        assert np.all(ratios <= 1.0 + 1e-9) and np.all(ratios > 0.95)
        assert 0.0 < entry['largest_gain']['u_c_lower_by'] < 0.05
    # one g for the whole table: the results' scale_z move together
    assert document['correlation_of_results']['sensor_1/sensor_2']['scale_z'] > 0.05


def test_a_wrong_azimuth_is_found_and_its_error_measured(block_sums):
    # sensor_2's block stands at 2.0 rad; the configuration says 2.6
    document = estimate_table(_blocks(block_sums, configured_rad=(0.0, 2.6, 4.0)))
    tilt = document['tilt']
    assert not tilt['consistency']['consistent'], tilt['consistency']
    directions = {k: v['direction_from_common_rad'] for k, v in tilt['per_sensor'].items()}
    # its own tilt, turned by the wrong angle, points +0.6 rad from the others' (≈ 2/3 of that from their mean)
    assert directions['sensor_2'] == pytest.approx(0.4, abs=0.1), directions
    assert directions['sensor_1'] < 0 and directions['sensor_3'] < 0


def test_a_shifted_block_is_estimate_extended_with_its_shift(block_sums):
    shift = {'time_offset_s': 2e-4}
    shared = estimate_shared([block_sums[0]], azimuths_rad=[0.0], rig=RIG, gravity_uncertainty_mps2=SITE_U_MPS2,
                             sensor_prior_sigma=PRIOR, rig_shifts=[shift])
    own = estimate_extended(block_sums[0], rig=RIG, gravity_uncertainty_mps2=SITE_U_MPS2, sensor_prior_sigma=PRIOR,
                            rig_shift=shift)
    assert 'time_offset_s' in own.names
    order = [shared.names.index(n if n in TILT_TERMS else f's0.{n}') for n in own.names]
    np.testing.assert_allclose(shared.state[order], own.state, rtol=1e-9, atol=1e-12)
    unshifted = estimate_extended(block_sums[0], rig=RIG, gravity_uncertainty_mps2=SITE_U_MPS2,
                                  sensor_prior_sigma=PRIOR)
    k = own.names.index('time_offset_s')
    assert abs(own.state[k] - unshifted.state[k]) > 1e-5     # the shift does move the result: the test can fail


def test_block_information_round_trips_and_a_bad_file_is_named(block_sums, tmp_path):
    block = _information(block_sums[0], shift={'time_offset_s': 1e-4})
    path = save_block_information(block, tmp_path / 'block_information.npz')
    back = load_block_information(path)
    np.testing.assert_array_equal(back.totals.gram, block.totals.gram)
    np.testing.assert_array_equal(back.totals.moment, block.totals.moment)
    np.testing.assert_array_equal(back.sensor_prior_sigma, PRIOR)
    assert back.totals.residual_sq == block.totals.residual_sq and back.totals.n_used == block.totals.n_used
    assert back.rig_shift == block.rig_shift and back.rig_half_width == block.rig_half_width
    assert back.settings() == block.settings() and back.run_complete
    with pytest.raises(TableTermsError, match='no such file'):
        load_block_information(tmp_path / 'missing.npz')
    garbled = tmp_path / 'garbled.npz'
    garbled.write_bytes(path.read_bytes()[:200])
    with pytest.raises(TableTermsError, match='garbled.npz: not a block information file'):
        load_block_information(garbled)
    assert len(back.sensor_prior_sigma) == N_PARAMETERS


@pytest.mark.parametrize('dof', [2, 4, 6])
def test_the_chi2_survival_is_scipys(dof):
    import scipy.stats
    for chi2 in (0.0, 0.5, 3.0, 14.0, 40.0):
        assert chi2_survival_even_dof(chi2, dof) == pytest.approx(float(scipy.stats.chi2.sf(chi2, dof)), rel=1e-12)
    with pytest.raises(ValueError, match='even'):
        chi2_survival_even_dof(1.0, 3)


def test_blocks_of_other_settings_or_too_few_are_refused(block_sums):
    blocks = _blocks(block_sums)
    with pytest.raises(TableTermsError, match='at least two sensors'):
        estimate_table(blocks[:1])
    other = TableBlock(sensor_id='sensor_9', azimuth_rad=1.0, information=_information(block_sums[1], site_u=1e-3))
    with pytest.raises(TableTermsError, match='sensor_9 was estimated with another rig file, site or prior'):
        estimate_table([blocks[0], other])
