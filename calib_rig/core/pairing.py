"""Pair measured and reference samples by their common stamp (message_filters' ExactTime, kept small).

The reference model publishes its reference with the IMU sample's own stamp,
so a pair is exact: same stamp, nanosecond for nanosecond. Each stream comes
from one publisher in stamp order (DDS keeps a writer's order; best effort may
lose a sample but never reorders), so the pairing is a merge of two sorted
streams, and a sample is known to be unpaired from the data alone:

- ``unpaired_measured``: the reference stream has moved past its stamp (no
  reference was made for it: outside a running leg, an encoder gap; or the
  reference was lost on the way), or the data ended;
- ``unpaired_reference``: the measured stream has moved past its stamp (its
  IMU sample was lost on the way to this subscriber), or the data ended;
- ``out_of_order`` / ``duplicate``: a sample not newer than its stream's last
  (a second publisher, a driver fault): dropped, so the merge stays sorted;
- ``evicted``: memory bound: a stream that waits for the other longer than
  ``max_waiting`` samples gives up its oldest.

No wall clock and no arrival order enters: whichever way the two streams
interleave (live under any load or transport, or the replay in bag order),
the same samples make the same pairs, unless ``evicted`` is non-zero.
"""

from __future__ import annotations

from array import array
from collections import deque
from dataclasses import dataclass, field
from typing import Generic, NamedTuple, TypeVar

M = TypeVar('M')
R = TypeVar('R')


@dataclass
class PairingStats:
    pairs: int = 0
    unpaired_measured: int = 0
    unpaired_reference: int = 0
    out_of_order: int = 0
    duplicate: int = 0
    evicted: int = 0

    @property
    def rejected(self) -> int:
        return self.unpaired_measured + self.unpaired_reference + self.out_of_order + self.duplicate + self.evicted


class Pair(NamedTuple, Generic[M, R]):
    # A NamedTuple, not a frozen dataclass: one is made per IMU sample, and the replay of a
    # 10-minute 819.2 Hz bag makes half a million (a frozen dataclass costs 3x as much to build).
    stamp_ns: int
    measured: M
    reference: R


@dataclass
class StampPairer(Generic[M, R]):
    max_waiting: int
    stats: PairingStats = field(default_factory=PairingStats)
    # The stamps of measured samples that got no reference, for the caller to sort into legs (8 B each).
    unpaired_measured_stamps_ns: array[int] = field(default_factory=lambda: array('q'))
    _measured: deque[tuple[int, M]] = field(default_factory=deque)
    _reference: deque[tuple[int, R]] = field(default_factory=deque)
    _newest_measured_ns: int | None = None
    _newest_reference_ns: int | None = None

    def __post_init__(self) -> None:
        if self.max_waiting < 1:
            raise ValueError(f'max_waiting must be at least 1, not {self.max_waiting}')

    @property
    def newest_reference_ns(self) -> int | None:
        """The latest reference stamp received (None before the first)."""
        return self._newest_reference_ns

    @property
    def waiting(self) -> tuple[int, int]:
        """(measured, reference) samples waiting for their partner."""
        return len(self._measured), len(self._reference)

    def add_measured(self, stamp_ns: int, sample: M) -> Pair[M, R] | None:
        newest = self._newest_measured_ns
        if newest is not None and stamp_ns <= newest:
            self._not_newer(stamp_ns, newest)
            return None
        self._newest_measured_ns = stamp_ns
        references = self._reference
        while references and references[0][0] < stamp_ns:   # their measured sample went past: lost
            references.popleft()
            self.stats.unpaired_reference += 1
        if references and references[0][0] == stamp_ns:
            self.stats.pairs += 1
            return Pair(stamp_ns, sample, references.popleft()[1])
        if self._newest_reference_ns is not None and self._newest_reference_ns > stamp_ns:
            self._unpaired_measured(stamp_ns)    # the reference stream is past it: none will come
            return None
        self._measured.append((stamp_ns, sample))
        if len(self._measured) > self.max_waiting:
            self._measured.popleft()
            self.stats.evicted += 1
        return None

    def add_reference(self, stamp_ns: int, sample: R) -> Pair[M, R] | None:
        newest = self._newest_reference_ns
        if newest is not None and stamp_ns <= newest:
            self._not_newer(stamp_ns, newest)
            return None
        self._newest_reference_ns = stamp_ns
        measured = self._measured
        while measured and measured[0][0] < stamp_ns:   # no reference was made for them
            self._unpaired_measured(measured.popleft()[0])
        if measured and measured[0][0] == stamp_ns:
            self.stats.pairs += 1
            return Pair(stamp_ns, measured.popleft()[1], sample)
        if self._newest_measured_ns is not None and self._newest_measured_ns > stamp_ns:
            self.stats.unpaired_reference += 1   # its measured sample went past without it: lost
            return None
        self._reference.append((stamp_ns, sample))
        if len(self._reference) > self.max_waiting:
            self._reference.popleft()
            self.stats.evicted += 1
        return None

    def _not_newer(self, stamp_ns: int, newest_ns: int) -> None:
        if stamp_ns == newest_ns:
            self.stats.duplicate += 1
        else:
            self.stats.out_of_order += 1

    def _unpaired_measured(self, stamp_ns: int) -> None:
        self.stats.unpaired_measured += 1
        self.unpaired_measured_stamps_ns.append(stamp_ns)

    def flush(self) -> None:
        """End of data: whatever still waits is unpaired."""
        for stamp_ns, _ in self._measured:
            self._unpaired_measured(stamp_ns)
        self.stats.unpaired_reference += len(self._reference)
        self._measured.clear()
        self._reference.clear()
