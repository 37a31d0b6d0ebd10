"""Exact-stamp pairing: pairs what matches, counts and drops what does not."""

from calib_rig.core.pairing import StampPairer

MS = 1_000_000


def test_pairs_exact_stamps_in_either_arrival_order():
    pairer = StampPairer(timeout_ns=100 * MS)
    assert pairer.add_measured(10 * MS, 'z10') is None
    pair = pairer.add_reference(10 * MS, 'a10')
    assert (pair.stamp_ns, pair.measured, pair.reference) == (10 * MS, 'z10', 'a10')
    assert pairer.add_reference(20 * MS, 'a20') is None
    assert pairer.add_measured(20 * MS, 'z20').reference == 'a20'
    assert pairer.stats.pairs == 2 and pairer.stats.rejected == 0 and pairer.waiting == (0, 0)


def test_gap_expires_unmatched_samples_and_counts_them():
    pairer = StampPairer(timeout_ns=50 * MS)
    for k in range(5):  # IMU samples during a remount: no reference ever comes
        pairer.add_measured(k * 10 * MS, f'z{k}')
    pairer.add_measured(200 * MS, 'z20')
    assert pairer.stats.expired_measured == 5
    assert pairer.add_reference(200 * MS, 'a20').measured == 'z20'
    pairer.add_reference(300 * MS, 'a30')
    pairer.flush()
    assert pairer.stats.expired_reference == 1 and pairer.stats.pairs == 1


def test_out_of_order_and_duplicates_are_rejected():
    pairer = StampPairer(timeout_ns=1000 * MS)
    pairer.add_measured(30 * MS, 'z30')
    pairer.add_measured(20 * MS, 'z20')
    pairer.add_measured(20 * MS, 'z20 again')
    assert pairer.add_reference(30 * MS, 'a30') is not None
    assert pairer.add_reference(20 * MS, 'a20') is None  # older than a pair already emitted
    assert pairer.stats.out_of_order == 1 and pairer.stats.duplicate == 1 and pairer.stats.pairs == 1
