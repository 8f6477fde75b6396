"""Access to the optional C++ extension: the one backend switch.

Every routine of ``mocapkit._core`` has a NumPy reference; callers ask :func:`core`
and fall back to the reference when it returns ``None``. Which one runs is chosen in one
place:

- the environment variable ``MOCAPKIT_NO_CORE=1``, read once when mocapkit is imported,
  selects the NumPy references for the whole process;
- :func:`backend` selects one for a block of code (and the threads and tasks it starts
  through :mod:`contextvars`), as the tests do to compare the two.

Examples
--------
>>> from mocapkit._backend import backend, core
>>> with backend("python"):
...     core() is None
True
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from types import ModuleType

from mocapkit.errors import MocapkitError

try:
    from mocapkit import _core as _extension
except ImportError:  # the package still works, just slower
    _extension = None

BACKENDS = ("core", "python")
# MOCAPKIT_NO_CORE, read once: a process runs one backend unless a block asks otherwise
_DEFAULT = "python" if os.environ.get("MOCAPKIT_NO_CORE", "") not in ("", "0") else "core"
_chosen: ContextVar[str | None] = ContextVar("mocapkit_backend", default=None)


def core() -> ModuleType | None:
    """Return the compiled extension, or ``None`` when it is missing or the NumPy
    references are selected (:func:`backend`, ``MOCAPKIT_NO_CORE``)."""
    if (_chosen.get() or _DEFAULT) == "python":
        return None
    return _extension


def has_core() -> bool:
    """Whether the compiled extension is importable (regardless of the switch)."""
    return _extension is not None


def current() -> str:
    """The backend in force here: ``"core"`` (when built) or ``"python"``."""
    return "core" if core() is not None else "python"


@contextmanager
def backend(name: str) -> Iterator[None]:
    """Run a block with the C++ core (``"core"``) or the NumPy references
    (``"python"``).

    Parameters
    ----------
    name : {"core", "python"}

    Raises
    ------
    MocapkitError
        For another name, or ``"core"`` when the extension is not built.
    """
    if name not in BACKENDS:
        raise MocapkitError(f"backend must be one of {', '.join(BACKENDS)}, got {name!r}")
    if name == "core" and _extension is None:
        raise MocapkitError("backend 'core': the C++ extension is not built")
    token = _chosen.set(name)
    try:
        yield
    finally:
        _chosen.reset(token)
