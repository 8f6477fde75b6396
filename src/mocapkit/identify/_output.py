"""Frame-by-frame identifications written out as labeled trajectories."""

from __future__ import annotations

import numpy as np

from mocapkit.identify._compile import AMBIGUITY_MARGIN
from mocapkit.identify._search import Matcher, SequenceIdentification
from mocapkit.trial import PointCloudSequence, Trial


def trajectory_labels(matcher: Matcher) -> list[list[list[str]]]:
    """Labels per template, instance and marker.

    Marker names as in the template; ``Name:`` in front when a template may have several
    instances (``Name2:``, ``Name3:``... for the later ones) or when two templates share a
    marker name.
    """
    names = [t.marker_names for t in matcher.templates]
    seen: dict[str, int] = {}
    for n in names:
        for label in set(n):
            seen[label] = seen.get(label, 0) + 1
    out = []
    for t, tpl in enumerate(matcher.templates):
        quota = matcher.quotas[t]
        clash = any(seen[label] > 1 for label in names[t])
        per_instance = []
        for k in range(quota):
            if quota > 1 or clash:
                prefix = f"{tpl.name}:" if k == 0 else f"{tpl.name}{k + 1}:"
            else:
                prefix = ""
            per_instance.append([prefix + label for label in names[t]])
        out.append(per_instance)
    return out


def to_trial(
    frames: PointCloudSequence, result: SequenceIdentification, matcher: Matcher
) -> Trial:
    """One trajectory per template marker (NaN where not found), then every point that got
    no label as unlabeled trajectories ``*0``, ``*1``... (the k-th unlabeled point of a
    frame goes to ``*k``), so no input point is lost."""
    labels = trajectory_labels(matcher)
    column: dict[tuple[int, int], int] = {}
    flat: list[str] = []
    for t, per_instance in enumerate(labels):
        for k, names in enumerate(per_instance):
            column[(t, k)] = len(flat)
            flat.extend(names)
    n_unlabeled = max((r.unassigned.size for r in result.frames), default=0)
    pos = np.full((frames.n_frames, len(flat) + n_unlabeled, 3), np.nan)
    for f, res in enumerate(result.frames):
        pts = frames.frame(f)
        for m in res.instances:
            start = column[(m.template, m.instance)]
            found = m.indices >= 0
            pos[f, start + np.flatnonzero(found)] = pts[m.indices[found]]
        pos[f, len(flat) : len(flat) + res.unassigned.size] = pts[res.unassigned]
    trial = Trial(
        pos,
        flat + [f"*{k}" for k in range(n_unlabeled)],
        rate=frames.rate,
        units=frames.units,
        first_frame=frames.first_frame,
        log=list(frames.log),
        source={k: v for k, v in frames.source.items() if k != "channel"},
    )
    return trial


def instance_columns(matcher: Matcher) -> dict[str, tuple[int, int]]:
    """Report name (``Name``, ``Name2``... or the template's) of every template instance and
    its ``(template, instance)``, in the column order of :func:`to_trial`."""
    labels = trajectory_labels(matcher)
    out = {}
    for t, tpl in enumerate(matcher.templates):
        for k in range(matcher.quotas[t]):
            out[labels[t][k][0].rpartition(":")[0] or tpl.name] = (t, k)
    return out


def _whole_partial(trial: Trial, columns: list[list[str]]) -> tuple[np.ndarray, np.ndarray]:
    """(F, I) bool per instance (its marker names ``columns``): every marker labeled,
    at least one labeled, as ``trial`` holds them."""
    index = {n: c for c, n in enumerate(trial.labels)}
    have = np.isfinite(trial.positions).all(axis=2)
    F = trial.n_frames
    whole = np.zeros((F, len(columns)), dtype=bool)
    part = np.zeros((F, len(columns)), dtype=bool)
    for i, names in enumerate(columns):
        cols = [index[n] for n in names]
        whole[:, i] = have[:, cols].all(axis=1) if cols else False
        part[:, i] = have[:, cols].any(axis=1) if cols else False
    return whole, part


