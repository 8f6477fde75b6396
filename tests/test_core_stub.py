"""The committed type stubs of the compiled module, ``src/mocapkit/_core.pyi``, are those
of the built module (issue 17): the build writes them with nanobind's stub generator
(``nanobind_add_stub`` in CMakeLists.txt) and installs them beside the module; where they
are not there, they are generated here. Skipped without the extension."""

from __future__ import annotations

import ast
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

from mocapkit import _backend

COMMITTED = Path(__file__).resolve().parents[1] / "src" / "mocapkit" / "_core.pyi"
REGENERATE = "python -m nanobind.stubgen -m mocapkit._core -o src/mocapkit/_core.pyi"


def _built_stub(tmp_path: Path) -> str:
    """The stub of the built module: the one the build installed beside it, else one
    generated now (nanobind installed), else a skip."""
    from mocapkit import _core

    installed = Path(_core.__file__).with_name("_core.pyi")
    if installed.is_file() and installed.resolve() != COMMITTED:
        return installed.read_text(encoding="utf-8")
    if importlib.util.find_spec("nanobind") is None:
        pytest.skip("no stub beside the built module and no nanobind to generate one")
    out = tmp_path / "_core.pyi"
    proc = subprocess.run(
        [sys.executable, "-m", "nanobind.stubgen", "-q", "-m", "mocapkit._core", "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    return out.read_text(encoding="utf-8")


@pytest.mark.skipif(not _backend.has_core(), reason="the C++ extension is not built")
def test_committed_stub_is_the_built_module_s(tmp_path):
    built = _built_stub(tmp_path)
    assert COMMITTED.is_file(), f"{COMMITTED} is missing: {REGENERATE}"
    assert COMMITTED.read_text(encoding="utf-8") == built, (
        f"{COMMITTED.name} differs from the built module's stub: rebuild, then {REGENERATE}"
    )


def test_committed_stub_names_every_routine_the_package_calls():
    """Without the extension too: the stub parses, and every ``core.x(`` / ``ext.x(`` of
    the package's sources is in it."""
    tree = ast.parse(COMMITTED.read_text(encoding="utf-8"))
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef | ast.ClassDef)}
    calls = {
        m
        for path in COMMITTED.parent.rglob("*.py")
        for m in re.findall(
            r"\b_?(?:core|ext)\.([A-Za-z_]\w*)\(", path.read_text(encoding="utf-8")
        )
    }
    assert {"Matcher", "rigid_fits", "advance", "sorted_pairs"} <= calls
    assert calls <= names, f"called but not in the stub: {sorted(calls - names)}"
