"""Headless Chromium for the player page: Debian's ``chromium`` (``.ci/run`` installs it),
skipped with the reason where it cannot be had."""

from __future__ import annotations

import pytest
from view_testutil import Browser, find_browser


@pytest.fixture(scope="session")
def browser(tmp_path_factory) -> Browser:
    exe = find_browser()
    if exe is None:
        pytest.skip(
            "no headless Chromium: install Debian's `chromium` package "
            "(apt-get install -y chromium; .ci/run does) or set MOCAPKIT_CHROMIUM"
        )
    return Browser(exe, tmp_path_factory.mktemp("chromium-profile"))
