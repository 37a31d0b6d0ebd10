"""The pair collector tags pairs with the leg running at their stamp and keeps them for the result."""

from calib_rig.core.collector import STATE_DONE, STATE_RUNNING, PairCollector

MS = 1_000_000
REMOUNT = 2


def test_pairs_are_tagged_with_the_leg_running_at_their_stamp():
    collector = PairCollector(imu_rate_hz=100.0, pair_memory_s=60.0)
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
    # 50 and 250 ms at 100 Hz: a step of 20 samples, 19 lost, the sample after the gap in leg 1's RUNNING.
    assert collector.rejected(saturated=2) == {'unpaired_measured': 0, 'unpaired_reference': 0,
                                               'out_of_order': 0, 'duplicate': 0, 'evicted': 0, 'saturated': 2,
                                               'imu_samples_lost': 19, 'imu_samples_lost_in_legs': 19,
                                               'leg_samples_without_reference': 0,
                                               'leg_samples_after_last_reference': 0, 'leg_end_guard': 0}


def test_legs_come_from_every_motor_state_however_late_the_states_arrive():
    """A REMOUNT/RUNNING heard after the pairs of the new leg: the pairs are still tagged by their stamp."""
    collector = PairCollector(imu_rate_hz=100.0, pair_memory_s=60.0)
    collector.add_motor_state(stamp_ns=0, state=STATE_RUNNING, leg_index=0)
    for stamp_ms in range(0, 400, 10):
        collector.add_measured(stamp_ms * MS, (0.0, 0.0, 9.8))
        if not 100 <= stamp_ms < 200:   # no reference during the remount
            collector.keep(collector.add_reference(stamp_ms * MS, (0.0, 0.0, 9.8), (0.0, 0.0, 1.0)))
    collector.add_motor_state(stamp_ns=100 * MS, state=REMOUNT, leg_index=1)
    collector.add_motor_state(stamp_ns=200 * MS, state=STATE_RUNNING, leg_index=1)
    collector.pairer.flush()
    assert collector.samples().leg_index.tolist() == [0] * 10 + [1] * 20
    losses = collector.losses()
    assert losses == {'imu_samples_lost': 0, 'imu_samples_lost_in_legs': 0, 'leg_samples_without_reference': 0,
                      'leg_samples_after_last_reference': 0}


def test_losses_inside_legs_are_told_from_pauses_outside_them():
    collector = PairCollector(imu_rate_hz=100.0, pair_memory_s=60.0)
    collector.add_motor_state(stamp_ns=0, state=STATE_RUNNING, leg_index=0)
    collector.add_motor_state(stamp_ns=1000 * MS, state=STATE_DONE, leg_index=0)
    stamps_ms = [s for s in range(0, 1500, 10) if s not in (300, 310, 1200, 1210, 1220)]
    for stamp_ms in stamps_ms:
        collector.add_measured(stamp_ms * MS, (0.0, 0.0, 9.8))
        if stamp_ms < 1000 and stamp_ms != 500:    # the reference of 500 ms lost
            pair = collector.add_reference(stamp_ms * MS, (0.0, 0.0, 9.8), (0.0, 0.0, 1.0))
            if pair is not None:
                collector.keep(pair)
    collector.pairer.flush()
    assert collector.losses() == {'imu_samples_lost': 5, 'imu_samples_lost_in_legs': 2,
                                  'leg_samples_without_reference': 1, 'leg_samples_after_last_reference': 0}


def test_leg_samples_past_the_last_reference_are_counted_apart_and_said_only_of_a_complete_run():
    """A recording cut mid-leg: its last IMU samples have no reference because the references ended first."""
    from calib_rig.core.calibration import loss_reasons
    collector = PairCollector(imu_rate_hz=100.0, pair_memory_s=60.0)
    collector.add_motor_state(stamp_ns=0, state=STATE_RUNNING, leg_index=0)
    for stamp_ms in range(0, 500, 10):
        collector.add_measured(stamp_ms * MS, (0.0, 0.0, 9.8))
        if stamp_ms < 470 and stamp_ms != 200:    # the reference of 200 ms lost; the cut after 460 ms
            collector.keep(collector.add_reference(stamp_ms * MS, (0.0, 0.0, 9.8), (0.0, 0.0, 1.0)))
    collector.pairer.flush()
    losses = collector.losses()
    assert losses['leg_samples_without_reference'] == 1 and losses['leg_samples_after_last_reference'] == 3
    complete = loss_reasons(losses, run_complete=True)
    assert len(complete) == 2 and complete[1].startswith('3 IMU samples of running legs came after the last reference')
    assert loss_reasons(losses, run_complete=False) == complete[:1]


def test_losses_are_said_in_the_verdict_reasons_and_nothing_lost_says_nothing():
    from calib_rig.core.calibration import loss_reasons
    assert loss_reasons({'unpaired_measured': 900, 'imu_samples_lost_in_legs': 0, 'saturated': 3}) == ()
    assert loss_reasons(None) == ()
    reasons = loss_reasons({'imu_samples_lost_in_legs': 12, 'unpaired_reference': 2, 'evicted': 0})
    assert len(reasons) == 2 and reasons[0].startswith('12 IMU samples of running legs were lost')
    assert reasons[1].startswith('2 references lost their IMU sample')


def test_pairs_close_before_the_end_of_their_leg_are_left_out_and_counted():
    """leg_end_guard_s: pairs within it of the REMOUNT or DONE that ends their leg's RUNNING are not handed out."""
    def collect(guard_s):
        collector = PairCollector(imu_rate_hz=100.0, pair_memory_s=60.0, leg_end_guard_s=guard_s)
        collector.add_motor_state(stamp_ns=0, state=STATE_RUNNING, leg_index=0)
        collector.add_motor_state(stamp_ns=1000 * MS, state=REMOUNT, leg_index=1)
        collector.add_motor_state(stamp_ns=2000 * MS, state=STATE_RUNNING, leg_index=1)
        for stamp_ms in [*range(0, 1000, 10), *range(2000, 3000, 10)]:
            collector.add_measured(stamp_ms * MS, (0.0, 0.0, 9.8))
            collector.keep(collector.add_reference(stamp_ms * MS, (0.0, 0.0, 9.8), (0.0, 0.0, 1.0)))
        return collector
    unguarded, guarded = collect(0.0), collect(0.25)
    assert len(unguarded.samples()) == 200 and unguarded.rejected(saturated=0)['leg_end_guard'] == 0
    stamps = guarded.samples().stamp_ns.tolist()
    # Leg 0's last 0.25 s (760 ... 990 ms) are out; leg 1 has no end yet (the run goes on), so none of it.
    assert stamps == [s * MS for s in [*range(0, 760, 10), *range(2000, 3000, 10)]]
    assert guarded.rejected(saturated=0)['leg_end_guard'] == 24
    guarded.add_motor_state(stamp_ns=3000 * MS, state=STATE_DONE, leg_index=1)
    # Now leg 1 has ended too: its last 0.25 s (2760 ... 2990 ms) are out as well.
    after_done = [s for s in stamps if s <= 2750 * MS]
    assert guarded.samples().stamp_ns.tolist() == after_done and guarded.rejected(saturated=0)['leg_end_guard'] == 48
    # take() hands out the same pairs, and the count stays when the pairs it took are forgotten.
    assert guarded.take().stamp_ns.tolist() == after_done
    assert len(guarded) == 0 and guarded.rejected(saturated=0)['leg_end_guard'] == 48
