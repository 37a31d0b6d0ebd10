"""The replay's own error: its own module because the spool and the run both raise it."""

from __future__ import annotations

from calib_rig.bag.errors import BagError


class ReplayError(BagError):
    """The replay cannot run: what is missing or wrong, naming the file."""
