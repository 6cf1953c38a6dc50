"""One exception tree for ftaudit; only ``cli.py`` turns these into a line and an exit code.

::

    FtauditError                exit 1  (generic)
    ├── ConfigError             exit 2  bad cell file or CLI flag
    ├── InputError              exit 3  unreadable / empty / unsupported log, missing topic
    ├── ModelError              exit 4  unknown robot, bad URDF/DH, joint names that do not match
    ├── AnalysisError           exit 5  the data cannot support the analysis (too short, no overlap)
    └── ReportError             exit 6  an output cannot be written

    NotInBlocks (InputError, or ConfigError for a margin too short): what the analysis in time
    blocks does not take, though the whole-log analysis does.

Library errors (rosbags, mcap, pinocchio) are wrapped at the stage boundary with
``raise X(msg) from err``. A message names the thing, what was expected, what was found and what
to do.
"""

from __future__ import annotations


class FtauditError(Exception):
    """Base of every error ftaudit raises on purpose."""

    exit_code = 1


class ConfigError(FtauditError):
    """The cell file or a command-line option is invalid."""

    exit_code = 2


class InputError(FtauditError):
    """A log cannot be read, is empty, or lacks what the analysis needs."""

    exit_code = 3


class ModelError(FtauditError):
    """The robot model cannot be built or does not match the log."""

    exit_code = 4


class AnalysisError(FtauditError):
    """The data cannot support the requested analysis."""

    exit_code = 5


class ReportError(FtauditError):
    """An output file cannot be written."""

    exit_code = 6


class NotInBlocks(InputError):
    """A log the analysis in time blocks does not take (the whole-log analysis does)."""


class MarginTooShort(ConfigError):
    """Time blocks whose margins are too short for the log's stamps."""
