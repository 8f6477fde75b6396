"""The one backend switch (mocapkit._backend)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

from mocapkit import _backend
from mocapkit._backend import backend, core, current, has_core
from mocapkit.errors import MocapkitError


def test_python_block_uses_the_references_and_restores():
    before = current()
    with backend("python"):
        assert core() is None and current() == "python"
        with backend("python"):  # nested
            assert core() is None
        assert core() is None
    assert current() == before


def test_core_block(monkeypatch):
    if has_core():
        with backend("python"), backend("core"):  # the inner block wins
            assert core() is not None
    else:
        with pytest.raises(MocapkitError, match="not built"):
            with backend("core"):
                pass


def test_a_bad_name_says_which_are_known():
    with pytest.raises(MocapkitError, match="core, python"):
        with backend("cuda"):
            pass


def test_the_switch_is_per_context_not_global():
    """A block's choice does not leak into another thread running meanwhile."""
    seen = []
    go, done = threading.Event(), threading.Event()

    def other():
        go.wait()
        seen.append(current())
        done.set()

    t = threading.Thread(target=other)
    t.start()
    with backend("python"):
        go.set()
        done.wait(10)
    t.join()
    assert seen == ["core" if has_core() else "python"]


def test_the_environment_variable_is_read_at_import():
    env = {**os.environ, "MOCAPKIT_NO_CORE": "1"}
    code = "from mocapkit._backend import current; print(current())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "python"
    assert _backend._DEFAULT in _backend.BACKENDS
