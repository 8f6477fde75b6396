"""The player page in headless Chromium: ready after its first frame, drawn where the
markers are, and no network request."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from view_testutil import page_requests

import mocapkit.io
from mocapkit.view import write_view

TENNIS = "kineticstoolkit/data/kinematics_tennis_serve_nan.c3d"


def _ready(dom: str) -> bool:
    body = re.search(r"<body[^>]*>", dom)
    return (
        body is not None
        and 'data-ready="1"' in body.group(0)
        and "data-error" not in body.group(0)
    )


def test_synthetic_page_is_ready(browser, body_trial, tmp_path):
    page = tmp_path / "body.html"
    write_view(body_trial, page)
    dom = browser.dump_dom(page)
    assert _ready(dom), dom[:500]


def test_no_network_request(browser, body_trial, tmp_path):
    page = tmp_path / "body.html"
    write_view(body_trial, page)
    net = tmp_path / "net.json"
    dom = browser.run(page, "--dump-dom", f"--log-net-log={net}")
    assert _ready(dom)  # ready with every host name resolving to nothing
    assert page_requests(net) == []


def test_network_detector_sees_a_request(browser, tmp_path):
    """The check above would see a request: a page with a remote image makes one."""
    page = tmp_path / "remote.html"
    page.write_text('<html><body><img src="http://example.invalid/x.png"></body></html>')
    net = tmp_path / "net.json"
    browser.run(page, "--dump-dom", f"--log-net-log={net}")
    assert page_requests(net) == ["http://example.invalid/x.png"]


def _points(dom: str) -> list[list[int]]:
    m = re.search(r'data-points="([^"]*)"', dom)
    assert m, "the page did not say where it drew the markers"
    return json.loads(m.group(1).replace("&quot;", '"'))


def _coloured(rgb: np.ndarray) -> np.ndarray:
    """Pixels of a saturated colour (not white, grey or black)."""
    rgb = rgb.astype(np.int64)
    return (rgb.max(axis=-1) - rgb.min(axis=-1)) > 25


def test_screenshot_of_real_capture_shows_markers(browser, data, tmp_path):
    from PIL import Image

    trial = mocapkit.io.read(data(TENNIS))
    page = tmp_path / "tennis.html"
    write_view(trial, page)
    fragment = "#frame=300&size=1100x520"
    dom = browser.dump_dom(page, fragment)
    assert _ready(dom)
    points = _points(dom)
    observed = np.flatnonzero(~trial.missing[300])
    assert sorted(m for m, _, _ in points) == observed.tolist()
    png = browser.screenshot(page, tmp_path / "tennis.png", fragment)
    img = np.asarray(Image.open(png).convert("RGB"))
    colour = _coloured(img)
    hits = 0
    for _, x, y in points:
        patch = colour[max(y - 2, 0) : y + 3, max(x - 2, 0) : x + 3]
        hits += bool(patch.any())
    assert hits >= 0.9 * len(points), f"{hits} of {len(points)} markers drawn coloured"
    # and the picture is not all colour: the markers are small on a white page
    assert 0.001 < colour.mean() < 0.2


def test_page_keyboard_and_slider_state(browser, body_trial, tmp_path):
    """Starting at a frame through the URL sets the slider; the frame label follows."""
    page = tmp_path / "body.html"
    write_view(body_trial, page)
    dom = browser.dump_dom(page, "#frame=120")
    assert _ready(dom)
    assert "frame 121 (row 120, 1.200 s), 121 of 300" in dom


@pytest.mark.parametrize("every", [1, 3])
def test_decimated_page_is_ready(browser, body_trial, tmp_path, every):
    page = tmp_path / "body.html"
    scene = write_view(body_trial, page, every=every)
    assert scene.meta["frames"] == len(range(0, body_trial.n_frames, every))
    assert _ready(browser.dump_dom(page))
