"""Helpers for the tracking tests: templates built from a synthetic trial, and a stand-in
for single-frame identification that knows the ground truth (so the tracker is tested on
its own, whatever the state of :mod:`mocapkit.identify`)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from scipy.spatial import cKDTree

from mocapkit.template import Link, Marker, Template
from mocapkit.trial import Trial


def segment_template(
    trial: Trial, name: str = "body", tolerance: float = 5.0, prefix_len: int = 2
) -> Template:
    """Links between markers of one segment (same ``S<k>`` label prefix) and between
    consecutive segments, with the observed min/max lengths."""
    labels = trial.labels
    links = []
    for i in range(len(labels)):
        for j in range(i + 1, len(labels)):
            si, sj = (
                int(labels[i][1 : labels[i].index("M")]),
                int(labels[j][1 : labels[j].index("M")]),
            )
            if abs(si - sj) > 1:
                continue
            d = np.linalg.norm(trial.positions[:, i] - trial.positions[:, j], axis=1)
            d = d[np.isfinite(d)]
            links.append(Link(labels[i], labels[j], float(d.min()), float(d.max())))
    return Template(name, [Marker(s) for s in labels], links, tolerance=tolerance)


class TruthIdentify:
    """``identify`` that recognises points by their exact coordinates in the truth."""

    def __init__(self, truths: list[tuple[Trial, int, int]], tol: float = 0.01):
        # truths: (trial, template index, instance); marker order = trial columns.
        # Points are recognised within ``tol`` (files round coordinates).
        xyz, ids = [], []
        for trial, t, k in truths:
            f, m = np.nonzero(~np.isnan(trial.positions).any(axis=2))
            xyz.append(trial.positions[f, m])
            ids += [(t, k, int(mm)) for mm in m]
        self.tree = cKDTree(np.concatenate(xyz))
        self.ids, self.tol = ids, tol
        self.calls = 0

    def __call__(self, points, templates, *, instances=1, anchors=None, candidates=None, **kwargs):
        self.calls += 1
        counts = [instances] * len(templates) if isinstance(instances, int) else instances
        points = np.asarray(points).reshape(-1, 3)
        allowed = np.ones(len(points), bool) if candidates is None else candidates
        found = {}
        if len(points):
            dist, nearest = self.tree.query(points, distance_upper_bound=self.tol)
            for p in np.flatnonzero(np.isfinite(dist) & allowed):
                t, k, m = self.ids[nearest[p]]
                found.setdefault((t, k), {})[m] = p
        out = []
        for (t, k), marks in sorted(found.items()):
            names = [tp.name for tp in templates]
            if t >= len(names):
                continue
            n = templates[t].n_markers
            idx = np.full(n, -1, dtype=np.int64)
            for m, p in marks.items():
                idx[m] = p
            out.append(
                SimpleNamespace(
                    template=t,
                    instance=k,
                    indices=idx,
                    residual=0.0,
                    n_found=int((idx >= 0).sum()),
                    flags=set(),
                )
            )
        # the caller passes only its own templates: keep what it asked for
        per = {}
        kept = []
        for m in out:
            if per.get(m.template, 0) < counts[m.template]:
                per[m.template] = per.get(m.template, 0) + 1
                kept.append(m)
        return SimpleNamespace(
            instances=kept, unassigned=np.empty(0, np.int64), flags=set(), nodes=0
        )


def altered_identify(truth: TruthIdentify, alter):
    """An identify that returns the truth with ``alter(indices, call)`` applied to the
    first instance's indices (in place) on every call (``call`` counts from 1)."""
    calls = {"n": 0}

    def identify(points, templates, **kwargs):
        res = truth(points, templates, **kwargs)
        calls["n"] += 1
        if res.instances:
            alter(res.instances[0].indices, calls["n"])
        return res

    return identify
