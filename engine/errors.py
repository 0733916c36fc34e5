"""One exception type for every problem a user can fix.

The CLI prints ``str(error)`` as a single line and exits with code 2; the editor shows it in a
dialog. Messages name the file and say what to do, so no traceback is ever needed.
"""
from __future__ import annotations

import os


class PanocompError(Exception):
    """A user-facing error: bad input, unsupported file, impossible request."""

    exit_code = 2

    def __init__(self, message: str, path: str | os.PathLike | None = None):
        self.path = None if path is None else os.fspath(path)
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path else message)


class InputError(PanocompError):
    """A file the user gave cannot be used as it is."""


class UsageError(PanocompError, ValueError):
    """An argument out of its range (an odd video width, a CRF of 99 …). It is a ValueError too, so
    library callers can catch it as one; the CLI reports it like bad input, while any other
    ValueError is a bug and reported as an internal error."""


class Cancelled(PanocompError):
    """The user cancelled a running task; nothing was written."""

    exit_code = 130

    def __init__(self, message: str = "cancelled"):
        super().__init__(message)
