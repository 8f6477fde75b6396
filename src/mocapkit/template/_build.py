"""Learning templates from a labeled trial (static or dynamic).

For each subject prefix (``Subject:Marker``) of the trial:

1. keep the real markers (labeled, seen, not model outputs or virtual points);
2. take the links from a template file, or choose them (each marker to the partners whose
   distance varies least, then connected and 3-connected; see :mod:`._graph`);
3. each link's range spans its lengths in the fully visible frames, but for the few the
   acceptance target lets go (``1 - target`` of them, chosen as those that narrow the
   ranges most: mislabels and glitches), and the robust order statistics ``[q_p, q_(1-p)]``
   (``p = percentile / 100``) of its samples in the other frames; see :mod:`._ranges`;
4. the tolerance is ``stretch`` when given, else ``min_tolerance`` (the measurement noise);
5. reference pose: the most complete frame, ties broken by the frame closest to the
   median lengths; in motion also the typical posture (the frame whose distances between
   every two markers are closest to their medians), which the pose labeler starts from;
   bone chains and rigid groups from the link graph.

A static trial (:func:`is_static`: most markers stay within a few cm) shows every pair at a
constant distance, so its rigid groups are not learned: they are the segments of the
library marker set that matches the marker names (:mod:`._marker_sets`), or none.
"""

from __future__ import annotations

import os
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.template._graph import bone_chains, choose_links, rigid_groups
from mocapkit.template._lengths import (
    mm_to_units,
    observed_positions,
    pair_lengths,
    raw_marker_columns,
    robust_range,
)
from mocapkit.template._ranges import fit_ranges
from mocapkit.template.model import ABSOLUTE, MAX_MARKERS, Link, Marker, Template
from mocapkit.trial import Trial, log_entry, split_subject

MAX_CHOICE_FRAMES = 2000  # frames sampled to choose links; ranges use every frame
RIGID_MM = 3.0  # a pair whose distance varies less than this (or 2 %) is on one rigid body
SPREAD = 0.05  # pairs are compared by the spread of their central 90 % of lengths
STATIC_MM = 30.0  # a trial whose median marker moves less than this (central 95 %) is static
STATIC_FRAMES = 4000  # frames sampled to tell a static trial
REFERENCE_CANDIDATES = 300  # most complete frames compared to choose the reference pose


