"""Summarize a bag like ``ros2 bag info``: files, size, duration, span, topics with types and counts, CRCs.

The ``CRC-32:`` line says what the MCAP CRCs verified (calib_rig.bag.integrity:
every chunk's, the data section's, the summary's; this reads the whole
file), or "not verified" for a bag written without them (CRC 0: bags from
before the cell wrote CRCs). A mismatch is an error naming the chunk: exit 1.

Usage: python -m calib_rig.bag.info BAG
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from calib_rig.bag.errors import BagError
from calib_rig.bag.integrity import crc_line
from calib_rig.bag.reader import BagReader


def _size(n: float) -> str:
    for unit in ('B', 'KiB', 'MiB'):
        if n < 1024:
            return f'{n:.0f} {unit}' if unit == 'B' else f'{n:.1f} {unit}'
        n /= 1024
    return f'{n:.1f} GiB'


def _stamp(ns: int) -> str:
    sec, nsec = divmod(ns, 1_000_000_000)
    return f'{time.strftime("%b %d %Y %H:%M:%S", time.localtime(sec))}.{nsec:09d} ({sec}.{nsec:09d})'


def info_lines(bag: BagReader) -> list[str]:
    files = bag.storage_files()
    label = f'{"Topic information:":<19}'
    lines = [
        f'{"Files:":<19}{", ".join(f.name for f in files)}',
        f'{"Bag size:":<19}{_size(sum(f.stat().st_size for f in files))}',
        f'{"Storage id:":<19}{bag.storage_id}',
        f'{"ROS Distro:":<19}{bag.ros_distro or "unknown"}',
        f'{"Duration:":<19}{bag.duration_ns / 1e9:.9f}s',
        f'{"Start:":<19}{_stamp(bag.start_ns)}',
        f'{"End:":<19}{_stamp(bag.end_ns)}',
        f'{"Messages:":<19}{bag.message_count}',
        f'{"CRC-32:":<19}{crc_line(bag.verify_crcs())}',
    ]
    for i, topic in enumerate(bag.topics.values()):
        lines.append(f'{label if i == 0 else " " * 19}Topic: {topic.name} | Type: {topic.msgtype} | '
                     f'Count: {topic.count} | Serialization Format: cdr')
    if not bag.topics:
        lines.append(f'{label}none')
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m calib_rig.bag.info', description=__doc__.split('\n')[0])
    parser.add_argument('bag', type=Path, help='bag folder or .mcap file')
    args = parser.parse_args(argv)
    try:
        with BagReader(args.bag) as bag:
            print('\n'.join(info_lines(bag)))
    except BagError as exc:
        print(f'info: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
