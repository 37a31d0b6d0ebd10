"""Which bag a calibration.yaml is from, pinned by its content: the ``evidence`` section.

    evidence:
      bag: bag                       # the bag folder (relative to calibration.yaml's folder when inside it)
      files: [bag.mcap]              # its data files, in the order hashed
      content_sha256: 3f5c…          # sha256 of those files' bytes, concatenated in that order
      messages: 6359                 # messages in the bag (metadata.yaml, or the MCAP summary)
      crc: 'verified: 60 of 60 chunks, data section, summary'   # or what could not be verified
      pairs_in_bag: 6803             # live results only (add_evidence): pairs a replay of the bag can make
      pairs_missing_from_bag: 3      # and, if fewer than the estimator made, how many fewer

The order: the bag's storage files as rosbag2 lists them (metadata.yaml's
``relative_file_paths``: recording order), or the one .mcap/.db3 file given
as the bag. Only the data files' bytes go in, not their names nor
metadata.yaml (``ros2 bag reindex`` rewrites that): a bag copied or renamed
keeps its hash, any byte changed in a data file changes it. To check a bag
against a result: ``bag_evidence(bag)['content_sha256']`` equals the one in
calibration.yaml, or ``sha256sum`` of the files concatenated in that order
(``cat bag/bag.mcap | sha256sum`` for the cell's one-file bags).

The hash pins the bytes; whether they are intact is the CRCs' job: with
``verify`` (the default) every CRC of the bag is checked first
(integrity.check_mcap), a mismatch raises CorruptBagError (no evidence is
made of a damaged bag), and ``crc`` says what was verified; a bag written
before the cell wrote CRCs says "not verified" there.

The replay writes the section itself. The live estimator cannot hash a bag
still being recorded, so the cell runner adds it once the recorder has closed
the bag: ``add_evidence(run_dir / 'calibration.yaml', run_dir / 'bag')``.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from calib_rig.bag.errors import BagError, MissingTopicsError
from calib_rig.bag.fields import HEAD
from calib_rig.bag.integrity import crc_line
from calib_rig.bag.reader import BagReader
from calib_rig.core.results import read_calibration, write_calibration
from calib_rig.topics import TOPIC_IMU, TOPIC_REFERENCE, sensor_topic

_BLOCK = 1 << 20


def content_sha256(files: list[Path]) -> str:
    """sha256 (hex) of the files' bytes concatenated in the given order."""
    digest = hashlib.sha256()
    for file in files:
        try:
            with file.open('rb') as stream:
                while block := stream.read(_BLOCK):
                    digest.update(block)
        except OSError as exc:
            raise BagError(f'{file}: cannot read ({exc.strerror})') from exc
    return digest.hexdigest()


def reader_evidence(reader: BagReader, *, verify: bool = True, relative_to: Path | str | None = None) -> dict[str, Any]:
    """The ``evidence`` mapping of an open (closed-for-writing) bag; see :func:`bag_evidence`."""
    files = reader.storage_files()
    crc = crc_line(reader.verify_crcs()) if verify else None
    where, base = reader.path.resolve(), Path(relative_to).resolve() if relative_to is not None else None
    shown = os.path.relpath(where, base) if base is not None and (where == base or base in where.parents) else where
    evidence: dict[str, Any] = {'bag': str(shown), 'files': [f.name for f in files],
                                'content_sha256': content_sha256(files), 'messages': int(reader.message_count)}
    if crc is not None:
        evidence['crc'] = crc
    return evidence


def bag_evidence(bag: Path | str, *, verify: bool = True, relative_to: Path | str | None = None) -> dict[str, Any]:
    """The ``evidence`` mapping of a closed bag (module doc).

    ``relative_to``: a folder; a bag inside it is shown relative to it, any other absolute (also
    without it). ``verify``: check every CRC first (CorruptBagError on a mismatch) and say what was
    verified in ``crc``. Raises BagError for what BagReader refuses (not a bag, a truncated one:
    recover it first).
    """
    with BagReader(bag) as reader:
        return reader_evidence(reader, verify=verify, relative_to=relative_to)


def pairs_in_bag(reader: BagReader, *, sensor: str = '') -> int:
    """Measured/reference pairs a replay of the bag can make: stamps found on both imu/data_raw and imu/reference.

    ``sensor``: of a run with several sensors, that sensor's streams (``<sensor>/imu/data_raw``).

    The estimator pairs by stamp (core.pairing); a sample the recorder did not get (the streams
    are best effort) is missing from the bag although the live estimator may have used it.
    """
    stamps: list[set[int]] = []
    for topic in (TOPIC_IMU, TOPIC_REFERENCE):
        try:
            name = reader.resolve(sensor_topic(topic, sensor))
        except MissingTopicsError:
            return 0
        found = set()
        for message in reader.raw_messages([name]):
            sec, nsec, _ = HEAD.unpack_from(message.data, 4)
            found.add(sec * 1_000_000_000 + nsec)
        stamps.append(found)
    return len(stamps[0] & stamps[1])


def add_evidence(calibration_yaml: Path | str, bag: Path | str, *, sensor: str = '') -> dict[str, Any]:
    """Write ``bag``'s evidence into an existing calibration.yaml (replacing any); returns the section.

    The file is read and written back through core.results, so everything else in it stays as it
    was. The bag is shown relative to the file's folder when it is inside it (a run folder's
    ``bag``), else absolute; its CRCs are checked first. Raises BagError (the bag: CorruptBagError
    for a damaged one) or CalibRigError (the file), and then leaves the file as it was.

    For a live result (the cell runner's seal) the section also says ``pairs_in_bag``, and
    ``pairs_missing_from_bag`` when the bag holds fewer pairs than the estimator made
    (estimator.n_pairs + rejected.leg_end_guard): samples the recorder lost, so that the replay
    of this bag cannot equal this result. ``sensor``: the result is that one's of several sensors.
    """
    path = Path(calibration_yaml)
    result = read_calibration(path)
    with BagReader(bag) as reader:
        evidence = reader_evidence(reader, relative_to=path.parent)
        in_bag = pairs_in_bag(reader, sensor=sensor)
    made = pairs_made(result.estimator)
    evidence['pairs_in_bag'] = in_bag
    if made is not None and in_bag < made:
        evidence['pairs_missing_from_bag'] = made - in_bag
    write_calibration(replace(result, evidence=evidence), path)
    return evidence


def pairs_made(estimator: Mapping[str, Any]) -> int | None:
    """The pairs a run's estimator made (used, and those the leg-end guard left out); None if it does not say."""
    rejected = estimator.get('rejected') or {}
    if 'n_pairs' not in estimator:
        return None
    return int(estimator['n_pairs']) + int(rejected.get('leg_end_guard', 0))