def _spread(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, M) variation (central 90 %) and median of every pair's distance, on a frame
    sample: the measure of how rigid a pair is."""
    step = max(1, len(x) // MAX_CHOICE_FRAMES)
    x = x[::step]
    m = x.shape[1]
    i, j = np.triu_indices(m, 1)
    spread = np.full((m, m), np.inf)
    median = np.full((m, m), np.nan)
    for start in range(0, len(i), 4096):  # bounded memory for large marker sets
        pairs = np.stack([i[start : start + 4096], j[start : start + 4096]], axis=1)
        d = pair_lengths(x, pairs)
        lo, hi, n = robust_range(d, SPREAD)
        mid, _, _ = robust_range(d, 0.5)
        ok = n >= min(10, len(x))
        s = np.where(ok, hi - lo, np.inf)
        spread[pairs[:, 0], pairs[:, 1]] = spread[pairs[:, 1], pairs[:, 0]] = s
        median[pairs[:, 0], pairs[:, 1]] = median[pairs[:, 1], pairs[:, 0]] = mid
    return spread, median


def motion_extent(x: np.ndarray) -> np.ndarray:
    """(M,) how far each marker of ``x`` : (F, M, 3) moves: the length of the diagonal of
    the box holding the central 95 % of its positions on each axis (NaN if seen < twice)."""
    x = x[:: max(1, len(x) // STATIC_FRAMES)]
    out = np.full(x.shape[1], np.nan)
    seen = np.sum(~np.isnan(x[..., 0]), axis=0) >= 2
    if seen.any():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            lo, hi = np.nanpercentile(x[:, seen], [2.5, 97.5], axis=0)
        out[seen] = np.linalg.norm(hi - lo, axis=1)
    return out


def is_static(x: np.ndarray, units: str = "mm") -> bool:
    """Whether ``x`` : (F, M, 3) is a static trial: the median marker's
    :func:`motion_extent` is under :data:`STATIC_MM` (standing trials measure 3-25 mm,
    walking, running and range-of-motion trials 150 mm and more)."""
    ext = motion_extent(x)
    ext = ext[np.isfinite(ext)]
    return bool(len(ext)) and float(np.median(ext)) < STATIC_MM * mm_to_units(units)


def _library_groups(names: list[str]) -> tuple[list[list[str]], dict]:
    """Rigid groups (and the ``extra`` naming them) of the library set matching ``names``."""
    from mocapkit.template._marker_sets import match_marker_set

    ms, _ = match_marker_set(names)
    if ms is None:
        return [], {}
    groups = [(seg, g) for seg, g in ms.groups(names) if len(g) >= 2]
    return [g for _, g in groups], {
        "group_names": [seg for seg, _ in groups],
        "marker_set": ms.name,
    }


def _given_pairs(names: list[str], links: Template) -> np.ndarray:
    """(K, 2) pairs, as indices into ``names``, that a template file asks to link."""
    from mocapkit.template._io import link_pairs

    index = {n: k for k, n in enumerate(names)}
    pairs = [(index[a], index[b]) for a, b in link_pairs(links) if a in index and b in index]
    return np.array(sorted({tuple(sorted(p)) for p in pairs}), dtype=np.int64).reshape(-1, 2)


def _match(subject: str, labels: list[str], templates: list[Template]) -> Template | None:
    """The template of a subject: same name, else the one sharing most marker names."""
    for t in templates:
        if t.name == subject:
            return t
    names = set(labels)
    best = max(templates, key=lambda t: len(names & set(t.marker_names)))
    return best if names & set(best.marker_names) else None


def _load_links(links) -> list[Template] | None:
    from mocapkit.template._io import read_template

    if links is None:
        return None
    if isinstance(links, str | os.PathLike):
        return read_template(links)
    if isinstance(links, Template):
        return [links]
    links = list(links)
    if links and all(isinstance(t, Template) for t in links):
        return links
    # plain (a, b) pairs: one template without lengths
    names = list(dict.fromkeys(n for pair in links for n in pair))
    return [
        Template(
            "links",
            [Marker(n) for n in names],
            extra={"vsk": {"unmeasured": [list(p) for p in links]}},
        )
    ]


def _reference(x: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The most complete frame, the most typical (lengths nearest the middle) among ties."""
    seen = (~np.isnan(x).any(axis=2)).sum(axis=1)
    best = np.flatnonzero(seen == seen.max())
    if d.shape[1]:
        mid, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, 1e-9)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a frame with no link seen
            off = np.nanmean(np.abs(d[best] - mid) / half, axis=1)
        best = best[np.argsort(np.nan_to_num(off, nan=np.inf), kind="stable")]
    return x[best[0]].copy()


