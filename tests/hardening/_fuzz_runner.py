"""Child process of the fuzz test: imports mocapkit once, then runs ``mocapkit.cli.main``
on each mutated file in a forked grandchild under a time and memory cap, and prints one
JSON line per run: {"file", "argv", "status", "signal", "stderr", "leftovers"}.

Usage: ``python _fuzz_runner.py SECONDS MEMORY_BYTES OUT_DIR FILE...``
"""

from __future__ import annotations

import io
import json
import os
import resource
import signal
import sys
import traceback
from pathlib import Path


def _grandchild(argv: list[str], seconds: int, memory: int, err_path: str) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    signal.alarm(seconds)
    err = open(err_path, "w")  # noqa: SIM115 - closed by os._exit
    sys.stderr = err
    sys.stdout = io.StringIO()
    try:
        from mocapkit.cli import main

        code = main(argv)
    except BaseException:  # noqa: BLE001 - what the user would see as a traceback
        traceback.print_exc(file=err)
        code = 1
    err.flush()
    os._exit(int(code or 0))


def run(path: str, argv: list[str], seconds: int, memory: int, out: Path) -> dict:
    err_path = str(out / "stderr.txt")
    pid = os.fork()
    if pid == 0:
        _grandchild(argv, seconds, memory, err_path)
    _, status = os.waitpid(pid, 0)
    stderr = Path(err_path).read_text(errors="replace")
    leftovers = sorted(p.name for p in out.iterdir() if ".tmp" in p.name)
    for p in out.iterdir():
        p.unlink()
    return {
        "file": path,
        "argv": argv[:1],
        "status": os.WEXITSTATUS(status) if os.WIFEXITED(status) else None,
        "signal": os.WTERMSIG(status) if os.WIFSIGNALED(status) else None,
        "stderr": stderr[-1500:],
        "leftovers": leftovers,
    }


def main() -> None:
    seconds, memory, out = int(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3])
    import mocapkit.cli  # noqa: F401 - imported once, shared by every fork
    import mocapkit.io  # noqa: F401

    for path in sys.argv[4:]:
        other = "o.trc" if path.lower().endswith(".c3d") else "o.c3d"
        for argv in (["info", path], ["convert", path, str(out / other)]):
            print(json.dumps(run(path, argv, seconds, memory, out)), flush=True)


if __name__ == "__main__":
    main()