def identification_report(
    result: SequenceIdentification,
    matcher: Matcher,
    engine: str,
    trial: Trial | None = None,
    ambiguous: str = "leave",
) -> dict:
    """Per-frame flags, the share of frames each template instance is whole (every marker
    labeled) and partly found, and the time per frame.

    Every share is counted from the labeled trajectories written out: ``trial`` (default:
    the labels of ``result``, which :func:`to_trial` writes as they are). An instance
    with no marker labeled is not identified.

    Keys: ``all_identified`` (frames with every instance whole), ``all_partial`` (every
    instance at least partly found), per instance ``whole`` (= ``complete``), ``partial``
    (= ``identified``) and ``ambiguous_frames`` (frames, 0-based, in which the ambiguity
    check found an alternative labeling as good: labeled by one choice with
    ``ambiguous="label"``, left unlabeled with ``"leave"``).
    """
    labels = trajectory_labels(matcher)
    names = instance_columns(matcher)
    n = len(result.frames)
    per_frame = []
    amb: dict[tuple[int, int], list[int]] = {key: [] for key in names.values()}
    for f, res in enumerate(result.frames):
        flags = set(res.flags)
        for m in res.instances:
            flags |= m.flags - {"partial"}
            if "ambiguous" in m.flags:
                amb[(m.template, m.instance)].append(f)
        missing = sum(matcher.quotas) - sum(1 for m in res.instances if m.n_found > 0)
        per_frame.append(sorted(flags | ({"instances_missing"} if missing else set())))
    columns = [labels[t][k] for t, k in names.values()]
    if trial is None:
        whole = np.zeros((n, len(columns)), dtype=bool)
        part = np.zeros((n, len(columns)), dtype=bool)
        order = {key: i for i, key in enumerate(names.values())}
        for f, res in enumerate(result.frames):
            for m in res.instances:
                i = order[(m.template, m.instance)]
                found = int(np.count_nonzero(m.indices >= 0))
                whole[f, i] = found == m.indices.size
                part[f, i] = found > 0
    else:
        whole, part = _whole_partial(trial, columns)
    instances = {}
    for i, (name, key) in enumerate(names.items()):
        w, p = float(whole[:, i].mean()) if n else 0.0, float(part[:, i].mean()) if n else 0.0
        instances[name] = {
            "whole": w,
            "partial": p,
            "complete": w,
            "identified": p,
            "ambiguous_frames": amb[key],
        }
    ms = np.asarray(result.seconds) * 1e3
    return {
        "frames": n,
        "all_identified": float(whole.all(axis=1).mean()) if n else 0.0,
        "all_partial": float(part.all(axis=1).mean()) if n else 0.0,
        "ambiguous": ambiguous,
        "instances": instances,
        "frame_flags": per_frame,
        "timing": {
            "engine": engine,
            "total_s": float(ms.sum() / 1e3),
            "median_ms": float(np.median(ms)) if n else 0.0,
            "p95_ms": float(np.percentile(ms, 95)) if n else 0.0,
        },
    }


AMBIGUOUS_CHOICES = ("label", "leave")


def _flag_ambiguous(labeled: SequenceIdentification, checked: SequenceIdentification) -> None:
    """Copy the ``"ambiguous"`` flag of the instances of ``checked`` (the ambiguity check
    on) onto those of ``labeled`` (the same search without it), in place."""
    for res, chk in zip(labeled.frames, checked.frames, strict=True):
        flagged = {(m.template, m.instance) for m in chk.instances if "ambiguous" in m.flags}
        for m in res.instances:
            if (m.template, m.instance) in flagged:
                m.flags.add("ambiguous")


MAX_SYMMETRIC = 6  # found markers of an instance searched for near-symmetries


class Symmetries:
    """Near-symmetries of the markers an instance has found: permutations ``perm`` of
    them (marker ``m`` takes the point of ``perm[m]``) that carry every constraint link of
    the compiled entry (template links and, with a reference pose, every pair of a rigid
    group) onto a link whose expected length differs by at most half its accepted width.
    Found on the compiled template restricted to the found markers (a board seen without
    one marker can be symmetric when the whole board is not), up to ``MAX_SYMMETRIC``
    found markers, cached per entry and set of found markers."""

    def __init__(self, matcher: Matcher):
        self.matcher = matcher
        self.cache: dict[tuple[int, tuple[int, ...]], list[np.ndarray]] = {}

    def of(self, entry: int, idx: np.ndarray) -> list[np.ndarray]:
        from itertools import permutations

        found = tuple(int(m) for m in np.flatnonzero(idx >= 0))
        key = (entry, found)
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        out: list[np.ndarray] = []
        self.cache[key] = out
        if not 2 <= len(found) <= MAX_SYMMETRIC:
            return out
        ct = self.matcher.compiled[entry]
        inside = set(found)
        link_of = {}
        for l, (a, b) in enumerate(zip(ct.link_a.tolist(), ct.link_b.tolist(), strict=True)):
            link_of[(a, b)] = link_of[(b, a)] = l
        links = [
            (a, b, l) for (a, b), l in link_of.items() if a < b and a in inside and b in inside
        ]
        if not links:
            return out
        center, half = ct.center.tolist(), ((ct.hi - ct.lo) / 2).tolist()
        for perm in permutations(found):
            if perm == found:
                continue
            to = dict(zip(found, perm, strict=True))
            ok = True
            for a, b, l in links:
                l2 = link_of.get((to[a], to[b]))
                if l2 is None or abs(center[l] - center[l2]) > half[l]:
                    ok = False
                    break
            if ok:
                full = np.arange(idx.size)
                full[list(found)] = perm
                out.append(full)
        return out


