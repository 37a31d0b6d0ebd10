"""Turn the cell's three streams into the run's paired samples: the live node and the replay share it.

Inputs, in arrival order: measured samples (imu/data_raw), reference samples
(imu/reference, same stamps, with the table's spin in the sensor frame) and
motor states (which leg is running since when). Out: the pairs the filter
uses, each tagged with its leg, plus the count of what could not be paired
and of what was lost on the way.

Nothing here depends on the order in which the three streams interleave
(core.pairing merges by stamp; a pair's leg is looked up from the motor
states when the pairs are handed out, not when the pair is made), so the
offline replay, feeding the bag's messages through this same class, rebuilds
exactly the pairs the live estimator used from the same messages, whatever
the load or the transport of the live run.

Losses are found from the stamps: the IMU's samples are stamped on a regular
grid (devices.framing.SampleClock), so a step of more than 1.5 periods in the
measured stream is that many samples lost before this subscriber, and a
measured sample of a running leg without a reference is one the calibration
lost (an encoder gap, the reference model behind, or the reference lost).
"""

from __future__ import annotations

import bisect
import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from calib_rig.core.calibration import PairedSamples
from calib_rig.core.pairing import Pair, StampPairer
from calib_rig.core.plan_runner import RunState

STATE_RUNNING = int(RunState.RUNNING)
STATE_DONE = int(RunState.DONE)

# A step in the measured stamps longer than this many IMU periods is a gap (the clock's slew is ≤ 200 ppm).
GAP_PERIODS = 1.5


class ReferenceSample(NamedTuple):  # NamedTuple for speed, as core.pairing.Pair
    accel_mps2: tuple[float, float, float]
    table_omega_rad_s: float


# A pair as the pairer below makes them: the measured acceleration and its ReferenceSample.
CollectedPair = Pair[tuple[float, float, float], ReferenceSample]


def imu_ended_reason(*, newest_measured_ns: int | None, done_stamp_ns: int | None) -> str:
    """Why a run whose plan completed is still not complete for its sensor ('' if it is).

    The IMU stream must reach past the plan's end (the DONE state's stamp): a stream that ended
    before it (one sensor of several gone silent, the table running on for the others) left part
    of the plan without data, so the result is the pairs of an aborted run, never a PASS. The live
    estimator and the replay judge by this one rule.
    """
    if done_stamp_ns is None or (newest_measured_ns is not None and newest_measured_ns > done_stamp_ns):
        return ''
    last = ('no IMU sample was ever heard' if newest_measured_ns is None else
            f'its last IMU sample is stamped {(done_stamp_ns - newest_measured_ns) * 1e-9:.1f} s before the plan '
            'completed')
    return f'the IMU stream ended before the plan did ({last}): this sensor\'s run was aborted'


