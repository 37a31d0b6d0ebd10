"""Exact-stamp pairing: a merge of two sorted streams that needs no clock and no arrival order."""

import random

import pytest

from calib_rig.core.pairing import StampPairer

MS = 1_000_000


def test_pairs_exact_stamps_in_either_arrival_order():
    pairer = StampPairer(max_waiting=100)
    assert pairer.add_measured(10 * MS, 'z10') is None
    pair = pairer.add_reference(10 * MS, 'a10')
    assert (pair.stamp_ns, pair.measured, pair.reference) == (10 * MS, 'z10', 'a10')
    assert pairer.add_reference(20 * MS, 'a20') is None
    assert pairer.add_measured(20 * MS, 'z20').reference == 'a20'
    assert pairer.stats.pairs == 2 and pairer.stats.rejected == 0 and pairer.waiting == (0, 0)


def test_a_sample_is_unpaired_once_the_other_stream_is_past_it_however_late_that_is():
    pairer = StampPairer(max_waiting=1000)
    for k in range(5):  # IMU samples during a remount: no reference is made for them
        pairer.add_measured(k * 10 * MS, f'z{k}')
    pairer.add_measured(200 * MS, 'z20')
    assert pairer.stats.unpaired_measured == 0 and pairer.waiting == (6, 0)   # nothing says so yet
    assert pairer.add_reference(200 * MS, 'a20').measured == 'z20'
    assert pairer.stats.unpaired_measured == 5
    assert list(pairer.unpaired_measured_stamps_ns) == [k * 10 * MS for k in range(5)]
    pairer.add_reference(300 * MS, 'a30')     # its IMU sample is lost on the way ...
    pairer.add_measured(310 * MS, 'z31')      # ... as the measured stream, past it, shows
    assert pairer.stats.unpaired_reference == 1 and pairer.stats.pairs == 1
    pairer.flush()
    assert pairer.stats.unpaired_measured == 6 and pairer.waiting == (0, 0)


def test_out_of_order_and_duplicates_are_dropped_so_the_merge_stays_sorted():
    pairer = StampPairer(max_waiting=1000)
    pairer.add_measured(30 * MS, 'z30')
    pairer.add_measured(20 * MS, 'z20')          # older than its stream's newest
    pairer.add_measured(30 * MS, 'z30 again')    # the same stamp again
    assert pairer.add_reference(30 * MS, 'a30') is not None
    assert pairer.add_reference(20 * MS, 'a20') is None
    assert pairer.stats.out_of_order == 2 and pairer.stats.duplicate == 1 and pairer.stats.pairs == 1


def test_the_memory_bound_gives_up_the_oldest_and_says_so():
    pairer = StampPairer(max_waiting=3)
    for k in range(5):
        pairer.add_measured(k * MS, k)
    assert pairer.waiting == (3, 0) and pairer.stats.evicted == 2
    assert pairer.add_reference(2 * MS, 'a2').measured == 2
    with pytest.raises(ValueError, match='max_waiting'):
        StampPairer(max_waiting=0)


def _interleave(rng: random.Random, measured: list, reference: list, *, lag: int) -> list:
    """Both streams in their own order, merged at random with the references up to ``lag`` behind."""
    out, i, j = [], 0, 0
    while i < len(measured) or j < len(reference):
        take_reference = j < len(reference) and (i == len(measured) or (j < i + lag and rng.random() < 0.5)
                                                 or j + lag < i)
        if take_reference:
            out.append(('r', reference[j]))
            j += 1
        else:
            out.append(('m', measured[i]))
            i += 1
    return out


@pytest.mark.parametrize('lag', [0, 5, 400, 5000])
def test_any_interleaving_gives_the_same_pairs_and_counts(lag):
    """The live estimator hears the streams interleaved as the load has it, the replay in bag order."""
    rng = random.Random(11 + lag)
    stamps = [k * 1_220_703 for k in range(3000)]   # 819.2 Hz
    measured = [s for s in stamps if rng.random() > 0.01]                 # 1 % lost on the way
    reference = [s for s in stamps if (s // 500_000_000) % 3 != 1 and rng.random() > 0.01]   # gaps: remounts
    outcomes = []
    for order in (_interleave(rng, measured, reference, lag=0), _interleave(rng, measured, reference, lag=lag)):
        pairer = StampPairer(max_waiting=10_000)
        pairs = []
        for kind, stamp in order:
            pair = pairer.add_measured(stamp, stamp) if kind == 'm' else pairer.add_reference(stamp, stamp)
            if pair is not None:
                pairs.append(pair.stamp_ns)
        pairer.flush()
        outcomes.append((pairs, pairer.stats))
    (pairs_a, stats_a), (pairs_b, stats_b) = outcomes
    assert pairs_a == pairs_b == sorted(set(measured) & set(reference))
    assert stats_a == stats_b
    assert stats_a.unpaired_reference == len(set(reference) - set(measured))
    assert stats_a.unpaired_measured == len(set(measured) - set(reference))
