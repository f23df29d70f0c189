"""Errors the toolkit raises on bad input.

Every error a user can cause derives from :class:`Vla0Error`; the CLI prints its message as one
line and exits 2, so messages must name the file, topic, field or value at fault.
"""

from __future__ import annotations


class Vla0Error(Exception):
    """Bad input or configuration: the message says what and where."""


class StatsError(Vla0Error):
    """Statistics could not be computed, merged or loaded."""


class CodecError(Vla0Error):
    """Actions could not be encoded with the given stats and settings."""


class SchemaError(Vla0Error):
    """A file the toolkit reads does not match its JSON Schema."""


class CurationError(Vla0Error):
    """A filter, task map or instruction a conversion was given does not fit its recordings:
    refused before anything is kept (the run's partial work is removed)."""


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that a run stops the way Ctrl-C stops it: its pools
    shut down, its temporary files removed; the command line exits 143. Not an ``Exception``
    (nothing that handles errors takes it for one), nor a ``KeyboardInterrupt`` (which the
    command-line parser turns into exit 130)."""


class Vla0Warning(UserWarning):
    """Input that was read, but not as it stands (repaired, guessed or partly unused): the
    command line prints it as one line; Python code can filter it like any warning."""


def in_one_line(error: BaseException, limit: int = 300) -> str:
    """A library's error message for one of ours: its lines joined, at most ``limit`` characters."""
    return " ".join(str(error).split())[:limit]
