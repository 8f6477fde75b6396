"""Frame-by-frame identifications written out as labeled trajectories."""

from __future__ import annotations

import numpy as np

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


def to_trial(frames: PointCloudSequence, result: SequenceIdentification,
             matcher: Matcher) -> Trial:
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
        pos[f, len(flat):len(flat) + res.unassigned.size] = pts[res.unassigned]
    trial = Trial(pos, flat + [f"*{k}" for k in range(n_unlabeled)], rate=frames.rate,
                  units=frames.units, first_frame=frames.first_frame, log=list(frames.log),
                  source={k: v for k, v in frames.source.items() if k != "channel"})
    return trial


def identification_report(result: SequenceIdentification, matcher: Matcher,
                          engine: str) -> dict:
    """Per-frame flags, the share of frames each template instance was identified in
    (and complete in), and the time per frame."""
    labels = trajectory_labels(matcher)
    n = len(result.frames)
    found: dict[tuple[int, int], int] = {}
    complete: dict[tuple[int, int], int] = {}
    per_frame = []
    for res in result.frames:
        flags = set(res.flags)
        for m in res.instances:
            key = (m.template, m.instance)
            found[key] = found.get(key, 0) + 1
            full = m.n_found == matcher.templates[m.template].n_markers
            complete[key] = complete.get(key, 0) + full
            flags |= m.flags - {"partial"}
        missing = sum(matcher.quotas) - len(res.instances)
        per_frame.append(sorted(flags | ({"instances_missing"} if missing else set())))
    instances = {}
    for t, tpl in enumerate(matcher.templates):
        for k in range(matcher.quotas[t]):
            name = labels[t][k][0].rpartition(":")[0] or tpl.name
            instances[name] = {"identified": found.get((t, k), 0) / max(n, 1),
                               "complete": complete.get((t, k), 0) / max(n, 1)}
    ms = np.asarray(result.seconds) * 1e3
    return {
        "frames": n,
        "all_identified": float(np.mean([len(r.instances) == sum(matcher.quotas)
                                         for r in result.frames])) if n else 0.0,
        "instances": instances,
        "frame_flags": per_frame,
        "timing": {"engine": engine, "total_s": float(ms.sum() / 1e3),
                   "median_ms": float(np.median(ms)) if n else 0.0,
                   "p95_ms": float(np.percentile(ms, 95)) if n else 0.0},
    }


def identify_frames(frames: PointCloudSequence, templates, *, instances=1,
                    tolerance: float | None = None, learn_reference: int = 0,
                    use_core: bool | None = None, progress: bool = False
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

    Returns
    -------
    trial : Trial
        See :func:`to_trial`; its log gains an ``identify`` step.
    report : dict
        See :func:`identification_report`.
    """
    from mocapkit.identify._pose import estimate_reference

    templates = list(templates)
    if tolerance is not None:
        templates = [t.with_tolerance(tolerance, "absolute") for t in templates]
    if learn_reference > 0:
        templates = estimate_reference(frames, templates, n_frames=learn_reference)
    matcher = Matcher(templates, instances)
    engine = "python" if matcher._engine(use_core) is None else "core"
    result = matcher.identify_sequence(frames, use_core=use_core, progress=progress)
    trial = to_trial(frames, result, matcher)
    trial.add_log("identify", templates=[t.name for t in templates],
                  instances=list(matcher.quotas), tolerance=tolerance,
                  learn_reference=learn_reference, engine=engine)
    return trial, identification_report(result, matcher, engine)
