"""Errors that a user can cause and that the command line reports in one line, without a traceback."""

from __future__ import annotations

__all__ = [
    "CheckpointError",
    "ConfigError",
    "RlverifyError",
    "RunFolderError",
    "SaveError",
    "TrainingDiverged",
]


class RlverifyError(Exception):
    """Base class of rlverify's user-facing errors: the message alone says what went wrong."""


class ConfigError(RlverifyError, ValueError):
    """An argument, an environment or a configuration that rlverify cannot work with."""


class CheckpointError(RlverifyError, ValueError):
    """A checkpoint that is missing, truncated, foreign or made by an incompatible version."""


class TrainingDiverged(RlverifyError, FloatingPointError):
    """A loss became NaN or infinite during training; the message names the step."""


class RunFolderError(RlverifyError, OSError):
    """A run folder that cannot be used: another run holds it, or it cannot be made or written."""


class SaveError(RlverifyError, OSError):
    """A checkpoint or another run file that could not be written; the previous one is kept."""
