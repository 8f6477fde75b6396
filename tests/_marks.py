"""Marks shared by the test modules (this folder is on sys.path, as for ``_data``)."""

from __future__ import annotations

import pytest

from mocapkit import _backend

# parity tests of a C++ routine against its NumPy twin need the extension
needs_core = pytest.mark.skipif(
    _backend.core() is None,
    reason="the C++ extension is not built or is disabled (MOCAPKIT_NO_CORE)",
)
