"""The operator script's exit status: one code per outcome, so a factory system can gate on it.

| code | outcome |
|---|---|
| 0 | PASS: every parameter within its tolerance at 2σ |
| 10 | FAIL: a parameter is out of tolerance |
| 11 | INCONCLUSIVE: an interval straddles a limit, or the run is incomplete (more data would decide) |
| 12 | NOT OBSERVABLE: the plan cannot determine every parameter |
| 20 | ABORTED: the run ended without a result: interlock, timeout, no operator to confirm a remount |
| 21 | NODE FAILURE: a process of the cell died or failed |
| 2 | BAD INPUT: refused at start (a file, key, parameter or port); nothing was started |
| 130 | INTERRUPTED: Ctrl-C or SIGTERM; the table was stopped first |
| 1 | an internal error (a bug): the message says where |
"""

from __future__ import annotations

import enum


class Outcome(enum.IntEnum):
    PASS = 0
    INTERNAL_ERROR = 1
    BAD_INPUT = 2
    FAIL = 10
    INCONCLUSIVE = 11
    NOT_OBSERVABLE = 12
    ABORTED = 20
    NODE_FAILURE = 21
    INTERRUPTED = 130


# calib_rig_msgs/CalibrationResult.VERDICT_* (0 pass, 1 fail, 2 inconclusive, 3 not observable) → outcome.
VERDICT_OUTCOMES = {0: Outcome.PASS, 1: Outcome.FAIL, 2: Outcome.INCONCLUSIVE, 3: Outcome.NOT_OBSERVABLE}
