"""Atomic output: write to a temporary file beside the target, then rename."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from mocapkit.errors import MocapkitError


def check_not_input(path: Path, source: dict) -> None:
    """Refuse to overwrite the file a trial was read from: inputs are never modified."""
    src = source.get("path")
    if src and Path(src).exists() and path.exists() and path.samefile(src):
        raise MocapkitError("refusing to overwrite the input file; choose another output",
                            path)


def check_output_path(path: Path) -> None:
    """An output must go to an existing folder and must not be a folder itself."""
    if not path.parent.exists():
        raise MocapkitError(f"output folder {str(path.parent)!r} does not exist", path)
    if path.is_dir():
        raise MocapkitError("is an existing folder, not a file name for the output", path)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path; on success it replaces ``path``, on failure it vanishes."""
    path = Path(path)
    check_output_path(path)
    # The temporary name keeps the suffix, in lower case: ezc3d appends ".c3d" otherwise.
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix.lower()}",
                               dir=path.parent)
    os.close(fd)
    # mkstemp makes the file private (0600); an output should get the user's usual mode.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
