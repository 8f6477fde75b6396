"""The honest figures of a labeling: which instance is whole (every marker labeled) or
partly found in each frame, and in which frames its labels rest on a choice that a single
frame cannot make (an ambiguous, near-symmetric instance: the tracker carried them).

Used by :meth:`~mocapkit.track.LabelResult.report`; :func:`leave_ambiguous` gives
``--ambiguous leave`` (identification's behaviour: such markers left unlabeled).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mocapkit.trial import PointCloudSequence


@dataclasses.dataclass
class InstanceInfo:
    """One labeled instance: its report name, slots and template (None if unknown)."""

    name: str
    slots: np.ndarray
    template: object | None


def instance_infos(result) -> list[InstanceInfo]:
    """The instances of a :class:`~mocapkit.track.LabelResult`, named as in the output:
    the ``Name:`` prefix of their labels, else their template's name."""
    out: list[InstanceInfo] = []
    used: set[int] = set()
    templates = list(result.templates or [])
    for i, slots in enumerate(result.instances):
        slots = np.asarray(slots, dtype=np.int64)
        names = [result.names[s] for s in slots]
        prefix = names[0].rpartition(":")[0] if names else ""
        markers = [n[len(prefix) + 1 :] if prefix else n for n in names]
        fits = [k for k, t in enumerate(templates) if list(t.marker_names) == markers]
        if prefix:  # Name, Name2, Name3...: the template named so
            named = [
                k
                for k in fits
                if prefix == templates[k].name
                or (
                    prefix.startswith(templates[k].name)
                    and prefix[len(templates[k].name) :].isdigit()
                )
            ]
            fits = named or fits
        else:  # one instance per template: each template once
            fits = [k for k in fits if k not in used]
        tpl = templates[fits[0]] if fits else None
        if fits:
            used.add(fits[0])
        out.append(
            InstanceInfo(
                prefix or (tpl.name if tpl is not None else f"instance{i + 1}"), slots, tpl
            )
        )
    return out


def whole_partial(
    assigned: np.ndarray, infos: list[InstanceInfo]
) -> tuple[np.ndarray, np.ndarray]:
    """(F, I) bool: every marker of each instance labeled, at least one labeled."""
    has = assigned >= 0
    F = has.shape[0]
    whole = np.zeros((F, len(infos)), dtype=bool)
    part = np.zeros((F, len(infos)), dtype=bool)
    for i, info in enumerate(infos):
        if info.slots.size:
            whole[:, i] = has[:, info.slots].all(axis=1)
            part[:, i] = has[:, info.slots].any(axis=1)
    return whole, part


def ambiguous_labels(
    result, infos: list[InstanceInfo] | None = None
) -> list[dict[int, list[int]]]:
    """Per instance: ``{frame: slots}`` of the frames in which single-frame identification
    of its labeled points alone (the template used, its ambiguity check on) finds another
    labeling as good, with the slots that check leaves unlabeled. There the labels were
    decided by tracking (continuity), not by the frame."""
    from mocapkit.identify import Matcher

    infos = instance_infos(result) if infos is None else infos
    positions = result.positions
    out: list[dict[int, list[int]]] = []
    for info in infos:
        found: dict[int, list[int]] = {}
        out.append(found)
        tpl = info.template
        if tpl is None or not tpl.links or info.slots.size < 2:
            continue
        pos = positions[:, info.slots]  # (F, M, 3)
        have = np.isfinite(pos).all(axis=2)
        frames = np.flatnonzero(have.sum(axis=1) >= 2)
        if frames.size == 0:
            continue
        marker_of = [np.flatnonzero(have[f]) for f in frames]
        seq = PointCloudSequence.from_frames(
            [pos[f][have[f]] for f in frames],
            rate=result.sequence.rate,
            units=result.sequence.units,
        )
        try:
            ident = Matcher([tpl], 1).identify_sequence(seq)
        except Exception:  # a template identification cannot compile: no check
            continue
        for j, res in enumerate(ident.frames):
            for m in res.instances:
                if "ambiguous" not in m.flags:
                    continue
                # points the check left unlabeled (of markers the labeling holds)
                kept = {int(p) for p in m.indices[m.indices >= 0]}
                dropped = [
                    int(info.slots[marker_of[j][p]])
                    for p in range(len(marker_of[j]))
                    if p not in kept
                ]
                found[int(frames[j])] = dropped
    return out


def leave_ambiguous(result):
    """A copy of a :class:`~mocapkit.track.LabelResult` with the markers of ambiguous
    frames (:func:`ambiguous_labels`) unlabeled, as identification's ``--ambiguous
    leave`` leaves them; ``stats["ambiguous_left"]`` counts the labels dropped."""
    from mocapkit.track._labeler import _assigned, _labels_of

    infos = instance_infos(result)
    amb = ambiguous_labels(result, infos)
    assigned = _assigned(result.labels, result.sequence, len(result.names))
    dropped = 0
    for per_frame in amb:
        for f, slots in per_frame.items():
            if slots:
                dropped += int(np.count_nonzero(assigned[f, slots] >= 0))
                assigned[f, slots] = -1
    out = dataclasses.replace(
        result,
        labels=_labels_of(assigned, len(result.sequence.points)),
        stats={**result.stats, "ambiguous_left": dropped},
    )
    return out


def instance_report(result) -> dict:
    """``all_whole``, ``all_partial`` and per instance ``whole``, ``partial`` and
    ``ambiguous_frames``, counted from the labels :meth:`to_trial` writes."""
    infos = instance_infos(result)
    whole, part = whole_partial(result.assigned, infos)
    F = whole.shape[0]
    amb = ambiguous_labels(result, infos)
    per = {}
    for i, info in enumerate(infos):
        name = info.name if info.name not in per else f"{info.name}_{i}"
        per[name] = {
            "whole": float(whole[:, i].mean()) if F else 0.0,
            "partial": float(part[:, i].mean()) if F else 0.0,
            "ambiguous_frames": sorted(amb[i]),
        }
    return {
        "all_whole": float(whole.all(axis=1).mean()) if F else 0.0,
        "all_partial": float(part.all(axis=1).mean()) if F else 0.0,
        "instances": per,
    }
