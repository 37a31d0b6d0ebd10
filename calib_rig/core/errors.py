"""Typed errors of the pure core. Each message names the file, key or value at fault."""


class CalibRigError(Exception):
    """Base of every error the cell raises on purpose."""


class ParameterFileError(CalibRigError):
    """A truth, plan, spec or parameter file is missing, malformed or out of range."""


class PlanError(ParameterFileError):
    """A test plan is malformed or asks for something unsafe."""


class SpeedLimitError(CalibRigError):
    """A speed above the largest safe speed was asked for."""


class EstimatorError(CalibRigError):
    """The estimate is numerically broken (covariance not SPD, non-finite state)."""
