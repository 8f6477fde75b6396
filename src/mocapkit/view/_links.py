"""Which links and segments to draw and judge: the templates given, else the ones a labeled
file carries in its ``MOCAPKIT`` parameters, else links learned from the trial itself."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.fill import distance_spread, learn_segments, segments_from_template, template_links
from mocapkit.template import Template, build_template, read_template
from mocapkit.track import scaled_template
from mocapkit.trial import Trial
from mocapkit.view._meta import FileMeta


@dataclass
class TrialLinks:
    """Links between trial columns and where they came from.

    Attributes
    ----------
    pairs : (K, 2) ndarray of int
        Trial columns of each link's ends.
    lo, hi : (K,) ndarray
        Accepted length of each link, tolerance applied, in the trial's units.
    segments : list of list of int
        Trial columns of each segment (for colours).
    origin : str
        ``"template"``, ``"file"`` (``MOCAPKIT:TEMPLATE``), ``"learned"`` or ``"none"``.
    templates : list of Template
    """

    pairs: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    segments: list[list[int]] = field(default_factory=list)
    origin: str = "none"
    templates: list[Template] = field(default_factory=list)

    @property
    def n_links(self) -> int:
        return len(self.pairs)


def load_templates(paths: list[str] | None) -> list[Template]:
    """Templates of ``-t`` files; a labeled C3D/TRC trial gives templates learned from it."""
    from mocapkit.io import read

    out: list[Template] = []
    for path in paths or []:
        if str(path).lower().endswith((".c3d", ".trc")):
            out += build_template(read(path))
        else:
            out += read_template(path)
    return out


def _file_templates(meta: FileMeta) -> list[Template]:
    """Templates stored as TOML text in ``MOCAPKIT:TEMPLATE`` (none when absent)."""
    text = "".join(str(s) for s in (meta.mocapkit or {}).get("TEMPLATE", []))
    if not text.strip():
        return []
    fd, tmp = tempfile.mkstemp(suffix=".toml")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        return read_template(tmp)
    except MocapkitError:
        return []  # a damaged parameter loses links, not the view
    finally:
        Path(tmp).unlink(missing_ok=True)


def _learned(trial: Trial) -> list[Template]:
    try:
        return build_template(trial)
    except MocapkitError:  # nothing labeled to learn from
        return []


def trial_links(
    trial: Trial,
    templates: list[Template] | None = None,
    meta: FileMeta | None = None,
    learn: bool = True,
) -> TrialLinks:
    """Links of ``templates`` (else of the file, else learned) as trial columns.

    Parameters
    ----------
    trial : Trial
    templates : list of Template, optional
        From ``-t``; converted to the trial's units.
    meta : FileMeta, optional
        Where a labeled C3D's ``MOCAPKIT:TEMPLATE`` is looked for.
    learn : bool
        Learn links from the trial when neither templates nor the file give any.
    """
    origin = "template"
    if not templates:
        templates, origin = _file_templates(meta or FileMeta()), "file"
    if not templates and learn:
        templates, origin = _learned(trial), "learned"
    if not templates:
        return TrialLinks(
            np.zeros((0, 2), np.int64), np.zeros(0), np.zeros(0), _segments(trial, []), "none", []
        )
    templates = [
        scaled_template(t, trial.units) if t.units != trial.units else t for t in templates
    ]
    found = template_links(trial, templates)
    pairs = np.array([(a, b) for a, b, _, _ in found], dtype=np.int64).reshape(-1, 2)
    lo = np.array([lo for _, _, lo, _ in found], dtype=np.float64)
    hi = np.array([hi for _, _, _, hi in found], dtype=np.float64)
    return TrialLinks(pairs, lo, hi, _segments(trial, templates), origin, list(templates))


def _segments(trial: Trial, templates: list[Template]) -> list[list[int]]:
    """Segments for colours: template rigid groups when they cover half the labeled
    markers, else segments learned from the trial's distance variability."""
    labeled = np.flatnonzero(~trial.unlabeled)
    groups = segments_from_template(trial, templates) if templates else []
    covered = {c for g in groups for c in g}
    if len(covered) * 2 >= len(labeled) and groups:
        rest = [[int(c)] for c in labeled if c not in covered]
        return [list(map(int, g)) for g in groups] + rest
    if len(labeled) < 2:
        return [[int(c)] for c in labeled]
    spread = distance_spread(trial.positions[:, labeled])
    return [[int(labeled[k]) for k in g] for g in learn_segments(trial, spread=spread)]
