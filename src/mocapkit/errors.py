"""Errors that the command line reports as one line with exit code 2."""

from __future__ import annotations

import os


class MocapkitError(ValueError):
    """Bad input: a file or argument that mocapkit cannot use.

    Parameters
    ----------
    message : str
        What is wrong, in words a user understands.
    path : str or os.PathLike, optional
        The file at fault; it leads the message.
    """

    def __init__(self, message: str, path: str | os.PathLike | None = None):
        self.path = None if path is None else os.fspath(path)
        self.reason = message
        super().__init__(f"{self.path}: {message}" if self.path else message)


class InputFileError(MocapkitError):
    """A file that cannot be read: missing, truncated, malformed or absurd."""


class MocapkitWarning(UserWarning):
    """Something was wrong but no data was lost: damaged provenance, a bad parameter
    mocapkit ignored. The command line prints it as one line on stderr."""
