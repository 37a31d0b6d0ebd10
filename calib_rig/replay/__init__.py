"""Offline re-estimation: a run's bag through the live estimator's data path, without DDS.

    python -m calib_rig.replay BAG --out DIR [--noise-model static|appendix_c] [--legs 0,1]
                               [--sensor-spec FILE] [--plan FILE] [--truth FILE] [--pair-memory-s S]
                               [--as-live] [--no-report]

What the live estimator node does at the end of a run, from the bag:

1. ``imu/data_raw``, ``imu/reference`` and ``motor/state`` in the recorded
   order through core.collector.PairCollector: the same pairing by stamp and
   the same leg tagging as the node, so the same pairs;
2. core.calibration.calibrate with the settings the live node had, which the
   node recorded on ``calibration/config`` (core.run_config: noise model,
   pairing timeout, IMU rate, and the texts of its plan, sensor spec and
   truth files, parsed as recorded; a copy of each is written to
   ``DIR/config/`` for a person to read, never read back). Options replace
   any of them: another noise model, a subset of legs (with one leg the
   result says which parameters that leg cannot determine), another spec;
3. ``DIR/calibration.yaml``, ``report.md`` and the plots, as the live run
   folder has them;
4. the re-estimate against the live result recorded in the bag
   (``calibration/result``): the same to 1e-9 relative when the estimator
   heard every pair the recorder did. If not, the estimator's recorded
   ErrorState stream (samples used at each stamp) says which pairs it did not
   have, and ``--as-live`` leaves them out when they are the first ones (an
   estimator that started listening after the plan started).

Memory stays flat whatever the bag's length: the kept pairs go to a spool
file in DIR, 72 bytes each, and calibrate reads them back in pieces.

Speed: the bag's MCAP chunks are scanned directly (calib_rig.bag.reader
``records``), and the three topics' few fields read at their CDR offsets;
each topic's first message is checked against rosbags' deserializer, and a
topic recorded with another definition of its type is decoded with the bag's
own (embedded) definition instead, so an old bag still replays when the
fields the replay reads are still there.

Evidence: every CRC of the bag is checked before anything is read (a damaged
chunk: one line naming the file, the chunk's index and byte offset and both
CRCs, exit status 1, nothing written), and calibration.yaml records the bag
(``evidence``: path, sha256 of its data files, message count, what its CRCs
verified; calib_rig.bag.evidence) and whether the run was complete (``run``):
a bag without motor/state DONE, such as the recovered bag of an aborted run,
is marked incomplete with the reason, and its overall verdict is
inconclusive, never pass (the per-parameter verdicts kept).

Bad input (not a bag, no cell topics, a truncated MCAP, a damaged chunk, a
type unknown or not the cell's) is one line naming the file and the problem,
exit status 1; the input is only ever read.

The modules, one job each (topic names and types: calib_rig.topics):

- ``cdr``: the three input topics' messages decoded (CDR offsets, or the bag's own definition);
- ``spool``: the kept pairs on disk (PairSpool);
- ``compare``: the re-estimate against the live result, and where they part;
- ``run``: the settings (recorded, or from the options) and ``replay()`` itself;
- ``cli``: the command line (``__main__`` runs it);
- ``errors``: ReplayError.
"""

from __future__ import annotations

from calib_rig.replay.cdr import EXPECTED_TYPES, TopicDecoder, make_decoder
from calib_rig.replay.cli import main, summary_lines
from calib_rig.replay.compare import AGREEMENT_RTOL, LiveComparison, compare_with_live, explain
from calib_rig.replay.errors import ReplayError
from calib_rig.replay.run import ReplayResult, ReplaySettings, recorded_config, replay
from calib_rig.replay.spool import PairSpool

__all__ = [
    'AGREEMENT_RTOL', 'EXPECTED_TYPES', 'LiveComparison', 'PairSpool', 'ReplayError', 'ReplayResult',
    'ReplaySettings', 'TopicDecoder', 'compare_with_live', 'explain', 'main', 'make_decoder', 'recorded_config',
    'replay', 'summary_lines',
]
