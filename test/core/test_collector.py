"""The pair collector tags pairs with the leg running at their stamp and keeps them for the result."""

from calib_rig.core.collector import STATE_DONE, STATE_RUNNING, PairCollector

MS = 1_000_000
REMOUNT = 2


def test_pairs_are_tagged_with_the_leg_running_at_their_stamp():
    collector = PairCollector(pair_timeout_s=1.0)
    collector.add_motor_state(stamp_ns=0, state=STATE_RUNNING, leg_index=0)
    collector.add_motor_state(stamp_ns=100 * MS, state=REMOUNT, leg_index=1)
    collector.add_motor_state(stamp_ns=200 * MS, state=STATE_RUNNING, leg_index=1)
    collector.add_motor_state(stamp_ns=300 * MS, state=STATE_DONE, leg_index=1)
    for stamp_ms, omega in ((50, 0.0), (250, 3.0)):
        collector.add_measured(stamp_ms * MS, (1.0, 2.0, 3.0))
        pair = collector.add_reference(stamp_ms * MS, (1.1, 2.1, 3.1), (0.0, 0.0, omega))
        collector.keep(pair)
    samples = collector.samples()
    assert samples.leg_index.tolist() == [0, 1]
    assert samples.table_omega_rad_s.tolist() == [0.0, 3.0]
    assert samples.at_rest.tolist() == [True, False]
    assert samples.reference_mps2[1].tolist() == [1.1, 2.1, 3.1]
    assert collector.done_stamp_ns == 300 * MS
    assert collector.rejected(saturated=2) == {'expired_measured': 0, 'expired_reference': 0,
                                               'out_of_order': 0, 'duplicate': 0, 'saturated': 2}
