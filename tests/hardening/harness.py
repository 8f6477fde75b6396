"""Run one command of a corpus case in a child process under a time and memory cap, and
say what happened: exit code, signal, traceback, hang, partial output, input modified."""

from __future__ import annotations

import hashlib
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

TIME_LIMIT = 60.0  # s per command: far above what any corpus file needs once fixed
MEMORY_LIMIT = 4 << 30  # bytes of address space per command


@dataclass
class Outcome:
    """What one run did. ``kind`` is one of clean2, ok, traceback, signal, hang, message
    (exit 2 but not one line naming a file), other (another exit code)."""

    kind: str
    code: int
    stderr: str
    partial: bool = False
    modified: bool = False
    wrong: str = ""  # the check's complaint: data lost, unreadable output, accepted corrupt
    seconds: float = 0.0


def _limits(memory: int, fsize: int | None):
    def apply():
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    return apply


def _digest(paths) -> dict:
    out = {}
    for p in paths:
        p = Path(p)
        if p.is_file():
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def run_child(
    argv: list[str],
    *,
    timeout: float = TIME_LIMIT,
    memory: int = MEMORY_LIMIT,
    fsize: int | None = None,
    env: dict | None = None,
):
    """Run ``argv`` with limits; return (code or None on timeout, stdout, stderr, seconds)."""
    import time

    env = dict(os.environ if env is None else env)
    env.pop("MOCAPKIT_DEBUG", None)
    # counts of another checkout (the code before a fix) run with its path here
    if env.get("MOCAPKIT_HARDENING_PYTHONPATH"):
        env["PYTHONPATH"] = env["MOCAPKIT_HARDENING_PYTHONPATH"]
    env.setdefault("OMP_NUM_THREADS", "1")
    t0 = time.perf_counter()
    try:
        p = subprocess.run(
            argv,
            capture_output=True,
            text=True,
            timeout=timeout,
            env=env,
            preexec_fn=_limits(memory, fsize),
            errors="replace",
        )
    except subprocess.TimeoutExpired as exc:
        err = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else ""
        return None, "", err or "", time.perf_counter() - t0
    return p.returncode, p.stdout, p.stderr, time.perf_counter() - t0


def _names_file(line: str, paths: list[str]) -> bool:
    """Whether a one-line message names a file: one of the command's paths, or any
    path-looking token followed by a colon."""
    if any(p and p in line for p in paths):
        return True
    return bool(re.search(r"(^|\s)\S*[/.]\S*: ", line.split(": ", 1)[-1] + " ")) or bool(
        re.search(r"(^|\s)\S+\.(c3d|trc|txt|csv|toml|json|mars|vsk|xml)\b", line, re.I)
    )


def classify(code, stderr: str, paths: list[str]) -> str:
    if code is None:
        return "hang"
    if code < 0:
        return "signal"
    if "Traceback (most recent call last)" in stderr:
        return "traceback"
    if code == 0:
        return "ok"
    if code == 2:
        lines = [s for s in stderr.splitlines() if s.strip() and not _is_progress(s)]
        return "clean2" if len(lines) == 1 and _names_file(lines[0], paths) else "message"
    return "other"


def _is_progress(line: str) -> bool:
    return "\r" in line or bool(re.match(r"^\s*\d+%\|", line)) or "warning" in line.lower()


def run_command(case, argv: list[str], out: Path) -> Outcome:
    """Run one command of ``case``; ``out`` is an empty folder for its outputs."""
    argv = [a.replace("{out}", str(out)) for a in argv]
    before = _digest(case.inputs)
    if argv[0] == "python:":
        cmd = [sys.executable, "-c", _API_PRELUDE, str(out), argv[1]]
    else:
        cmd = [sys.executable, "-m", "mocapkit.cli", *argv]
    code, _, err, secs = run_child(
        cmd, fsize=case.limits.get("fsize"), timeout=case.limits.get("timeout", TIME_LIMIT)
    )
    paths = [a for a in argv if "/" in a] + [str(p) for p in case.inputs]
    kind = classify(code, err, paths)
    if kind == "message" and argv[0] == "python:" and len(err.strip().splitlines()) == 1:
        kind = "clean2"  # the Python API raised MocapkitError: no file to name
    leftovers = [p for p in out.iterdir() if ".tmp" in p.name] if out.exists() else []
    partial = bool(leftovers) or (
        kind not in ("ok",) and any(p.is_file() and not p.is_symlink() for p in out.iterdir())
    )
    modified = _digest(case.inputs) != before
    return Outcome(
        kind, -999 if code is None else code, err[-2000:], partial, modified, seconds=secs
    )


_API_PRELUDE = """
import sys
from pathlib import Path
out = Path(sys.argv[1])
from mocapkit.errors import MocapkitError
try:
    exec(sys.argv[2])
except MocapkitError as exc:
    print(f"api: {exc}", file=sys.stderr)
    sys.exit(2)
"""


def run_check(case, out: Path) -> str:
    """Run the case's check in a child; return its complaint or ``""``."""
    if not case.check:
        return ""
    src = "import sys\nfrom pathlib import Path\nout = Path(sys.argv[1])\n" + case.check
    code, _, err, _ = run_child([sys.executable, "-c", src, str(out)], timeout=120)
    if code == 0:
        return ""
    tail = [s for s in err.strip().splitlines() if s.strip()]
    return tail[-1][:200] if tail else f"check exit {code}"


SAME_CHECK = """
import numpy as np, mocapkit.io
a = mocapkit.io.read(SAME); b = mocapkit.io.read(INPUT)
assert a.positions.shape == b.positions.shape, f'shape {b.positions.shape} != {a.positions.shape}'
d = np.abs(a.positions - b.positions)
assert np.array_equal(np.isnan(a.positions), np.isnan(b.positions)), 'missing samples differ'
assert np.nanmax(d, initial=0) < 1e-3, f'coordinates off by {np.nanmax(d):.1f}'
"""


def judge(case, argv: list[str], o: Outcome, out: Path) -> Outcome:
    """Compare an outcome with what the case expects; fill ``o.wrong``."""
    exp = case.expect
    if exp == "killed":
        if o.code in (-15, 143):
            o.kind = "terminated"
        return o
    if o.kind in ("traceback", "signal", "hang"):
        return o
    if exp == "refuse" and o.kind == "ok":
        o.wrong = "accepted"
    elif exp == "ok" and o.kind != "ok":
        last = o.stderr.strip().splitlines()[-1][:160] if o.stderr.strip() else o.code
        o.wrong = f"refused: {last}"
    elif exp == "refuse_or_same" and o.kind == "ok":
        src = case.check + f"\nINPUT = {str(case.inputs[0])!r}\n" + SAME_CHECK
        o.wrong = run_check(_With(case, src), out)
        return o
    if o.kind == "ok" and case.check and exp in ("ok", "either"):
        o.wrong = run_check(case, out)
    return o


class _With:
    def __init__(self, case, check):
        self.check = check
        self.inputs = case.inputs


def run_case(case) -> list[Outcome]:
    outcomes = []
    for argv in case.commands:
        out = Path(tempfile.mkdtemp(prefix="mk_hard_"))
        try:
            o = run_command(case, argv, out)
            outcomes.append(judge(case, argv, o, out))
        finally:
            shutil.rmtree(out, ignore_errors=True)
    return outcomes
