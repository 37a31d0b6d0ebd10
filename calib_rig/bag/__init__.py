"""The cell's bags: rosbag2 folders with one MCAP file, written, read, checked, recovered, pinned.

- ``writer``: BagWriter (rosbags' rosbag2 writer with an MCAP storage that writes every CRC;
  chunks closed by size or age, fsync'd, so a crash loses at most the open chunk);
- ``reader``: BagReader (folder or bare file; every chunk read checked against its CRC);
- ``integrity``: the MCAP CRC-32s checked (chunks, data section, summary);
- ``recover``: a new, readable bag from one whose writer died (``python -m calib_rig.bag.recover``);
- ``evidence``: which bag a calibration.yaml is from (sha256 of its data files) and ``add_evidence``;
- ``info``: ``python -m calib_rig.bag.info``; ``qos``, ``typestore``, ``errors``: what they say.
"""
