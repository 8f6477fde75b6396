"""The real captures the tests read: one folder, one registry (issue 17).

The folder is ``../shared/data`` beside the repository, or ``$MOCAPKIT_TEST_DATA``.
``tests/data_registry.sha256`` lists every file of it that a test reads, with its sha256,
in ``sha256sum``'s line format, like pooch's registry in scikit-image or movement, but
local: nothing is downloaded.

- a registered file that is absent skips the test that asks for it, saying which;
- a registered file whose content changed fails the test: ``sha256 of X changed:
  expected ..., got ...`` (a test's figures would otherwise move silently);
- a file that is not registered fails too, printing the line to add.

Each file is hashed once per session, when a test first asks for it (the cache is keyed
by size and modification time, so a file rewritten during the session is hashed again).
``python tests/_data.py`` prints the registry's lines for the files present, to refresh it
after an intended change of the data.
"""

from __future__ import annotations

import fnmatch
import hashlib
import os
import sys
from pathlib import Path

import pytest

ENV = "MOCAPKIT_TEST_DATA"  # another copy of the folder (an empty one: everything skips)
REGISTRY_FILE = Path(__file__).resolve().with_name("data_registry.sha256")


def _default_folder() -> Path:
    if os.environ.get(ENV):
        return Path(os.environ[ENV]).resolve()
    return Path(__file__).resolve().parents[1].parent / "shared" / "data"


DATA = _default_folder()  # read at each call: tests of this module point it elsewhere


def read_registry(path: Path = REGISTRY_FILE) -> dict[str, str]:
    """``{relative path: sha256}`` of a registry file (``#`` starts a comment)."""
    out: dict[str, str] = {}
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        digest, _, rel = line.partition("  ")
        if len(digest) != 64 or not rel or rel in out:
            raise ValueError(f"{path}:{n}: not `<sha256>  <path>` or a repeated path")
        out[rel] = digest
    return out


REGISTRY = read_registry()
_HASHES: dict[tuple[str, int, int], str] = {}  # (path, size, mtime_ns) -> sha256


def sha256(path: Path) -> str:
    """The file's sha256, computed once per session (while it is not rewritten)."""
    st = path.stat()
    key = (str(path), st.st_size, st.st_mtime_ns)
    if key not in _HASHES:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        _HASHES[key] = h.hexdigest()
    return _HASHES[key]


def _expected(rel: str) -> str:
    if rel not in REGISTRY:
        path = DATA / rel
        line = f"{sha256(path)}  {rel}" if path.is_file() else f"<sha256>  {rel}"
        pytest.fail(f"{rel} is not in {REGISTRY_FILE.name}: add the line `{line}`", pytrace=False)
    return REGISTRY[rel]


def missing_reason(rel: str) -> str:
    """Why a test that reads ``rel`` skips."""
    return (
        f"real data not available: {DATA / rel} ({DATA} is absent or incomplete; "
        f"${ENV} names another copy)"
    )


def available(rel: str) -> bool:
    """Whether the registered file ``rel`` is there (its content is not checked)."""
    _expected(rel)
    return (DATA / rel).is_file()


def data_path(rel: str) -> Path | None:
    """The registered file ``rel`` of the data folder, checked against its sha256;
    ``None`` when it is absent."""
    expected = _expected(rel)
    path = DATA / rel
    if not path.is_file():
        return None
    got = sha256(path)
    if got != expected:
        pytest.fail(
            f"sha256 of {rel} changed: expected {expected}, got {got} "
            f"({path}; if the change is meant, update {REGISTRY_FILE.name})",
            pytrace=False,
        )
    return path


def data_file(rel: str) -> Path:
    """The registered file ``rel``, checked, or a skip saying that it is missing."""
    path = data_path(rel)
    if path is None:
        pytest.skip(missing_reason(rel))
    return path


def registered(*patterns: str) -> list[str]:
    """The registered paths matching any of the ``fnmatch`` ``patterns``, sorted
    (``*`` also crosses ``/``)."""
    return sorted(r for r in REGISTRY if any(fnmatch.fnmatchcase(r, p) for p in patterns))


if __name__ == "__main__":  # the registry's lines for the files present
    for rel in sorted(REGISTRY) if len(sys.argv) < 2 else sys.argv[1:]:
        path = DATA / rel
        print(f"{sha256(path)}  {rel}" if path.is_file() else f"# absent: {rel}")