class PairCollector:
    """Pairs by stamp (core.pairing), tags each pair with its leg, keeps what was used.

    ``pair_memory_s``: the most a stream waits for the other, in seconds of samples at
    ``imu_rate_hz`` (a bound on memory, not a timeout: within it nothing is given up).

    ``leg_end_guard_s``: the pairs stamped within this of the end of their leg's RUNNING (the REMOUNT,
    DONE or FAULT stamped after them) are left out of what samples() and take() hand out, and
    counted (``leg_end_guard``). A leg ends at rest, so little is lost (0.25 s of rest per leg),
    and a sample taken after the mounting changed cannot reach the result with the old leg's
    reference, however the motor node's stamps and the drivers' compare at that moment (a 200 Hz
    run under load once had 20 samples of the new mounting stamped ~95 ms before the REMOUNT
    state: 40σ errors, a FAIL; the cause was not found). The live filter's ErrorState is not guarded.
    """

    def __init__(self, *, imu_rate_hz: float, pair_memory_s: float, leg_end_guard_s: float = 0.0):
        if not (math.isfinite(imu_rate_hz) and imu_rate_hz > 0):
            raise ValueError(f'imu_rate_hz must be a positive number, not {imu_rate_hz!r}')
        if not (math.isfinite(pair_memory_s) and pair_memory_s > 0):
            raise ValueError(f'pair_memory_s must be a positive number, not {pair_memory_s!r}')
        if not (math.isfinite(leg_end_guard_s) and leg_end_guard_s >= 0):
            raise ValueError(f'leg_end_guard_s must be a number >= 0, not {leg_end_guard_s!r}')
        self._guard_ns = int(round(leg_end_guard_s * 1e9))
        self._guarded_taken = 0     # pairs take() left out so far
        self.pairer: StampPairer[tuple[float, float, float], ReferenceSample] = StampPairer(
            max_waiting=max(1, math.ceil(pair_memory_s * imu_rate_hz)))
        self._gap_ns = GAP_PERIODS * 1e9 / imu_rate_hz
        self._period_ns = 1e9 / imu_rate_hz
        # Every change of (state, leg) the motor node reported, in stamp order.
        self._state_stamps_ns: list[int] = []
        self._states: list[tuple[int, int]] = []
        self.done_stamp_ns: int | None = None
        self._last_measured_ns: int | None = None
        self._gaps: list[tuple[int, int]] = []     # (stamp of the sample after the gap, samples missing)
        self.stamps_ns: list[int] = []
        self.measured_mps2: list[tuple[float, float, float]] = []
        self.reference_mps2: list[tuple[float, float, float]] = []
        self.table_omega_rad_s: list[float] = []

    def add_motor_state(self, *, stamp_ns: int, state: int, leg_index: int) -> None:
        key = (int(state), int(leg_index))
        if (not self._states or self._states[-1] != key) and (
                not self._state_stamps_ns or stamp_ns >= self._state_stamps_ns[-1]):
            self._state_stamps_ns.append(stamp_ns)
            self._states.append(key)
        if state == STATE_DONE and self.done_stamp_ns is None:
            self.done_stamp_ns = stamp_ns

    def add_measured(self, stamp_ns: int, accel_mps2: tuple[float, float, float]) -> CollectedPair | None:
        last = self._last_measured_ns
        if last is not None and stamp_ns - last > self._gap_ns:
            self._gaps.append((stamp_ns, int(round((stamp_ns - last) / self._period_ns)) - 1))
        if last is None or stamp_ns > last:
            self._last_measured_ns = stamp_ns
        return self.pairer.add_measured(stamp_ns, accel_mps2)

    def add_reference(self, stamp_ns: int, accel_mps2: tuple[float, float, float],
                      angular_velocity_rad_s: tuple[float, float, float]) -> CollectedPair | None:
        wx, wy, wz = angular_velocity_rad_s
        return self.pairer.add_reference(stamp_ns, ReferenceSample(accel_mps2, math.sqrt(wx * wx + wy * wy + wz * wz)))

    def _state_at(self, stamp_ns: int) -> tuple[int, int] | None:
        k = bisect.bisect_right(self._state_stamps_ns, stamp_ns) - 1
        return self._states[k] if k >= 0 else None

    def leg_at(self, stamp_ns: int) -> int:
        """The leg mounted at this stamp: the last one that ran at or before it (0 before any)."""
        return int(self.legs_at(np.array([stamp_ns], dtype=np.int64))[0])

    def legs_at(self, stamps_ns: npt.ArrayLike) -> npt.NDArray[np.int64]:
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        starts = [(s, leg) for s, (state, leg) in zip(self._state_stamps_ns, self._states) if state == STATE_RUNNING]
        if not starts:
            return np.zeros(len(stamps), dtype=np.int64)
        start_ns = np.array([s for s, _ in starts], dtype=np.int64)
        legs = np.array([leg for _, leg in starts], dtype=np.int64)
        k = np.searchsorted(start_ns, stamps, side='right') - 1
        return np.where(k >= 0, legs[np.maximum(k, 0)], 0)

    def running_at(self, stamps_ns: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Whether a leg was RUNNING at each stamp (by the motor states received)."""
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        if not self._states:
            return np.zeros(len(stamps), dtype=bool)
        k = np.searchsorted(np.asarray(self._state_stamps_ns, dtype=np.int64), stamps, side='right') - 1
        running = np.array([state == STATE_RUNNING for state, _ in self._states], dtype=bool)
        return np.asarray((k >= 0) & running[np.maximum(k, 0)], dtype=bool)

    def keep(self, pair: CollectedPair) -> None:
        """Record a pair for the final result (saturated ones too: the batch filter skips and counts them)."""
        self.stamps_ns.append(pair.stamp_ns)
        self.measured_mps2.append(pair.measured)
        self.reference_mps2.append(pair.reference.accel_mps2)
        self.table_omega_rad_s.append(pair.reference.table_omega_rad_s)

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def near_leg_end(self, stamps_ns: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Whether each stamp lies in a RUNNING interval within leg_end_guard_s of the change that ends it."""
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        if self._guard_ns == 0 or len(self._states) < 2:
            return np.zeros(len(stamps), dtype=bool)
        changes = np.asarray(self._state_stamps_ns, dtype=np.int64)
        k = np.searchsorted(changes, stamps, side='right') - 1
        running = np.array([state == STATE_RUNNING for state, _ in self._states], dtype=bool)
        ended = (k >= 0) & (k + 1 < len(changes))
        end_ns = changes[np.minimum(k + 1, len(changes) - 1)]
        return np.asarray(ended & running[np.maximum(k, 0)] & (stamps > end_ns - self._guard_ns), dtype=bool)

    def samples(self) -> PairedSamples:
        """The pairs kept, each with its leg from every motor state received so far; the leg ends guarded."""
        keep = ~self.near_leg_end(self.stamps_ns)
        if keep.all():
            return PairedSamples.from_lists(stamp_ns=self.stamps_ns, measured_mps2=self.measured_mps2,
                                            reference_mps2=self.reference_mps2,
                                            table_omega_rad_s=self.table_omega_rad_s,
                                            leg_index=self.legs_at(self.stamps_ns))
        index = np.flatnonzero(keep)
        stamps = [self.stamps_ns[i] for i in index]
        return PairedSamples.from_lists(stamp_ns=stamps, measured_mps2=[self.measured_mps2[i] for i in index],
                                        reference_mps2=[self.reference_mps2[i] for i in index],
                                        table_omega_rad_s=[self.table_omega_rad_s[i] for i in index],
                                        leg_index=self.legs_at(stamps))

    def take(self) -> PairedSamples:
        """The pairs kept since the last take, forgotten here: the replay streams a long run in pieces.

        Their legs come from the motor states received so far: the replay feeds the bag's motor
        states first, so that a piece handed out early is tagged as the live node's final result is.
        """
        samples = self.samples()
        self._guarded_taken += len(self.stamps_ns) - len(samples)
        self.stamps_ns, self.measured_mps2, self.reference_mps2 = [], [], []
        self.table_omega_rad_s = []
        return samples

    def losses(self) -> dict[str, int]:
        """What the calibration lost while legs ran (by the motor states received so far)."""
        gaps = np.array([s for s, _ in self._gaps], dtype=np.int64)
        missing = np.array([n for _, n in self._gaps], dtype=np.int64)
        # A gap belongs to a leg when the sample that ended it, or the one before it, was in a running leg.
        in_leg = (self.running_at(gaps) | self.running_at(gaps - np.rint(missing * self._period_ns + self._period_ns)
                                                          .astype(np.int64))) if len(gaps) else np.zeros(0, bool)
        unreferenced = np.frombuffer(self.pairer.unpaired_measured_stamps_ns, dtype=np.int64)
        unreferenced = unreferenced[self.running_at(unreferenced)]
        # Past the last reference received: the reference stream ended before them (a recording cut
        # mid-leg, or references stopped before the run did); apart, as an incomplete run has them by nature.
        newest = self.pairer.newest_reference_ns
        after = int(np.count_nonzero(unreferenced > newest)) if newest is not None else len(unreferenced)
        return {'imu_samples_lost': int(missing.sum()),
                'imu_samples_lost_in_legs': int(missing[in_leg].sum()),
                'leg_samples_without_reference': len(unreferenced) - after,
                'leg_samples_after_last_reference': after}

    def rejected(self, *, saturated: int) -> dict[str, int]:
        stats = self.pairer.stats
        return {'unpaired_measured': stats.unpaired_measured, 'unpaired_reference': stats.unpaired_reference,
                'out_of_order': stats.out_of_order, 'duplicate': stats.duplicate, 'evicted': stats.evicted,
                'saturated': saturated, **self.losses(),
                'leg_end_guard': self._guarded_taken + int(np.count_nonzero(self.near_leg_end(self.stamps_ns)))}
