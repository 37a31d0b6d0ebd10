"""The replay against the live result recorded in the bag: the same to 1e-9 relative, or where they part.

When the pair counts differ, the live estimator's recorded ErrorState stream
(samples used at each stamp) locates the pairs it did not have; when those are
only the first ones (an estimator that started listening late) it says how many
to leave out to be the live estimator's (``--as-live``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib_rig.core.calibration import RunOutcome
from calib_rig.core.parameters import PARAMETER_NAMES

AGREEMENT_RTOL = 1e-9


@dataclass
class LiveComparison:
    """The replay against the live result recorded in the bag."""

    live_samples_used: int
    replay_samples_used: int
    max_value_rdiff: float        # max over parameters observable in both of |replay − live| / |live|
    max_sigma_rdiff: float
    observable_same: bool
    explanation: list[str] = field(default_factory=list)
    skip_for_live: int | None = None   # pairs to leave out to be the live estimator's (a late start)

    @property
    def agrees(self) -> bool:
        return (self.live_samples_used == self.replay_samples_used and self.observable_same
                and self.max_value_rdiff <= AGREEMENT_RTOL and self.max_sigma_rdiff <= AGREEMENT_RTOL)

    def line(self) -> str:
        if self.agrees:
            return (f'live result in the bag: the same ({self.replay_samples_used} pairs; parameters to '
                    f'{self.max_value_rdiff:.1e}, 1-sigma to {self.max_sigma_rdiff:.1e} relative)')
        return (f'live result in the bag: DIFFERS (live used {self.live_samples_used} pairs, replay '
                f'{self.replay_samples_used}; parameters by up to {self.max_value_rdiff:.2e}, 1-sigma by up to '
                f'{self.max_sigma_rdiff:.2e} relative)')


def _relative_difference(a: float, b: float) -> float:
    """|a − b| / |b|; equal values are 0 even at 0, and a live 0 against anything else is huge, not a crash."""
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(b), 1e-300)


def compare_with_live(outcome: RunOutcome, live) -> LiveComparison:
    """The re-estimate against ``live``, the CalibrationResult message the live estimator published."""
    by_name = outcome.calibration.by_name()
    uncertainty = outcome.calibration.judged_uncertainty()   # what the message's sigma carries
    values, sigmas, same = [0.0], [0.0], True
    for k, name in enumerate(PARAMETER_NAMES):
        mine, live_observable = by_name[name], bool(live.observable[k])
        if mine.observable != live_observable:
            same = False
            continue
        if mine.observable:   # an observable parameter has its value and σ (calibration.yaml's contract)
            mine_u = uncertainty[name]
            assert mine.value is not None and mine_u is not None, name
            values.append(_relative_difference(mine.value, float(live.value[k])))
            sigmas.append(_relative_difference(mine_u, float(live.sigma[k])))
    return LiveComparison(live_samples_used=int(live.samples_used), replay_samples_used=int(outcome.estimate.n_used),
                          max_value_rdiff=max(values), max_sigma_rdiff=max(sigmas), observable_same=same)


def explain(comparison: LiveComparison, *, error_states: list[tuple[int, int]], used_stamps_ns: np.ndarray,
            kept_stamps_ns: np.ndarray) -> None:
    """Locate the pairs the live estimator did not use, from its recorded (stamp, samples_used) stream."""
    lines = comparison.explanation
    if comparison.live_samples_used == comparison.replay_samples_used:
        lines.append('the pair counts agree: the difference is not a missing message (other settings or files?)')
        return
    if not error_states:
        lines.append('the bag holds no ErrorState of the live estimator to say which pairs it missed')
        return
    stamps = np.array([s for s, _ in error_states], dtype=np.int64)
    live_used = np.array([u for _, u in error_states], dtype=np.int64)
    replay_used = np.searchsorted(used_stamps_ns, stamps, side='right')
    deficit = replay_used - live_used                     # pairs in the bag the estimator had not used by then
    final = comparison.replay_samples_used - comparison.live_samples_used

    def at(ns: int) -> str:
        return f'{ns // 1_000_000_000}.{ns % 1_000_000_000:09d} s'
    if deficit[0] > 0:
        lines.append(f'the live estimator had not used the first {deficit[0]} pairs of the bag: its first recorded '
                     f'ErrorState (stamp {at(int(stamps[0]))}) counts {live_used[0]} pairs used where the bag has '
                     f'{replay_used[0]}: it was not listening yet when the plan started')
    elif deficit[0] < 0:
        lines.append(f'the live estimator had used {-deficit[0]} pairs more than the bag holds by '
                     f'{at(int(stamps[0]))}: the recorder missed messages the estimator got')
    steps = np.flatnonzero(np.diff(deficit))
    for i in steps[:5]:
        change = int(deficit[i + 1] - deficit[i])
        what = 'missed' if change > 0 else 'got beyond the bag'
        lines.append(f'between {at(int(stamps[i]))} and {at(int(stamps[i + 1]))} the live estimator {what} '
                     f'{abs(change)} pairs (best-effort delivery dropped them)')
    if len(steps) > 5:
        lines.append(f'... and {len(steps) - 5} more such stretches')
    tail = final - int(deficit[-1])
    if tail:
        lines.append(f'after its last recorded ErrorState the counts differ by {tail} more pairs')
    if deficit[0] > 0 and not len(steps) and not tail:
        # Only the start is missing: the live pairs are the bag's from the one that made its first ErrorState
        # back by samples_used (saturated pairs, kept but not used, counted in kept_stamps_ns too).
        first_live_used = used_stamps_ns[deficit[0]]
        comparison.skip_for_live = int(np.searchsorted(kept_stamps_ns, first_live_used, side='left'))
        lines.append(f'--as-live leaves out those first {comparison.skip_for_live} pairs')
