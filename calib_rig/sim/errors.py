"""Typed errors of the simulated rig. Each message names the file, key or value at fault."""

from calib_rig.core.errors import CalibRigError, ParameterFileError


class SimError(CalibRigError):
    """Base of every error the simulator raises on purpose."""


class SimConfigError(SimError, ParameterFileError):
    """A rig configuration file or value is missing, unknown or out of range."""


class PtyServerError(SimError):
    """The pseudo-terminal server could not start or was used in the wrong state."""
