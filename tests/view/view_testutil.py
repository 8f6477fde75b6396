"""Helpers of the player-page tests: headless Chromium and its network log."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "chrome")
WINDOW = (1200, 900)


def find_browser() -> str | None:
    env = os.environ.get("MOCAPKIT_CHROMIUM")
    if env:
        return env
    return next((p for p in map(shutil.which, BROWSERS) if p), None)


class Browser:
    """Runs ``chromium --headless`` on a local page: no network (every host name resolves
    to nothing), software WebGL, a fresh profile."""

    def __init__(self, exe: str, profile: Path):
        self.exe = exe
        self.profile = profile

    def run(self, page: Path, *args: str, fragment: str = "", timeout: float = 90) -> str:
        cmd = [
            self.exe,
            "--headless",
            "--no-sandbox",
            "--disable-gpu-sandbox",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--host-resolver-rules=MAP * ~NOTFOUND",
            "--no-first-run",
            "--disable-extensions",
            "--disable-background-networking",
            f"--user-data-dir={self.profile}",
            f"--window-size={WINDOW[0]},{WINDOW[1]}",
            *args,
            page.resolve().as_uri() + fragment,
        ]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if res.returncode != 0:
            raise AssertionError(f"chromium failed ({res.returncode}): {res.stderr[-2000:]}")
        return res.stdout

    def dump_dom(self, page: Path, fragment: str = "") -> str:
        return self.run(page, "--dump-dom", fragment=fragment)

    def screenshot(self, page: Path, png: Path, fragment: str = "") -> Path:
        self.run(page, f"--screenshot={png}", fragment=fragment)
        assert png.exists(), "chromium wrote no screenshot"
        return png


def page_requests(netlog: Path) -> list[str]:
    """URLs other than ``file:``/``data:`` that a page (not the browser itself) asked for,
    from a ``--log-net-log`` file: requests whose site for cookies is the local page."""

    log = json.loads(netlog.read_text())
    start = log["constants"]["logEventTypes"]["URL_REQUEST_START_JOB"]
    out = []
    for e in log["events"]:
        p = e.get("params") or {}
        if e.get("type") != start or "file://" not in str(p.get("site_for_cookies", "")) + str(
            p.get("network_isolation_key", "")
        ):
            continue
        url = str(p.get("url", ""))
        if not url.startswith(("file:", "data:")):
            out.append(url)
    return out
