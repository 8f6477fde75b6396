"""The player page: one HTML file holding its data (base64 float32) and its JavaScript
(``player.js``); it makes no network request."""

from __future__ import annotations

import base64
import html
import json
import os
from importlib import resources
from pathlib import Path

import numpy as np

from mocapkit.io import atomic_path
from mocapkit.trial import Trial
from mocapkit.view._links import trial_links
from mocapkit.view._meta import FileMeta, read_file_meta, up_axis
from mocapkit.view._scene import MAX_PAGE_BYTES, ViewScene, build_scene

_CSS = """
body{font:13px system-ui,sans-serif;margin:0;color:#222;background:#fff}
header{padding:6px 12px;border-bottom:1px solid #ddd}
header h1{font-size:15px;margin:0 0 2px 0}
header p{margin:1px 0;color:#555}
#mk-bar{display:flex;gap:10px;align-items:center;padding:6px 12px;flex-wrap:wrap}
#mk-slider{flex:1;min-width:200px}
#mk-frame{font-variant-numeric:tabular-nums;min-width:260px}
#mk-stage{position:relative}
#mk-view{width:100%;height:62vh;display:block;cursor:grab}
#mk-timeline{width:100%;display:block;cursor:pointer}
#mk-tip{position:absolute;display:none;background:#fffbe6;border:1px solid #bbb;
 padding:2px 6px;pointer-events:none;white-space:nowrap}
.mk-key span{display:inline-block;width:10px;height:10px;margin:0 3px 0 10px}
""".strip()

_BODY = """
<header><h1>{title}</h1><p>{facts}</p>{notes}
<p class="mk-key">timeline: <span style="background:#becdd6"></span>observed
<span style="background:#ff9e28"></span>filled <span style="background:#d62728"></span>missing
&nbsp; view: filled samples are rings, links to them dashed &nbsp; keys: &larr;/&rarr;
(shift: 10), space, Home/End; drag to turn, wheel to zoom</p></header>
<div id="mk-bar"><button id="mk-play">play</button>
<input id="mk-slider" type="range" min="0" max="0" value="0" step="1">
<span id="mk-frame"></span>
<label>speed <select id="mk-speed"><option value="0.1">0.1&times;</option>
<option value="0.25">0.25&times;</option><option value="0.5">0.5&times;</option>
<option value="1" selected>1&times;</option><option value="2">2&times;</option>
<option value="4">4&times;</option></select></label>
<label><input id="mk-follow" type="checkbox" checked> follow</label>
<label><input id="mk-links" type="checkbox" checked> links</label></div>
<div id="mk-stage"><canvas id="mk-view"></canvas><div id="mk-tip"></div></div>
<canvas id="mk-timeline"></canvas>
""".strip()


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def _script_json(obj) -> str:
    """JSON safe inside a ``<script>`` element (no ``</`` can close it)."""
    return json.dumps(obj, allow_nan=False, separators=(",", ":")).replace("</", "<\\/")


def render_page(scene: ViewScene) -> str:
    """The page's HTML text."""
    js = resources.files("mocapkit.view").joinpath("player.js").read_text(encoding="utf-8")
    m = scene.meta
    facts = (
        f"{m['frames']} frames shown at {m['rate']:g} Hz, {len(m['labels'])} "
        f"trajectories, {len(m['links'])} links, units {html.escape(m['units'])}"
    )
    notes = "".join(f"<p>{html.escape(n)}</p>" for n in scene.notes)
    body = _BODY.format(title=html.escape(m["title"]), facts=facts, notes=notes)
    return "\n".join(
        [
            "<!DOCTYPE html>",
            '<html lang="en"><head><meta charset="utf-8">',
            f"<title>{html.escape(m['title'])} - mocapkit view</title>",
            '<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; '
            "script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data:\">",
            f"<style>{_CSS}</style></head><body>",
            body,
            f'<script type="application/json" id="mk-meta">{_script_json(m)}</script>',
            f'<script type="application/octet-stream" id="mk-pos">'
            f"{_b64(scene.positions)}</script>",
            f'<script type="application/octet-stream" id="mk-status">'
            f"{_b64(scene.status)}</script>",
            f'<script type="application/octet-stream" id="mk-centre">'
            f"{_b64(scene.centre)}</script>",
            f"<script>{js}</script>",
            "</body></html>",
            "",
        ]
    )


def write_view(
    trial: Trial,
    path: str | os.PathLike,
    *,
    templates=None,
    meta: FileMeta | None = None,
    up: str | None = None,
    start: int = 0,
    stop: int | None = None,
    every: int | None = None,
    max_bytes: int = MAX_PAGE_BYTES,
) -> ViewScene:
    """Write the player page of a trial, atomically.

    Parameters
    ----------
    trial : Trial
    path : path
        The ``.html`` file to write.
    templates : list of Template, optional
        Links to draw; else the file's ``MOCAPKIT`` template, else links learned from it.
    meta : FileMeta, optional
        The source file's parameters (read from ``trial.source["path"]`` when None).
    up : str, optional
        ``"+z"``, ``"y"``...; else the C3D's ``Y_SCREEN``, else a guess.
    start, stop : int
        Rows (0-based, ``stop`` excluded) to show.
    every : int, optional
        Show every ``every``-th frame; default the smallest step within ``max_bytes``.

    Returns
    -------
    ViewScene
        What the page shows.
    """
    meta = read_file_meta(trial.source.get("path")) if meta is None else meta
    links = trial_links(trial, templates, meta)
    title = Path(trial.source.get("path") or "trial").name
    scene = build_scene(
        trial,
        links,
        up_axis(trial, meta, up),
        start=start,
        stop=stop,
        every=every,
        max_bytes=max_bytes,
        title=title,
    )
    text = render_page(scene)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return scene
