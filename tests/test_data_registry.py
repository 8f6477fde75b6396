"""The test-data helper (tests/_data.py, issue 17): one folder, one registry of the files
the tests read with their sha256; an absent file skips, a changed one fails loudly, an
unregistered one fails with the line to add; hashes are computed once per session."""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

import _data

TESTS = Path(__file__).resolve().parent
REL = "some/capture.c3d"


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """A data folder of one registered file, and a registry naming it."""
    content = b"C3D" * 1000
    (tmp_path / "some").mkdir()
    (tmp_path / REL).write_bytes(content)
    monkeypatch.setattr(_data, "DATA", tmp_path)
    monkeypatch.setattr(
        _data, "REGISTRY", {REL: hashlib.sha256(content).hexdigest(), "some/absent.trc": "0" * 64}
    )
    return tmp_path


def test_a_registered_file_is_returned_checked(folder):
    assert _data.data_file(REL) == folder / REL
    assert _data.data_path(REL) == folder / REL
    assert _data.available(REL) and not _data.available("some/absent.trc")
    assert _data.registered("*.c3d") == [REL]
    assert _data.registered("some/*") == ["some/absent.trc", REL]


def test_an_absent_file_skips_saying_which(folder):
    assert _data.data_path("some/absent.trc") is None
    with pytest.raises(pytest.skip.Exception, match="real data not available: .*absent.trc"):
        _data.data_file("some/absent.trc")


def test_an_empty_folder_skips_everything(tmp_path, monkeypatch):
    monkeypatch.setattr(_data, "DATA", tmp_path)
    for rel in sorted(_data.REGISTRY)[:5]:
        with pytest.raises(pytest.skip.Exception, match=re.escape(str(tmp_path))):
            _data.data_file(rel)


def test_a_changed_file_fails_loudly(folder):
    (folder / REL).write_bytes(b"C3D" * 999 + b"XYZ")
    got = hashlib.sha256((folder / REL).read_bytes()).hexdigest()
    expected = _data.REGISTRY[REL]
    with pytest.raises(
        pytest.fail.Exception, match=f"sha256 of {REL} changed: expected {expected}, got {got}"
    ):
        _data.data_file(REL)
    with pytest.raises(pytest.fail.Exception, match="changed"):
        _data.data_path(REL)  # also where an absent file is no skip (the corpus)


def test_an_unregistered_file_fails_with_the_line_to_add(folder):
    (folder / "new.trc").write_text("PathFileType\t4\n")
    digest = hashlib.sha256((folder / "new.trc").read_bytes()).hexdigest()
    with pytest.raises(pytest.fail.Exception, match=f"add the line `{digest}  new.trc`"):
        _data.data_file("new.trc")
    with pytest.raises(pytest.fail.Exception, match="not in data_registry.sha256"):
        _data.available("other.trc")


def test_hashes_are_computed_once_per_session(folder, monkeypatch):
    _data.data_file(REL)
    calls = []
    real = hashlib.sha256
    monkeypatch.setattr(hashlib, "sha256", lambda *a: calls.append(a) or real(*a))
    for _ in range(3):
        _data.data_file(REL)
    assert calls == []
    path = folder / REL  # rewritten (same content, later mtime): hashed again
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    _data.data_file(REL)
    assert len(calls) == 1


def test_the_registry_is_well_formed(tmp_path):
    text = _data.REGISTRY_FILE.read_text(encoding="utf-8")
    lines = [line for line in text.splitlines() if line and not line.startswith("#")]
    rels = [line.split("  ", 1)[1] for line in lines]
    assert rels == sorted(rels) and len(set(rels)) == len(rels)
    assert all(re.fullmatch(r"[0-9a-f]{64}  \S+", line) for line in lines)
    assert _data.read_registry() == _data.REGISTRY
    for bad in ("abc  x\n", f"{'0' * 64}  x\n{'1' * 64}  x\n"):
        (tmp_path / "bad.sha256").write_text(bad)
        with pytest.raises(ValueError, match="not `<sha256>  <path>`"):
            _data.read_registry(tmp_path / "bad.sha256")


def test_every_registered_file_present_matches_its_sha256():
    """The whole registry at once (each test checks only the files it reads); a few
    tenths of a second for the ~90 MB of real data, a skip without the folder."""
    if not _data.DATA.is_dir():
        pytest.skip(f"real data not available: {_data.DATA} is absent")
    t = time.perf_counter()
    present = [rel for rel in _data.REGISTRY if (_data.DATA / rel).is_file()]
    changed = [rel for rel in present if _data.sha256(_data.DATA / rel) != _data.REGISTRY[rel]]
    assert not changed, f"sha256 changed (see tests/_data.py): {changed}"
    assert time.perf_counter() - t < 30.0


def test_the_env_var_points_the_helper_at_another_folder(tmp_path):
    """``MOCAPKIT_TEST_DATA=EMPTY``: every real-data test skips (here: one of them)."""
    env = dict(os.environ, MOCAPKIT_TEST_DATA=str(tmp_path))
    code = (
        "import _data, sys; assert _data.DATA == __import__('pathlib').Path(sys.argv[1])"
        ".resolve(); print(_data.data_path(sorted(_data.REGISTRY)[0]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)],
        cwd=TESTS,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "None"
