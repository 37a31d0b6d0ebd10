"""Typed errors of the bag subpackage. Each message names the file and the problem."""

from calib_rig.core.errors import CalibRigError


class BagError(CalibRigError):
    """A bag cannot be written, read, recovered or replayed."""


class MessageDefinitionError(BagError):
    """A message definition is missing, unparsable, or differs from the one a bag was recorded with."""


class BagExistsError(BagError):
    """The output folder of a new bag exists already: a bag is never overwritten."""


class NotABagError(BagError):
    """The path is neither a rosbag2 folder nor an MCAP/sqlite3 bag file."""


class TruncatedBagError(BagError):
    """The MCAP file ends early (no footer or summary): its writer died; recover it."""


class MissingTopicsError(BagError):
    """The bag lacks topics the caller needs."""


class UnrecoverableBagError(BagError):
    """Nothing intact to rebuild a bag from."""


class CorruptBagError(BagError):
    """A CRC in the bag does not match its bytes: the file changed after it was written."""
