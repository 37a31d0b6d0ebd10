"""The reference input at an IMU sample time, from the encoder's angle stream.

ω and α at time t come from a least-squares quadratic fit of the unwrapped
table angle over the encoder samples in [t − w, t + w]:

    θ(t_k) ≈ c0 + c1 (t_k − t) + c2 (t_k − t)²,   ω(t) = c1,   α(t) = 2 c2

For the ramp-and-hold profiles of the cell the motion is piecewise
quadratic, so the fit is unbiased except within w of a ramp's corner; it
averages the 19-bit quantisation (2π/P rad) over every sample in the window
instead of differencing two counts twice, which is what eq. 3.1 applied
twice (ω from counts, α from successive ω) would do: at T_s = 2 ms that
differencing gives α noise near 0.3 rad/s², larger than the ramps themselves.
The reference is ready once no encoder sample still to come can fall in the
window: when the stream reaches t + w − T_s/2, as the next sample is stamped
T_s later (devices.framing.SampleClock: stamps k·T_s within 200 ppm), beyond
t + w. So w − T_s/2 is the latency floor of the reference stream.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass
from typing import overload

import numpy as np
import numpy.typing as npt

from calib_rig.core.kinematics import (
    ENCODER_COUNTS_PER_REV,
    sensor_frame_input_mps2,
    specific_force_table_frame_mps2,
    wrapped_count_step,
)
from calib_rig.core.parameters import STANDARD_GRAVITY_MPS2
from calib_rig.core.plan import Plan
from calib_rig.core.plan_runner import RunState

STATE_RUNNING = int(RunState.RUNNING)


def window_complete_lead_s(*, half_window_s: float, sample_period_s: float) -> float:
    """How far after an IMU stamp t the encoder stream must reach for t's window to be complete:
    w − T_s/2 (module doc; EncoderHistory.complete)."""
    return half_window_s - 0.5 * sample_period_s


@dataclass(frozen=True, kw_only=True)
class TableMotion:
    """Fitted table motion at one instant."""

    stamp_s: float
    angle_rad: float
    omega_rad_s: float
    alpha_rad_s2: float


class NotReady(Exception):
    """No reference yet for this stamp: the window's far edge has not arrived."""


class NoCoverage(Exception):
    """The encoder stream has a gap at this stamp, or the stamp is older than the history kept."""


