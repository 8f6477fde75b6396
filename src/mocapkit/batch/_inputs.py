"""The trials of a batch: files, folders (searched recursively) and globs, and where each
one's output goes (the inputs' layout mirrored under the output folder)."""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from mocapkit.errors import MocapkitError

__all__ = ["FOLDER_SUFFIXES", "TrialPath", "find_trials"]

FOLDER_SUFFIXES = (".c3d", ".trc")  # what a folder search takes
_READABLE = (".c3d", ".trc", ".txt", ".csv")  # what a named file may be
_POINTCLOUD = (".txt", ".csv")


@dataclass(frozen=True)
class TrialPath:
    """One input file and its place in the output folder.

    Attributes
    ----------
    input : Path
        Absolute path of the input.
    rel : PurePosixPath
        Its path relative to the inputs' root: the output is ``out_dir / rel`` (a
        point-cloud text input, which cannot hold labels, gives a ``.c3d``).
    """

    input: Path
    rel: PurePosixPath

    def output(self, out_dir: Path) -> Path:
        rel = self.rel
        if rel.suffix.lower() in _POINTCLOUD:
            rel = rel.with_suffix(".c3d")
        return Path(out_dir, *rel.parts)


def _hidden(path: Path, base: Path) -> bool:
    return any(part.startswith(".") for part in path.relative_to(base).parts)


def _folder_files(folder: Path, exclude: Path | None) -> list[Path]:
    """The .c3d/.trc files under ``folder`` (any case), without hidden ones (temporary
    outputs) or those under ``exclude`` (the output folder)."""
    out = []
    for root, dirs, files in os.walk(folder):
        dirs.sort()
        for name in sorted(files):
            path = Path(root, name).resolve()
            if path.suffix.lower() not in FOLDER_SUFFIXES or _hidden(path, folder):
                continue
            if exclude is not None and path.is_relative_to(exclude):
                continue
            out.append(path)
    return out


def _expand(arg: str, exclude: Path | None) -> list[tuple[Path, Path]]:
    """(file, base) pairs of one argument: the base is the folder its layout is kept from."""
    path = Path(arg)
    if path.is_dir():
        base = path.resolve()
        files = _folder_files(base, exclude)
        if not files:
            raise MocapkitError("holds no .c3d or .trc files", arg)
        return [(f, base) for f in files]
    if path.is_file():
        if path.suffix.lower() not in _READABLE:
            raise MocapkitError(
                f"unknown file type {path.suffix!r} (use .c3d, .trc, .txt or .csv)", arg
            )
        path = path.resolve()
        return [(path, path.parent)]
    if glob.has_magic(arg):
        matches = sorted(glob.glob(arg, recursive=True))
        pairs = [pair for m in matches for pair in _expand_match(m, exclude)]
        if not pairs:
            raise MocapkitError("no .c3d or .trc files match", arg)
        return pairs
    raise MocapkitError("no such file or folder", arg)


def _expand_match(match: str, exclude: Path | None) -> list[tuple[Path, Path]]:
    path = Path(match)
    if path.is_dir():
        base = path.resolve()
        return [(f, base) for f in _folder_files(base, exclude)]
    if path.suffix.lower() in _READABLE:
        path = path.resolve()
        if exclude is None or not path.is_relative_to(exclude):
            return [(path, path.parent)]
    return []


def find_trials(
    inputs: list[str | os.PathLike], out_dir: str | os.PathLike | None = None
) -> list[TrialPath]:
    """Expand files, folders and globs into trials, in order, each file once.

    Parameters
    ----------
    inputs : list of path or str
        Files (.c3d, .trc, point-cloud .txt/.csv), folders (searched recursively for
        .c3d/.trc) or glob patterns (``**`` recurses).
    out_dir : path, optional
        The output folder: files inside it are not inputs.

    Returns
    -------
    list of TrialPath
        ``rel`` relative to the common parent of the inputs (for a folder input, to the
        folder itself).

    Raises
    ------
    MocapkitError
        No inputs, a path that does not exist, a glob matching nothing, an unknown type.
    """
    if not inputs:
        raise MocapkitError("no inputs: give files, folders or globs (or a manifest)")
    exclude = None if out_dir is None else Path(out_dir).resolve()
    pairs: dict[Path, Path] = {}
    for arg in inputs:
        for file, base in _expand(os.fspath(arg), exclude):
            pairs.setdefault(file, base)
    root = Path(os.path.commonpath([str(b) for b in pairs.values()]))
    return [TrialPath(f, PurePosixPath(f.relative_to(root).as_posix())) for f in pairs]