def _posture(x: np.ndarray) -> np.ndarray:
    """The typical posture of a motion (F, M, 3): of its most complete frames, the one
    whose distances between every two markers are nearest (relative) their medians.

    The reference pose is typical by its links, the least varying distances, which say
    little of the posture: CMU 135_02's is a crouch 1.36 m high, its subject stands
    1.71 m; another subject's walk labeled by the pose labeler from it,
    bench_label_transfer (d): 37 % right; from this posture, 1.61 m high: 85 %. Judged
    on :data:`REFERENCE_CANDIDATES` frames spread over the trial (F x M^2 distances
    otherwise)."""
    seen = (~np.isnan(x).any(axis=2)).sum(axis=1)
    frames = np.flatnonzero(seen == seen.max())
    if len(frames) > REFERENCE_CANDIDATES:
        pick = np.linspace(0, len(frames) - 1, REFERENCE_CANDIDATES).round().astype(int)
        frames = frames[pick]
    pose = x[frames].astype(np.float32)
    d = np.linalg.norm(pose[:, :, None] - pose[:, None, :], axis=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a pair never seen
        mid = np.nanmedian(d, axis=0)
        off = np.nanmean(np.abs(d - mid) / np.maximum(mid, 1e-9), axis=(1, 2))
    return x[frames[int(np.argmin(np.nan_to_num(off, nan=np.inf)))]].copy()


def build_one(
    x: np.ndarray,
    names: list[str],
    name: str,
    *,
    units: str = "mm",
    pairs: np.ndarray | None = None,
    stretch: float | None = None,
    percentile: float = 0.05,
    target: float = 0.999,
    min_tolerance: float = 1.0,
    degree: int = 3,
    source: Template | None = None,
    static: bool = False,
) -> Template:
    """Learn one template from ``x`` : (F, M, 3) positions of its markers.

    ``stretch`` and ``min_tolerance`` are in mm; every length is in ``units``. ``static``:
    the rigid groups come from the marker-set library, not from ``x`` (unless ``source``
    gives its own).
    """
    f, m, _ = x.shape
    if m < 2:
        raise MocapkitError(f"template {name!r}: a template needs at least 2 markers, got {m}")
    if m > MAX_MARKERS:
        raise MocapkitError(
            f"template {name!r}: {m} markers is more than a template may have ({MAX_MARKERS})"
        )
    if stretch is not None and not (np.isfinite(stretch) and stretch >= 0):
        raise MocapkitError(f"stretch must be a finite number of mm >= 0, got {stretch}")
    if not 0 <= percentile < 50:
        raise MocapkitError(f"percentile must be in [0, 50), got {percentile}")
    if not 0 < target <= 1:
        raise MocapkitError(f"target acceptance must be in (0, 1], got {target}")
    per_mm = mm_to_units(units)
    spread, median = _spread(x)
    if pairs is None or len(pairs) == 0:
        pairs = choose_links(spread, degree)
    d = pair_lengths(x, pairs)
    seen = np.sum(~np.isnan(d), axis=0)
    never = np.flatnonzero(seen == 0)
    if len(never):
        a, b = pairs[never[0]]
        raise MocapkitError(
            f"template {name!r}: markers {names[a]!r} and {names[b]!r} are "
            "never seen together, so their link has no length"
        )
    full = ~np.isnan(x).any(axis=(1, 2))
    lo, hi, _ = fit_ranges(d, full, target, percentile / 100)
    tol = (min_tolerance if stretch is None else float(stretch)) * per_mm
    links = [
        Link(names[a], names[b], float(l), float(h))
        for (a, b), l, h in zip(pairs, lo, hi, strict=True)
    ]
    rigid = np.maximum(RIGID_MM * per_mm, 0.02 * np.nan_to_num(median, nan=0.0))
    chains = bone_chains(pairs, spread[pairs[:, 0], pairs[:, 1]], m)
    groups = rigid_groups(spread, rigid)
    if source is not None and (source.chains or source.rigid_groups):  # keep the file's
        known = set(names)
        chains = [[c for c in ch if c in known] for ch in source.chains] or [
            [names[k] for k in ch] for ch in chains
        ]
        chains = [ch for ch in chains if len(ch) >= 2]
        groups_named = [[g for g in gr if g in known] for gr in source.rigid_groups]
        groups_named = [g for g in groups_named if len(g) >= 2]
    else:
        chains = [[names[k] for k in ch] for ch in chains]
        groups_named = [[names[k] for k in g] for g in groups]
    extra = {}
    if source is not None and source.rigid_groups:
        names_of = source.extra.get("group_names", [])
        if len(names_of) == len(source.rigid_groups):
            kept = [
                (n, [g for g in gr if g in set(names)])
                for n, gr in zip(names_of, source.rigid_groups, strict=True)
            ]
            extra["group_names"] = [n for n, g in kept if len(g) >= 2]
    elif static:
        groups_named, extra = _library_groups(names)
    required = {mk.name: mk.required for mk in source.markers} if source else {}
    return Template(
        name,
        [Marker(s, required.get(s, True)) for s in names],
        links,
        tolerance=tol,
        tolerance_mode=ABSOLUTE,
        chains=chains,
        rigid_groups=groups_named,
        reference=_reference(x, d, lo, hi),
        posture=None if static else _posture(x),
        units=units,
        extra=extra,
    )


def build_template(
    trial: Trial,
    links=None,
    stretch: float | None = None,
    *,
    percentile: float = 0.05,
    target: float = 0.999,
    min_tolerance: float = 1.0,
    degree: int = 3,
) -> list[Template]:
    """Learn templates from a labeled trial, one per subject prefix.

    Parameters
    ----------
    trial : Trial
        Labeled trajectories; unlabeled ones, model outputs and virtual points are ignored.
    links : path, Template or list of Template, or list of (str, str), optional
        Where the links come from: a template file (its marker set and links; a file with
        names only, such as an OpenSim MarkerSet, gets links chosen among its markers),
        templates, or marker-name pairs. ``None`` chooses links automatically.
    stretch : float, optional
        Tolerance in mm added to both ends of every range (default ``min_tolerance``).
    percentile : float
        Percent of each link's samples, outside the fully visible frames, left out of its
        range on each side.
    target : float
        Fraction of fully visible frames the template must accept; ranges span all the
        others.
    min_tolerance : float
        Tolerance in mm without ``stretch``: about the measurement noise of optical systems.
    degree : int
        Links chosen per marker before connecting the graph.

    Returns
    -------
    list of Template
        Named after the subject (or the trial file when labels carry no prefix), with an
        absolute tolerance, a reference pose, bone chains (each starts at the root or at a
        marker of an earlier chain; consecutive markers are linked) and rigid groups (or
        the link file's own chains and groups), and the build parameters in
        ``extra["built"]``.
    """
    templates = _load_links(links)
    cols = raw_marker_columns(trial)
    if not cols:
        raise MocapkitError(
            "the trial has no labeled markers to learn a template from", trial.source.get("path")
        )
    subjects: dict[str, list[int]] = {}
    for k in cols:
        subjects.setdefault(split_subject(trial.labels[k])[0], []).append(k)
    stem = Path(trial.source.get("path") or "template").stem
    out = []
    for subject, ks in subjects.items():
        names = [split_subject(trial.labels[k])[1] for k in ks]
        twice = next((n for n, c in Counter(names).items() if c > 1), None)
        if twice is not None:  # a template needs one trajectory per marker
            raise MocapkitError(
                f"marker {(subject + ':') if subject else ''}{twice} is "
                "labeled in more than one trajectory; relabel the trial",
                trial.source.get("path"),
            )
        source, pairs, absent = None, None, []
        if templates is not None:
            source = _match(subject, names, templates)
            if source is None:
                continue  # the link file does not describe this subject
            absent = [n for n in source.marker_names if n not in set(names)]
            keep = [k for k, n in zip(ks, names, strict=True) if n in set(source.marker_names)]
            order = {n: i for i, n in enumerate(source.marker_names)}
            keep.sort(key=lambda k: order[split_subject(trial.labels[k])[1]])
            ks, names = keep, [split_subject(trial.labels[k])[1] for k in keep]
            pairs = _given_pairs(names, source)
        if len(ks) < 2:
            continue
        x = observed_positions(trial, ks)
        static = is_static(x, trial.units)
        t = build_one(
            x,
            names,
            subject or stem,
            units=trial.units,
            pairs=pairs,
            stretch=stretch,
            percentile=percentile,
            target=target,
            min_tolerance=min_tolerance,
            degree=degree,
            source=source,
            static=static,
        )
        t.extra["built"] = log_entry(
            "template build",
            trial=str(trial.source.get("path", "")),
            frames=trial.n_frames,
            links="auto" if pairs is None or not len(pairs) else "given",
            percentile=percentile,
            target=target,
            stretch_mm=-1.0 if stretch is None else float(stretch),
            not_in_trial=absent,
            static=static,
            segments=(
                "file"
                if source is not None and source.rigid_groups
                else "library"
                if static and t.rigid_groups
                else "none"
                if static
                else "learned"
            ),
        )
        out.append(t)
    if not out:
        raise MocapkitError(
            "no subject of the trial matches the link file's markers"
            if templates is not None
            else "no subject of the trial has 2 or more labeled markers",
            trial.source.get("path"),
        )
    return out
