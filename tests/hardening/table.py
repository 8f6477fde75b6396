"""Count the outcomes of the hardening corpus: ``python tests/hardening/table.py [OUT.json]``.

Every command of every case runs in a child process (60 s, 4 GiB address space). Columns:
tried; clean exit 2 (one stderr line naming a file); ok (exit 0 where the case expects
it, or a corrupt file read exactly like the original); traceback; signal; hang; message
(exit 2 naming no file, or several lines); wrong (exit 0 on a corrupt input, data lost,
output unreadable, a good input refused); partial output; input modified.
"""

from __future__ import annotations

import collections
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from corpus import build_corpus  # noqa: E402
from harness import run_case  # noqa: E402

COLUMNS = (
    "tried",
    "clean2",
    "ok",
    "traceback",
    "signal",
    "hang",
    "message",
    "wrong",
    "partial",
    "modified",
)


def count(cases) -> tuple[dict, list]:
    table = collections.defaultdict(collections.Counter)
    rows = []
    for case in cases:
        for argv, o in zip(case.commands, run_case(case), strict=True):
            row = table[case.cls]
            row["tried"] += 1
            bad = o.kind in ("traceback", "signal", "hang", "message", "other")
            if o.wrong:
                row["wrong"] += 1
            elif o.kind in ("clean2", "ok", "terminated"):
                row["clean2" if o.kind == "clean2" else "ok"] += 1
            if bad:
                row[o.kind if o.kind != "other" else "message"] += 1
            row["partial"] += o.partial
            row["modified"] += o.modified
            last = o.stderr.strip().splitlines()[-1][:160] if o.stderr.strip() else ""
            rows.append(
                {
                    "case": case.name,
                    "class": case.cls,
                    "argv": argv[:2],
                    "kind": o.kind,
                    "code": o.code,
                    "wrong": o.wrong,
                    "partial": o.partial,
                    "modified": o.modified,
                    "seconds": round(o.seconds, 2),
                    "stderr": last,
                }
            )
            print(
                f"{case.name:38s} {argv[0][:10]:10s} {o.kind:10s} {o.code:5d} "
                f"{o.seconds:6.1f}s {'PARTIAL ' if o.partial else ''}"
                f"{'MODIFIED ' if o.modified else ''}{o.wrong[:70]} | {last[:90]}",
                flush=True,
            )
    return table, rows


def render(table: dict) -> str:
    lines = ["| class | " + " | ".join(COLUMNS) + " |", "|---" * (len(COLUMNS) + 1) + "|"]
    total = collections.Counter()
    for cls in sorted(table):
        total.update(table[cls])
        lines.append(f"| {cls} | " + " | ".join(str(table[cls][c]) for c in COLUMNS) + " |")
    lines.append("| all | " + " | ".join(str(total[c]) for c in COLUMNS) + " |")
    return "\n".join(lines)


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="mk_corpus_") as folder:
        cases = build_corpus(folder)
        table, rows = count(cases)
    print(render(table))
    if len(sys.argv) > 1:
        Path(sys.argv[1]).write_text(json.dumps({"table": table, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
