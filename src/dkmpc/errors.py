"""Every error a user can cause, as one family of exceptions.

The CLI prints the message of a :class:`DkmpcError` (no traceback) and exits 2.
Messages say what was expected and what was found.
"""


class DkmpcError(Exception):
    """Base class of every error a user can cause."""


class DataFormatError(DkmpcError):
    """A flight log or reference file is malformed (names the flight and field)."""


class ConfigError(DkmpcError):
    """A configuration value or file is invalid (unknown key, out of range)."""


class ModelFileError(DkmpcError):
    """A model file is truncated, foreign, or of an unsupported version."""


class SolverError(DkmpcError):
    """An optimisation problem could not be set up (not a run-time solve failure)."""


class PlantError(DkmpcError):
    """The plant was asked for something it cannot do (bad state, bad input)."""
