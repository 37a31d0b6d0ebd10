"""Typed errors of the bag subpackage. Each message names the file and the problem."""

from calib_rig.core.errors import CalibRigError


class BagError(CalibRigError):
    """A bag cannot be written, read, recovered or replayed."""


class MessageDefinitionError(BagError):
    """A message definition is missing, unparsable, or differs from the one a bag was recorded with."""
