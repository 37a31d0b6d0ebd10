"""Turn the cell's three streams into the run's paired samples: the live node and the replay share it.

Inputs, in arrival order: measured samples (imu/data_raw), reference samples
(imu/reference, same stamps, with the table's spin in the sensor frame) and
motor states (which leg is running since when). Out: the pairs the filter
uses, each tagged with its leg, plus the count of what could not be paired.
Because the offline replay feeds the bag's messages through this same class,
it rebuilds exactly the pairs the live estimator used, given the same messages.
"""

from __future__ import annotations

import bisect
import math
from typing import NamedTuple

from calib_rig.core.calibration import PairedSamples
from calib_rig.core.pairing import Pair, StampPairer
from calib_rig.core.plan_runner import RunState

STATE_RUNNING = int(RunState.RUNNING)
STATE_DONE = int(RunState.DONE)


class ReferenceSample(NamedTuple):  # NamedTuple for speed, as core.pairing.Pair
    accel_mps2: tuple[float, float, float]
    table_omega_rad_s: float


# A pair as the pairer below makes them: the measured acceleration and its ReferenceSample.
CollectedPair = Pair[tuple[float, float, float], ReferenceSample]


class PairCollector:
    """Pairs by stamp (core.pairing), tags each pair with its leg, keeps what was used."""

    def __init__(self, *, pair_timeout_s: float):
        self.pairer: StampPairer[tuple[float, float, float], ReferenceSample] = StampPairer(
            timeout_ns=int(pair_timeout_s * 1e9))
        self._leg_start_ns: list[int] = []
        self._leg_index: list[int] = []
        self.done_stamp_ns: int | None = None
        self.stamps_ns: list[int] = []
        self.measured_mps2: list[tuple[float, float, float]] = []
        self.reference_mps2: list[tuple[float, float, float]] = []
        self.table_omega_rad_s: list[float] = []
        self.legs: list[int] = []

    def add_motor_state(self, *, stamp_ns: int, state: int, leg_index: int) -> None:
        if state == STATE_RUNNING and (not self._leg_index or self._leg_index[-1] != leg_index):
            self._leg_start_ns.append(stamp_ns)
            self._leg_index.append(leg_index)
        if state == STATE_DONE and self.done_stamp_ns is None:
            self.done_stamp_ns = stamp_ns

    def add_measured(self, stamp_ns: int, accel_mps2: tuple[float, float, float]) -> CollectedPair | None:
        return self.pairer.add_measured(stamp_ns, accel_mps2)

    def add_reference(self, stamp_ns: int, accel_mps2: tuple[float, float, float],
                      angular_velocity_rad_s: tuple[float, float, float]) -> CollectedPair | None:
        wx, wy, wz = angular_velocity_rad_s
        return self.pairer.add_reference(stamp_ns, ReferenceSample(accel_mps2, math.sqrt(wx * wx + wy * wy + wz * wz)))

    def leg_at(self, stamp_ns: int) -> int:
        k = bisect.bisect_right(self._leg_start_ns, stamp_ns) - 1
        return self._leg_index[k] if k >= 0 else 0

    def keep(self, pair: CollectedPair) -> None:
        """Record a pair for the final result (saturated ones too: the batch filter skips and counts them)."""
        self.stamps_ns.append(pair.stamp_ns)
        self.measured_mps2.append(pair.measured)
        self.reference_mps2.append(pair.reference.accel_mps2)
        self.table_omega_rad_s.append(pair.reference.table_omega_rad_s)
        self.legs.append(self.leg_at(pair.stamp_ns))

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def samples(self) -> PairedSamples:
        return PairedSamples.from_lists(stamp_ns=self.stamps_ns, measured_mps2=self.measured_mps2,
                                        reference_mps2=self.reference_mps2,
                                        table_omega_rad_s=self.table_omega_rad_s, leg_index=self.legs)

    def take(self) -> PairedSamples:
        """The pairs kept since the last take, forgotten here: the replay streams a long run in pieces."""
        samples = self.samples()
        self.stamps_ns, self.measured_mps2, self.reference_mps2 = [], [], []
        self.table_omega_rad_s, self.legs = [], []
        return samples

    def rejected(self, *, saturated: int) -> dict[str, int]:
        stats = self.pairer.stats
        return {'expired_measured': stats.expired_measured, 'expired_reference': stats.expired_reference,
                'out_of_order': stats.out_of_order, 'duplicate': stats.duplicate, 'saturated': saturated}
