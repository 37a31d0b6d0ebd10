"""The kept pairs on disk, so the replay's memory stays flat whatever the bag's length."""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from calib_rig.core.calibration import CHUNK_PAIRS, PairedSamples
from calib_rig.core.estimator import saturated_readings
from calib_rig.replay.errors import ReplayError


class PairSpool:
    """The kept pairs in an unnamed file (72 B a pair), handed out again in CHUNK_PAIRS pieces.

    ``skip`` leaves out the first pairs (``--as-live``). A core.calibration.PairSource.
    """

    DTYPE = np.dtype([('stamp_ns', '<i8'), ('measured', '<f8', (3,)), ('reference', '<f8', (3,)),
                      ('omega', '<f8'), ('leg', '<i8')])

    def __init__(self, directory: Path) -> None:
        self._file = tempfile.TemporaryFile(dir=directory, prefix='.replay-pairs-')
        self._n = 0
        self.skip = 0

    def append(self, samples: PairedSamples) -> None:
        records = np.empty(len(samples), self.DTYPE)
        records['stamp_ns'], records['measured'] = samples.stamp_ns, samples.measured_mps2
        records['reference'], records['omega'] = samples.reference_mps2, samples.table_omega_rad_s
        records['leg'] = samples.leg_index
        self._file.seek(0, 2)
        self._file.write(records.tobytes())
        self._n += len(samples)

    def __len__(self) -> int:
        return self._n - self.skip

    def chunks(self, size: int = CHUNK_PAIRS) -> Iterator[PairedSamples]:
        self._file.flush()
        position = self.skip * self.DTYPE.itemsize
        remaining = len(self)
        while remaining > 0:
            records = np.empty(min(size, remaining), self.DTYPE)
            self._file.seek(position)
            got = self._file.readinto(records.data.cast('B'))
            if got != records.nbytes:
                raise ReplayError(f'{self._file.name}: the pair spool ended early')
            position += got
            remaining -= len(records)
            yield PairedSamples(stamp_ns=records['stamp_ns'].copy(), measured_mps2=records['measured'].copy(),
                                reference_mps2=records['reference'].copy(), table_omega_rad_s=records['omega'].copy(),
                                leg_index=records['leg'].copy())

    def stamps_ns(self, *, used_with_range_mps2: float | None = None) -> np.ndarray:
        """Every pair's stamp, or with a sensor range only those the filter uses (for the live comparison)."""
        parts = [c.stamp_ns if used_with_range_mps2 is None else
                 c.stamp_ns[~saturated_readings(c.measured_mps2, sensor_range_mps2=used_with_range_mps2)]
                 for c in self.chunks()]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)

    def close(self) -> None:
        self._file.close()