class EncoderHistory:
    """Recent (stamp, unwrapped angle) samples and the windowed quadratic fit of the module doc.

    Samples live in numpy arrays (oldest half dropped when full), so finding a
    window is a binary search and the fit is a 3×3 solve of its normal equations.
    """

    def __init__(self, *, half_window_s: float, sample_period_s: float, history_s: float = 5.0):
        if half_window_s <= 0 or sample_period_s <= 0 or half_window_s < sample_period_s:
            raise ValueError('half window and sample period must be > 0, window at least one period')
        self.half_window_s = half_window_s
        self.sample_period_s = sample_period_s
        # A window is complete when it holds at least 80 % of the samples it should: a
        # lost frame or two does not discard an IMU sample, a real gap does.
        self._min_samples = max(3, int(0.8 * (2.0 * half_window_s / sample_period_s + 1)))
        self._capacity = max(int(history_s / sample_period_s) + 1, 4 * self._min_samples)
        self._stamps_s = np.empty(self._capacity)
        self._angles_rad = np.empty(self._capacity)
        self._n = 0
        # Samples a window of a regular stream holds at most (2w/T_s + 1, and one for jitter).
        self._window_width = int(math.floor(2.0 * half_window_s / sample_period_s)) + 2
        self._complete_lead_s = window_complete_lead_s(half_window_s=half_window_s, sample_period_s=sample_period_s)

    def append(self, stamp_s: float, angle_unwrapped_rad: float) -> None:
        """Add one encoder sample; stamps must increase (older or repeated ones are ignored)."""
        n = self._n
        if n and stamp_s <= self._stamps_s[n - 1]:
            return
        if n == self._capacity:
            keep = self._capacity // 2
            self._stamps_s[:keep] = self._stamps_s[n - keep:n]
            self._angles_rad[:keep] = self._angles_rad[n - keep:n]
            n = keep
        self._stamps_s[n] = stamp_s
        self._angles_rad[n] = angle_unwrapped_rad
        self._n = n + 1

    @property
    def latest_stamp_s(self) -> float | None:
        return float(self._stamps_s[self._n - 1]) if self._n else None

    @overload
    def complete(self, stamps_s: float) -> bool: ...

    @overload
    def complete(self, stamps_s: npt.NDArray[np.floating]) -> npt.NDArray[np.bool_]: ...

    def complete(self, stamps_s: float | npt.NDArray[np.floating]) -> bool | npt.NDArray[np.bool_]:
        """Whether the window of each stamp will get no more samples: the newest is at or past
        t + w − T_s/2, so the next one (T_s later) is past t + w. Half a period of margin for the
        stamps' slope and rounding; waiting for a sample beyond t + w instead cost T_s/2 of latency
        on average and gave the same fit."""
        latest_s = self.latest_stamp_s
        if latest_s is None:
            return np.zeros(np.shape(stamps_s), dtype=bool) if isinstance(stamps_s, np.ndarray) else False
        complete = latest_s >= stamps_s + self._complete_lead_s
        return complete if isinstance(complete, np.ndarray) else bool(complete)

    def motion_at(self, stamp_s: float) -> TableMotion:
        """The fitted motion at stamp_s, or NotReady / NoCoverage (motions_at for one stamp)."""
        if not self.complete(stamp_s):
            raise NotReady(stamp_s)
        covered, angle, omega, alpha = self.motions_at(np.array([stamp_s]))
        if not covered[0]:
            raise NoCoverage(stamp_s)
        return TableMotion(stamp_s=stamp_s, angle_rad=float(angle[0]), omega_rad_s=float(omega[0]),
                           alpha_rad_s2=float(alpha[0]))

    def motions_at(self, stamps_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The fit at many stamps at once, each with its window complete (the caller checks).

        Returns (covered, θ, ω, α): ``covered`` False where the window has a gap (NoCoverage;
        θ, ω, α are then NaN). All stamps in one pass over a (stamps × window) array padded
        with zeros to a width fixed by w and T_s, so that one stamp alone (motion_at) and the
        same stamp among many give the same bits.
        """
        n = self._n
        if n == 0 or not len(stamps_s):   # no encoder sample yet, or nothing asked: nothing is covered
            nothing = np.full(len(stamps_s), np.nan)
            return np.zeros(len(stamps_s), dtype=bool), nothing, nothing.copy(), nothing.copy()
        stamps = self._stamps_s[:n]
        hw = self.half_window_s
        lo = np.searchsorted(stamps, stamps_s - hw, side='left')
        hi = np.searchsorted(stamps, stamps_s + hw, side='right')
        covered = hi - lo >= self._min_samples
        covered &= ~((lo == 0) & (stamps[0] > stamps_s - hw + self.sample_period_s))
        angle_rad = np.full(len(stamps_s), np.nan)
        omega = np.full(len(stamps_s), np.nan)
        alpha = np.full(len(stamps_s), np.nan)
        k = np.flatnonzero(covered)
        if not len(k):
            return covered, angle_rad, omega, alpha
        lo_k, hi_k = lo[k], hi[k]
        width = max(self._window_width, int((hi_k - lo_k).max()))
        index = lo_k[:, None] + np.arange(width)[None, :]
        inside = index < hi_k[:, None]
        index = np.minimum(index, n - 1)
        tau = np.where(inside, stamps[index] - stamps_s[k, None], 0.0)
        # Centre the angle on the window's first sample: keeps the fit well conditioned after many turns.
        offset = self._angles_rad[lo_k]
        angle = np.where(inside, self._angles_rad[index] - offset[:, None], 0.0)
        t2 = tau * tau
        s1, s2, s3, s4 = tau.sum(axis=1), t2.sum(axis=1), (t2 * tau).sum(axis=1), (t2 * t2).sum(axis=1)
        count = (hi_k - lo_k).astype(float)
        normal = np.stack([np.stack([count, s1, s2], -1), np.stack([s1, s2, s3], -1), np.stack([s2, s3, s4], -1)], -2)
        rhs = np.stack([angle.sum(axis=1), (tau * angle).sum(axis=1), (t2 * angle).sum(axis=1)], -1)
        # Normal equations of θ ≈ c0 + c1 τ + c2 τ²: (Σ τ^(i+j)) c = Σ τ^i θ, one 3×3 system per stamp.
        c = np.linalg.solve(normal, rhs[:, :, None])[:, :, 0]
        angle_rad[k] = np.fmod(c[:, 0] + offset, 2 * math.pi)
        omega[k], alpha[k] = c[:, 1], 2.0 * c[:, 2]
        return covered, angle_rad, omega, alpha


def reference_accel_sensor_mps2(motion: TableMotion, *, transform: np.ndarray, radius_m: float,
                                gravity_mps2: float = STANDARD_GRAVITY_MPS2) -> np.ndarray:
    """a = T (α r, ω² r, g): the reference specific force in the sensor frame (kinematics module)."""
    table = specific_force_table_frame_mps2(motion.omega_rad_s, motion.alpha_rad_s2, radius_m=radius_m,
                                            gravity_mps2=gravity_mps2)
    return sensor_frame_input_mps2(transform, table)


def unwrap_counts(previous_unwrapped: int | None, counts: int, *, counts_per_rev: int) -> int:
    """Continue an unwrapped count across the encoder's wrap at P counts."""
    if previous_unwrapped is None:
        return counts
    return previous_unwrapped + wrapped_count_step(counts, previous_unwrapped, counts_per_rev=counts_per_rev)


@dataclass(frozen=True)
class Reference:
    """The input the sensor should have felt at one IMU stamp (the reference model's output)."""

    stamp_ns: int
    token: object                                 # what the caller passed with the IMU sample (its message)
    accel_mps2: np.ndarray                        # (3,) a = T (α r, ω² r, g), sensor frame
    rate_rad_s: np.ndarray                        # (3,) the table's spin T (0, 0, ω) in sensor axes
    leg_index: int


class ReferenceModel:
    """The input-acceleration model's rules, for the node and the offline pipeline alike.

    Inputs in arrival order: motor states (which leg runs since when), encoder samples
    (stamp, angle) and IMU stamps. An IMU sample gets its reference once

    1. a motor state stamped at or after it has arrived, so a REMOUNT still on its way cannot
       let it through with the previous leg's mounting; a sample outside RUNNING is skipped;
    2. its encoder window is complete (EncoderHistory.complete: NotReady waits, NoCoverage skips).

    Samples are answered in stamp order; one that waited ``pending_timeout_s`` longer than the
    newest is dropped and counted. Because the rules depend only on stamps, not on when things
    arrive (as long as nothing waits that long), any arrival order gives the same references.
    """

    def __init__(self, plan: Plan, *, half_window_s: float, encoder_sample_period_s: float,
                 pending_timeout_s: float, counts_per_rev: int = ENCODER_COUNTS_PER_REV,
                 gravity_mps2: float = STANDARD_GRAVITY_MPS2):
        self.plan = plan
        self.gravity_mps2 = gravity_mps2     # the site's (core.site), not the standard value
        self.transforms = [leg.transform() for leg in plan.legs]
        self.history = EncoderHistory(half_window_s=half_window_s, sample_period_s=encoder_sample_period_s)
        self.pending_timeout_ns = int(round(pending_timeout_s * 1e9))
        self.counts_per_rev = counts_per_rev
        self._last_counts: int | None = None
        self._leg_stamps_ns: list[int] = []        # stamps at which (state, leg) changed, increasing
        self._leg_states: list[tuple[int, int]] = []
        self._motor_latest_ns = -1
        self._pending: deque[tuple[int, object]] = deque()
        self.published = 0
        self.skipped = {'not_running': 0, 'encoder_gap': 0, 'waited_too_long': 0}

    @property
    def pending(self) -> int:
        return len(self._pending)

    def add_motor_state(self, *, stamp_ns: int, state: int, leg_index: int, drain: bool = True) -> list[Reference]:
        """A motor state; ``drain`` False: the caller drains later (drain_batch), with the same answers."""
        key = (int(state), int(leg_index))
        changed = not self._leg_states or self._leg_states[-1] != key
        if changed and (not self._leg_stamps_ns or stamp_ns >= self._leg_stamps_ns[-1]):
            self._leg_stamps_ns.append(stamp_ns)
            self._leg_states.append(key)
        self._motor_latest_ns = max(self._motor_latest_ns, stamp_ns)
        return self._drain() if drain else []

    def add_encoder(self, *, stamp_ns: int, angle_rad: float) -> list[Reference]:
        """One encoder sample; the angle is re-quantised to counts and unwrapped across revolutions."""
        counts = int(round(angle_rad * self.counts_per_rev / (2.0 * math.pi))) % self.counts_per_rev
        return self.add_encoder_counts(stamp_ns=stamp_ns, counts=counts)

    def add_encoder_counts(self, *, stamp_ns: int, counts: int) -> list[Reference]:
        self._last_counts = unwrap_counts(self._last_counts, counts, counts_per_rev=self.counts_per_rev)
        self.history.append(stamp_ns * 1e-9, self._last_counts * 2.0 * math.pi / self.counts_per_rev)
        return self._drain()

    def add_imu(self, *, stamp_ns: int, token: object = None) -> list[Reference]:
        self._pending.append((stamp_ns, token))
        return self._drain()

    # Encoder samples appended between two drains at most: the history (5 s) must still hold the
    # windows of the IMU samples waiting when a large backlog arrives at once.
    ENCODER_BATCH = 100

    def add_encoder_batch(self, samples: list[tuple[int, float]], *, drain: bool = True) -> list[Reference]:
        """add_encoder for many (stamp ns, angle rad) at once: the same references, drained in bulk.

        ``drain`` False: not after the last chunk (the caller drains once it has added everything
        of a poll: one drain instead of one per input, the same answers)."""
        out: list[Reference] = []
        scale = self.counts_per_rev / (2.0 * math.pi)
        for start in range(0, len(samples), self.ENCODER_BATCH):
            for stamp_ns, angle_rad in samples[start:start + self.ENCODER_BATCH]:
                counts = int(round(angle_rad * scale)) % self.counts_per_rev
                self._last_counts = unwrap_counts(self._last_counts, counts, counts_per_rev=self.counts_per_rev)
                self.history.append(stamp_ns * 1e-9, self._last_counts * 2.0 * math.pi / self.counts_per_rev)
            if drain or start + self.ENCODER_BATCH < len(samples):
                out += self.drain_batch()
        return out

    def add_imu_batch(self, samples: list[tuple[int, object]], *, drain: bool = True) -> list[Reference]:
        """add_imu for many (stamp ns, token) at once (``drain``: as add_encoder_batch's)."""
        self._pending.extend(samples)
        return self.drain_batch() if drain else []

    def drain_batch(self) -> list[Reference]:
        """What _drain gives, for every decidable waiting sample at once (EncoderHistory.motions_at).

        A sample is decidable once a motor state at or after it has arrived and, in a running leg,
        once its encoder window is complete (EncoderHistory.complete); the samples behind the first undecidable
        one wait. The same answers as the one-sample-at-a-time rule of the class doc.
        """
        pending = self._pending
        if not pending or pending[0][0] > self._motor_latest_ns or self._head_waits_for_encoder(pending[0][0]):
            return []
        candidates: list[tuple[int, object]] = []
        while pending and pending[0][0] <= self._motor_latest_ns:
            candidates.append(pending.popleft())
        if not candidates:
            return []
        stamps_ns = np.fromiter((c[0] for c in candidates), dtype=np.int64, count=len(candidates))
        k = np.searchsorted(np.asarray(self._leg_stamps_ns, dtype=np.int64), stamps_ns, side='right') - 1
        legs = np.full(len(candidates), -1)
        for j in np.unique(k[k >= 0]):
            leg_index = self._running_leg(int(j))
            if leg_index is not None:
                legs[k == j] = leg_index
        # A running sample whose window the encoder has not covered yet (motion_at's NotReady) waits,
        # and so does every one after it; one outside a running leg is decided without encoder data.
        blocked = (legs >= 0) & ~self.history.complete(stamps_ns * 1e-9)
        if blocked.any():
            first = int(np.argmax(blocked))
            pending.extendleft(reversed(candidates[first:]))
            candidates, stamps_ns, legs = candidates[:first], stamps_ns[:first], legs[:first]
        ready = candidates
        if not ready:
            return []
        running = legs >= 0
        self.skipped['not_running'] += int(np.count_nonzero(~running))
        index = np.flatnonzero(running)
        covered, _, omega, alpha = self.history.motions_at(stamps_ns[index] * 1e-9)
        self.skipped['encoder_gap'] += int(np.count_nonzero(~covered))
        index, omega, alpha = index[covered], omega[covered], alpha[covered]
        table = specific_force_table_frame_mps2(omega, alpha, radius_m=self.plan.radius_m,
                                                gravity_mps2=self.gravity_mps2)
        out: list[Reference] = []
        for leg_index in np.unique(legs[index]):
            transform = self.transforms[leg_index]
            mine = legs[index] == leg_index
            f = table[mine]
            # a = T f written out per component (no matmul): a sample's bits do not depend on how many
            # samples share its batch, so the live node (batches) and the offline pipeline agree exactly.
            accel = np.stack([transform[i, 0] * f[:, 0] + transform[i, 1] * f[:, 1] + transform[i, 2] * f[:, 2]
                              for i in range(3)], axis=-1)
            rate = np.outer(omega[mine], transform[:, 2])           # T (0, 0, ω)
            for j, a, w in zip(index[mine], accel, rate):
                stamp_ns, token = ready[j]
                out.append(Reference(stamp_ns=stamp_ns, token=token, accel_mps2=a, rate_rad_s=w,
                                     leg_index=int(leg_index)))
        if len(out) > 1 and len(np.unique(legs[index])) > 1:
            out.sort(key=lambda r: r.stamp_ns)
        self.published += len(out)
        return out

    def expire(self) -> int:
        """Drop samples that waited longer than the timeout behind the newest; how many were dropped."""
        dropped = 0
        if self._pending:
            newest_ns = self._pending[-1][0]
            while self._pending and newest_ns - self._pending[0][0] > self.pending_timeout_ns:
                self._pending.popleft()
                dropped += 1
        self.skipped['waited_too_long'] += dropped
        return dropped

    def _running_leg(self, k: int) -> int | None:
        """The leg of the k-th (state, leg) change if it runs a known leg, else None."""
        state, leg_index = self._leg_states[k]
        if state != STATE_RUNNING or not 0 <= leg_index < len(self.transforms):
            return None
        return leg_index

    def _leg_at(self, stamp_ns: int) -> int | None:
        """The leg mounted and running at this stamp, or None (remount, idle, done, fault, unknown)."""
        k = bisect.bisect_right(self._leg_stamps_ns, stamp_ns) - 1
        return None if k < 0 else self._running_leg(k)

    def _head_waits_for_encoder(self, stamp_ns: int) -> bool:
        """drain_batch's rule for its first sample, without numpy (most polls end here): it is in a
        running leg and its window is not covered yet, so nothing is decidable."""
        return not self.history.complete(stamp_ns * 1e-9) and self._leg_at(stamp_ns) is not None

    def _drain(self) -> list[Reference]:
        return self.drain_batch()