def _entry(matcher: Matcher, m) -> int:
    """The compiled entry that found instance ``m`` (its relaxed copy when relaxed)."""
    n = len(matcher.templates)
    return m.template + (n if "relaxed" in m.flags and len(matcher.compiled) > n else 0)


def _fit(ct, pts: np.ndarray, idx: np.ndarray) -> tuple[bool, int, float]:
    """Links of compiled template ``ct`` between markers placed (``idx``, -1 not): all in
    range, how many, sum of weighted squared residuals."""
    a, b = ct.link_a, ct.link_b
    both = (idx[a] >= 0) & (idx[b] >= 0)
    if not both.any():
        return True, 0, 0.0
    d = np.linalg.norm(pts[idx[a[both]]] - pts[idx[b[both]]], axis=1)
    ok = bool(((d >= ct.lo[both]) & (d <= ct.hi[both])).all())
    r = (d - ct.center[both]) * ct.weight[both]
    return ok, int(both.sum()), float(r @ r)


def flag_symmetric(
    frames: PointCloudSequence,
    result: SequenceIdentification,
    matcher: Matcher,
    margin: float = AMBIGUITY_MARGIN,
) -> int:
    """Flag ``"ambiguous"``, in place, the instances that a near-symmetry of their template
    (:class:`Symmetries`) relabels with every link in range, as many links checked and a
    weighted squared residual up by at most ``margin`` per link: the test of the
    ambiguity check, which misses a swap of two linked markers that have one other link
    each (its support count leaves out the link between them). Returns the instances
    newly flagged."""
    syms = Symmetries(matcher)
    flagged = 0
    for f, res in enumerate(result.frames):
        pts = None
        for m in res.instances:
            if "ambiguous" in m.flags:
                continue
            e = _entry(matcher, m)
            perms = syms.of(e, m.indices)
            if not perms:
                continue
            if pts is None:
                pts = frames.frame(f)
            ct = matcher.compiled[e]
            _, n0, s0 = _fit(ct, pts, m.indices)
            for perm in perms:
                alt = m.indices[perm]
                if np.array_equal(alt, m.indices):
                    continue
                ok, n1, s1 = _fit(ct, pts, alt)
                if ok and n1 >= n0 and n1 > 0 and s1 - s0 <= margin * n1:
                    m.flags.add("ambiguous")
                    flagged += 1
                    break
    return flagged


def _distance(
    pts: np.ndarray, idx: np.ndarray, q: np.ndarray, known: np.ndarray
) -> tuple[float, int]:
    """Summed squared distance of the labeled points to positions ``q`` (where
    ``known``), and over how many markers."""
    has = (idx >= 0) & known
    return float(((pts[idx[has]] - q[has]) ** 2).sum()), int(has.sum())


