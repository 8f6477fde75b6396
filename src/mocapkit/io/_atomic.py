"""Atomic output: write to a temporary file beside the target, then rename.

An output that is a symbolic link is followed: the file it points to is replaced and the
link stays. An output that is a character device or a named pipe (``/dev/null``,
``/dev/stdout``) is written in place, never replaced by a regular file. Other special
files are refused.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from mocapkit.errors import MocapkitError


def check_not_input(path: Path, source: dict) -> None:
    """Refuse to overwrite the file a trial was read from: inputs are never modified."""
    src = source.get("path")
    if src and Path(src).exists() and path.exists() and path.samefile(src):
        raise MocapkitError("refusing to overwrite the input file; choose another output", path)


def is_stream(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a character device or a named pipe: written in place."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISCHR(mode) or stat.S_ISFIFO(mode)


def check_output_path(path: str | os.PathLike) -> None:
    """An output must go to an existing, writable folder and must not be a folder or a
    special file itself (character devices and pipes are written in place)."""
    path = Path(path)
    real = Path(os.path.realpath(path))
    if is_stream(real):
        return
    if not real.parent.exists():
        raise MocapkitError(f"output folder {str(path.parent)!r} does not exist", path)
    if real.is_dir():
        raise MocapkitError("is an existing folder, not a file name for the output", path)
    if real.exists() and not real.is_file():
        raise MocapkitError("is a special file (not a regular file); refusing to replace it", path)
    if not os.access(real.parent, os.W_OK | os.X_OK):
        raise MocapkitError(f"output folder {str(real.parent)!r} is not writable", path)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path; on success it replaces ``path``, on failure it vanishes.

    Errors of the file system while writing (a full disk, a file size limit) are raised
    as :class:`~mocapkit.MocapkitError` naming ``path``, never the temporary file.
    """
    path = Path(path)
    check_output_path(path)
    real = Path(os.path.realpath(path))
    if is_stream(real):
        with _named(path):
            yield real
        return
    # The temporary name keeps the suffix, in lower case: ezc3d appends ".c3d" otherwise.
    fd, tmp = tempfile.mkstemp(
        prefix=f".{real.stem}.", suffix=f".tmp{real.suffix.lower()}", dir=real.parent
    )
    os.close(fd)
    # mkstemp makes the file private (0600); an output should get the user's usual mode.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        with _named(path):
            yield Path(tmp)
            os.replace(tmp, real)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


@contextlib.contextmanager
def _named(path: Path) -> Iterator[None]:
    """File-system errors inside become a MocapkitError that names the output."""
    try:
        yield
    except MocapkitError as exc:
        if exc.path is not None and ".tmp" in Path(exc.path).name:
            raise MocapkitError(exc.reason, path) from None
        raise
    except OSError as exc:
        raise MocapkitError(f"cannot write ({exc.strerror or exc})", path) from None
