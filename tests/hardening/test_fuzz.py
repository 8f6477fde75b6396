"""Seeded mutations of small real C3D and TRC files through `info` and `convert` (to the
other format), each run
in its own forked process under a time and memory cap: no signal, no traceback, no hang,
no temporary file left. The same seeds give the same cases; bounded to well under a
minute. ``MOCAPKIT_FUZZ_CASES=N`` runs N mutations per file instead of the default."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from pathlib import Path

import pytest

from _data import data_file

HERE = Path(__file__).resolve().parent
SOURCES = [
    "btkdata/Input/C3DSamples/c3d.org/sample02/pc_real.c3d",
    "ezc3d-testFiles/Optotrak.c3d",
    "btkdata/Input/TRCSamples/MOTEK/ballet_reduced.trc",
]
CASES = int(os.environ.get("MOCAPKIT_FUZZ_CASES", "8"))
SECONDS = 20  # per run: the slowest clean run of these files takes well under 2 s
MEMORY = 3 << 30


def _mutate_c3d(data: bytes, rng: random.Random) -> bytes:
    """Flip, set or cut bytes, mostly in the header and the parameter section."""
    out = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        params_end = min(len(out), 512 * max(out[0] + 10, 3))
        how = rng.random()
        at = rng.randrange(params_end if rng.random() < 0.85 else len(out))
        if how < 0.4:
            out[at] = rng.choice((0, 0xFF, 0x7F, 0x80, 1, rng.randrange(256)))
        elif how < 0.7:
            out[at] ^= 1 << rng.randrange(8)
        elif how < 0.85:
            out[at : at + 4] = rng.randbytes(4)
        elif len(out) > 513:
            del out[rng.randrange(512, len(out)) :]
    return bytes(out)


_CELLS = ["", "nan", "1e400", "-inf", "abc", "1e308", "0", "\x00", "9" * 400, "1,5"]


def _mutate_trc(text: str, rng: random.Random) -> str:
    """Delete, repeat or garble lines and cells."""
    lines = text.splitlines()
    for _ in range(rng.randint(1, 4)):
        k = rng.randrange(min(len(lines), 12) if rng.random() < 0.6 else len(lines))
        how = rng.random()
        if how < 0.25:
            del lines[k]
        elif how < 0.4:
            lines.insert(k, lines[k])
        elif how < 0.85:
            cells = lines[k].split("\t")
            cells[rng.randrange(len(cells))] = rng.choice(_CELLS)
            lines[k] = "\t".join(cells)
        else:
            lines = lines[: k + 1]
            lines[-1] = lines[-1][: rng.randrange(len(lines[-1]) + 1)]
    return "\n".join(lines) + ("\n" if rng.random() < 0.8 else "")


def _corpus(folder: Path) -> list[Path]:
    paths = []
    for rel in SOURCES:
        src = data_file(rel)
        for seed in range(CASES):
            rng = random.Random(f"{rel}:{seed}")
            dest = folder / f"{src.stem}_{seed}{src.suffix.lower()}"
            if src.suffix.lower() == ".c3d":
                dest.write_bytes(_mutate_c3d(src.read_bytes(), rng))
            else:
                dest.write_text(_mutate_trc(src.read_text(), rng))
            paths.append(dest)
    return paths


def test_fuzz_no_signal_no_traceback_no_hang(tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    paths = _corpus(inputs)
    before = {p: p.read_bytes() for p in paths}
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("MOCAPKIT_DEBUG", None)
    p = subprocess.run(
        [
            sys.executable,
            str(HERE / "_fuzz_runner.py"),
            str(SECONDS),
            str(MEMORY),
            str(out),
            *map(str, paths),
        ],
        capture_output=True,
        text=True,
        timeout=max(300, 4 * SECONDS * len(paths)),
        env=env,
    )
    rows = [json.loads(s) for s in p.stdout.splitlines() if s.startswith("{")]
    assert len(rows) == 2 * len(paths), p.stderr[-2000:]
    bad = []
    for r in rows:
        lines = [s for s in r["stderr"].splitlines() if s.strip()]
        if r["signal"] == 14:
            bad.append((r["file"], r["argv"], f"hang (> {SECONDS} s)"))
        elif r["signal"] is not None:
            bad.append((r["file"], r["argv"], f"signal {r['signal']}"))
        elif "Traceback" in r["stderr"]:
            bad.append((r["file"], r["argv"], lines[-1]))
        elif r["status"] not in (0, 2):
            bad.append((r["file"], r["argv"], f"exit {r['status']}"))
        elif r["status"] == 2 and len([s for s in lines if "warning" not in s]) != 1:
            bad.append((r["file"], r["argv"], f"{len(lines)} lines on stderr"))
        elif r["leftovers"]:
            bad.append((r["file"], r["argv"], f"left {r['leftovers']}"))
    assert not bad, "\n".join(map(str, bad))
    assert all(p.read_bytes() == b for p, b in before.items()), "an input was modified"


@pytest.mark.parametrize("seed", range(3))
def test_mutations_are_reproducible(seed):
    data = bytes(range(256)) * 40
    data = bytes([2]) + data[1:]
    a = _mutate_c3d(data, random.Random(seed))
    assert a == _mutate_c3d(data, random.Random(seed))