def keep_consistent(
    frames: PointCloudSequence, result: SequenceIdentification, matcher: Matcher
) -> int:
    """Keep the labeling of ambiguous instances consistent over time, in place.

    In a frame where an instance is flagged ``"ambiguous"``, its labels may be relabeled
    by a near-symmetry of its found markers (:class:`Symmetries`) that keeps every link in
    range with as many links checked; the labeling nearest the instance's last labeled
    positions (within 0.25 s) is kept when it is clearly nearer (squared distance under
    a quarter of the search's choice). Frames are taken in order, so a run of ambiguous
    frames follows the last frame that was not (or, at the start, the search's choice:
    least weighted length error, ties by point order). Returns the number of instances
    relabeled.
    """
    syms = Symmetries(matcher)
    reach = max(1, round(0.25 * frames.rate)) if frames.rate else 25
    last: dict[tuple[int, int], tuple[int, np.ndarray]] = {}
    changed = 0
    for f, res in enumerate(result.frames):
        pts = frames.frame(f)
        for m in res.instances:
            key = (m.template, m.instance)
            prev = last.get(key)
            if prev is not None and f - prev[0] > reach:
                prev = None
            e = _entry(matcher, m)
            perms = syms.of(e, m.indices) if "ambiguous" in m.flags and prev is not None else []
            if perms:
                ct = matcher.compiled[e]
                q = prev[1]
                known = np.isfinite(q).all(axis=1)
                _, n0, _ = _fit(ct, pts, m.indices)

                base, n_base = _distance(pts, m.indices, q, known)
                best, best_cost = None, base
                for perm in perms:
                    alt = m.indices[perm]
                    ok, n1, _ = _fit(ct, pts, alt)
                    c, nc = _distance(pts, alt, q, known)
                    if ok and n1 >= n0 and nc >= max(n_base, 2) and c < best_cost:
                        best, best_cost = alt, c
                if best is not None and best_cost < 0.25 * base:
                    m.indices = best
                    changed += 1
            has = m.indices >= 0
            if has.any():
                pos = np.full((m.indices.size, 3), np.nan)
                pos[has] = pts[m.indices[has]]
                if prev is not None:  # markers not seen now: where they were last
                    keep = ~has & np.isfinite(prev[1]).all(axis=1)
                    pos[keep] = prev[1][keep]
                last[key] = (f, pos)
    return changed


def identify_frames(
    frames: PointCloudSequence,
    templates,
    *,
    instances=1,
    tolerance: float | None = None,
    learn_reference: int = 0,
    use_core: bool | None = None,
    progress: bool = False,
    ambiguous: str = "label",
) -> tuple[Trial, dict]:
    """Identify every frame independently (no tracking) and build the labeled trial.

    Parameters
    ----------
    frames : PointCloudSequence
    templates : list of Template
    instances : int or list of int
    tolerance : float, optional
        Absolute link tolerance replacing the templates' own.
    learn_reference : int
        If > 0, learn reference poses from that many first frames
        (:func:`~mocapkit.identify.estimate_reference`) before identifying.
    use_core : bool, optional
    progress : bool
        Progress bar on stderr (Python reference only; the core runs in one call).
    ambiguous : {"label", "leave"}
        An instance that an alternative labeling fits as well (a near-symmetric board):
        ``"label"`` (default) labels it with the search's choice (least weighted length
        error, ties by point order), kept consistent over time (:func:`keep_consistent`);
        ``"leave"`` leaves those markers unlabeled. Both flag the frame ``"ambiguous"``
        and list it in the report's ``ambiguous_frames``.

    Returns
    -------
    trial : Trial
        See :func:`to_trial`; its log gains an ``identify`` step.
    report : dict
        See :func:`identification_report`, counted from ``trial``.
    """
    from mocapkit.errors import MocapkitError
    from mocapkit.identify._pose import estimate_reference

    if ambiguous not in AMBIGUOUS_CHOICES:
        raise MocapkitError(
            f"ambiguous must be one of {', '.join(AMBIGUOUS_CHOICES)}, got {ambiguous!r}"
        )
    templates = list(templates)
    if tolerance is not None:
        templates = [t.with_tolerance(tolerance, "absolute") for t in templates]
    if learn_reference > 0:
        templates = estimate_reference(frames, templates, n_frames=learn_reference)
    checked = Matcher(templates, instances)
    engine = "python" if checked._engine(use_core) is None else "core"
    result = checked.identify_sequence(frames, use_core=use_core, progress=progress)
    relabeled = 0
    if ambiguous == "label":
        matcher = Matcher(templates, instances, ambiguity=None)
        labeled = matcher.identify_sequence(frames, use_core=use_core, progress=progress)
        _flag_ambiguous(labeled, result)
        flag_symmetric(frames, labeled, matcher)
        relabeled = keep_consistent(frames, labeled, matcher)
        labeled.seconds = labeled.seconds + result.seconds
        labeled.cpu_seconds = labeled.cpu_seconds + result.cpu_seconds
        result = labeled
    else:
        matcher = checked
    trial = to_trial(frames, result, matcher)
    trial.add_log(
        "identify",
        templates=[t.name for t in templates],
        instances=list(matcher.quotas),
        tolerance=tolerance,
        learn_reference=learn_reference,
        engine=engine,
        ambiguous=ambiguous,
    )
    report = identification_report(result, matcher, engine, trial, ambiguous)
    report["consistency_relabeled"] = relabeled
    return trial, report
