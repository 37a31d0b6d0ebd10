"""Pair measured and reference samples by their common stamp (message_filters' ExactTime, kept small).

The reference model publishes its reference with the IMU sample's own stamp,
so a pair is exact: same stamp, nanosecond for nanosecond. What cannot be
paired is counted and never reaches the filter:

- ``expired_measured`` / ``expired_reference``: one side never came within
  ``timeout_ns`` of the newest stamp seen (a gap, a stalled stream, a
  remount: no reference is made while the block is being turned);
- ``out_of_order``: a pair older than one already emitted (the filter takes
  time-ordered data);
- ``duplicate``: a second sample with a stamp already waiting.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Generic, NamedTuple, TypeVar

M = TypeVar('M')
R = TypeVar('R')
_Mine = TypeVar('_Mine')
_Other = TypeVar('_Other')


@dataclass
class PairingStats:
    pairs: int = 0
    expired_measured: int = 0
    expired_reference: int = 0
    out_of_order: int = 0
    duplicate: int = 0

    @property
    def rejected(self) -> int:
        return self.expired_measured + self.expired_reference + self.out_of_order + self.duplicate


class Pair(NamedTuple, Generic[M, R]):
    # A NamedTuple, not a frozen dataclass: one is made per IMU sample, and the replay of a
    # 10-minute 819.2 Hz bag makes half a million (a frozen dataclass costs 3x as much to build).
    stamp_ns: int
    measured: M
    reference: R


@dataclass
class StampPairer(Generic[M, R]):
    timeout_ns: int
    stats: PairingStats = field(default_factory=PairingStats)
    _measured: dict[int, M] = field(default_factory=dict)
    _reference: dict[int, R] = field(default_factory=dict)
    _newest_ns: int | None = None
    _last_emitted_ns: int | None = None

    def add_measured(self, stamp_ns: int, sample: M) -> Pair[M, R] | None:
        found = self._partner(stamp_ns, sample, mine=self._measured, other=self._reference)
        return None if found is None else Pair(stamp_ns, sample, found[0])

    def add_reference(self, stamp_ns: int, sample: R) -> Pair[M, R] | None:
        found = self._partner(stamp_ns, sample, mine=self._reference, other=self._measured)
        return None if found is None else Pair(stamp_ns, found[0], sample)

    @property
    def waiting(self) -> tuple[int, int]:
        """(measured, reference) samples waiting for their partner."""
        return len(self._measured), len(self._reference)

    def _partner(self, stamp_ns: int, sample: _Mine, *, mine: dict[int, _Mine],
                 other: dict[int, _Other]) -> tuple[_Other] | None:
        """The new sample's partner (in a 1-tuple: a sample may be None) when they make a pair to emit."""
        if self._newest_ns is None or stamp_ns > self._newest_ns:
            self._newest_ns = stamp_ns
            self._expire(stamp_ns)
        if stamp_ns in other:
            partner = other.pop(stamp_ns)
            if self._last_emitted_ns is not None and stamp_ns <= self._last_emitted_ns:
                self.stats.out_of_order += 1
                return None
            self._last_emitted_ns = stamp_ns
            self.stats.pairs += 1
            return (partner,)
        if stamp_ns in mine:
            self.stats.duplicate += 1
            return None
        mine[stamp_ns] = sample
        return None

    def _expire(self, newest_ns: int) -> None:
        horizon = newest_ns - self.timeout_ns
        # Fast path (every new stamp comes here): nothing waiting is older than the horizon.
        if ((not self._measured or next(iter(self._measured)) >= horizon)
                and (not self._reference or next(iter(self._reference)) >= horizon)):
            return
        for waiting, counter in ((self._measured, 'expired_measured'), (self._reference, 'expired_reference')):
            # dicts keep insertion order, and both streams arrive in stamp order: stop at the first young one
            stale = []
            for stamp in waiting:
                if stamp >= horizon:
                    break
                stale.append(stamp)
            for stamp in stale:
                del waiting[stamp]
            setattr(self.stats, counter, getattr(self.stats, counter) + len(stale))

    def flush(self) -> None:
        """End of data: whatever still waits is unpaired."""
        self.stats.expired_measured += len(self._measured)
        self.stats.expired_reference += len(self._reference)
        self._measured.clear()
        self._reference.clear()
