"""Access to the optional C++ extension.

Every routine of ``mocapkit._core`` has a NumPy reference; callers ask :func:`core`
and fall back to the reference when it returns ``None``. Setting the environment
variable ``MOCAPKIT_NO_CORE=1`` forces the fallback, which the tests use.
"""

from __future__ import annotations

import os
from types import ModuleType

try:
    from mocapkit import _core as _extension
except ImportError:  # the package still works, just slower
    _extension = None


def core() -> ModuleType | None:
    """Return the compiled extension, or ``None`` when it is missing or disabled."""
    if os.environ.get("MOCAPKIT_NO_CORE", "") not in ("", "0"):
        return None
    return _extension


def has_core() -> bool:
    """Whether the compiled extension is importable (regardless of the override)."""
    return _extension is not None
