"""Every failure class of issue 13, made from real files of ../shared/data by
:mod:`corpus`, stays fixed: no traceback, no signal, no hang, one stderr line naming the
file on exit 2, no partial output, no input modified, and no wrong result (corrupt data
accepted, data lost, output unreadable).

By default the first command of each case runs; ``MOCAPKIT_HARDENING_FULL=1`` runs all of
them (``python tests/hardening/table.py`` prints the whole table).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from corpus import build_corpus  # noqa: E402
from harness import run_case  # noqa: E402

from _data import DATA  # noqa: E402  (the shared data folder)

FULL = bool(os.environ.get("MOCAPKIT_HARDENING_FULL"))


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    if not DATA.exists():
        pytest.skip(f"real data not available: {DATA} (../shared/data is absent)")
    return build_corpus(tmp_path_factory.mktemp("corpus"))


@pytest.mark.parametrize("cls", range(1, 10))
def test_failure_class_stays_fixed(cases, cls):
    mine = [c for c in cases if c.cls == cls and not c.known]
    if not mine:
        pytest.skip(f"no real file of class {cls} in {DATA}")
    bad = []
    for case in mine:
        if not FULL:
            case.commands = case.commands[:1]
        for argv, o in zip(case.commands, run_case(case), strict=True):
            if o.kind not in ("clean2", "ok", "terminated") or o.wrong or o.partial or o.modified:
                bad.append(
                    f"{case.name} {argv[:2]}: {o.kind} {o.wrong} "
                    f"{'partial ' if o.partial else ''}"
                    f"{'modified ' if o.modified else ''}{o.stderr[-300:]!r}"
                )
    assert not bad, "\n".join(bad)
