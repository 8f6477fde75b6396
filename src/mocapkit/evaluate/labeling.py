"""Labeling benchmarks on ground truth: strip the labels of a labeled trial, corrupt it the
way a capture does (shuffled points, fragments, ghosts, occlusions, noise), label it again
and score the labels; and the seed paper's RF experiments (Fig. 11, Table 12)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from mocapkit.errors import MocapkitError
from mocapkit.template.model import Template
from mocapkit.track import LabelResult, label, scaled_template, unit_scale
from mocapkit.trial import PointCloudSequence, Trial, split_subject

MATCH_MM = 0.01  # a labeled point is the true marker's point within this (float32 C3D)


@dataclass
class LabelingCase:
    """A corrupted trial and its truth.

    Attributes
    ----------
    data : Trial or PointCloudSequence
        What the labeler gets: shuffled points per frame, or unlabeled fragments (``*N``).
    truth : (N,) ndarray of int
        True slot of every point of ``PointCloudSequence`` order (the order
        :func:`mocapkit.track.label` labels), -1 for ghosts.
    n_slots : int
        Template markers times instances.
    """

    data: Trial | PointCloudSequence
    truth: np.ndarray
    n_slots: int


def truth_columns(trial: Trial, template: Template) -> list[int]:
    """Trial column of each template marker: ``Template:Marker`` if the trial has it, else
    the marker's name without subject prefix."""
    names = {split_subject(s)[1]: k for k, s in enumerate(trial.labels)}
    names.update(
        {
            m: trial.labels.index(f"{template.name}:{m}")
            for m in template.marker_names
            if f"{template.name}:{m}" in trial.labels
        }
    )
    missing = [m for m in template.marker_names if m not in names]
    if missing:
        raise MocapkitError(
            f"template {template.name!r}: markers not in the trial: "
            f"{', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''}",
            trial.source.get("path"),
        )
    return [names[m] for m in template.marker_names]


def _events(
    rng: np.random.Generator, n_frames: int, per_frame: int, mean_life: float, pool: np.ndarray
) -> np.ndarray:
    """(F, K) boolean: ``per_frame`` of the K candidates switched on in every frame (fewer
    when fewer are available), each for a run with geometric length of mean
    ``mean_life`` frames."""
    K = pool.shape[1]
    on = np.zeros((n_frames, K), dtype=bool)
    left = np.zeros(K, dtype=np.int64)
    for f in range(n_frames):
        live = left > 0
        need = per_frame - int(live.sum())
        if need > 0:
            free = np.flatnonzero(~live & pool[f])
            pick = rng.choice(free, size=min(need, free.size), replace=False)
            left[pick] = rng.geometric(1.0 / mean_life, size=pick.size)
        live = (left > 0) & pool[f]
        on[f] = live
        left = np.maximum(left - 1, 0)
        left[~pool[f]] = 0
    return on


def corrupt(
    trial: Trial,
    templates: Sequence[Template],
    *,
    ghosts: int = 3,
    drop: int = 5,
    mode: str = "shuffle",
    noise: float = 0.0,
    seed: int = 0,
    ghost_life: float = 3.0,
    occlusion_life: float = 8.0,
    fragment_life: float = 120.0,
    fragment_range: tuple[int, int] | None = None,
) -> LabelingCase:
    """Strip the labels and corrupt a labeled trial like a real capture.

    Parameters
    ----------
    trial : Trial
        Ground truth: it must hold every marker of the templates (one instance each).
    templates : list of Template
    ghosts : int
        Ghost points per frame: reflections near the body (20-150 mm from a random
        marker, moving with it, a few frames long).
    drop : int
        Markers occluded in every frame, in runs of several frames.
    mode : {"shuffle", "fragment"}
        ``"shuffle"``: raw points in random order per frame. ``"fragment"``: unlabeled
        trajectories (``*N``) cut at every occlusion and at random, as capture software
        joins points; ghosts are short trajectories of their own.
    noise : float
        Gaussian noise in mm added to every coordinate.
    seed : int
    ghost_life, occlusion_life, fragment_life : float
        Mean length in frames (geometric) of a ghost, of an occlusion and, in
        ``"fragment"`` mode, of a marker fragment between random cuts.
    fragment_range : (int, int), optional
        ``"fragment"`` mode only: instead of random cuts and occlusions anywhere, every
        marker's trajectory is a chain of fragments of ``lo..hi`` frames (uniform), each
        followed by an occlusion gap of geometric length (0 = a plain cut) whose mean
        keeps ``drop`` markers hidden per frame on average. Only the trial's own missing
        samples and its last frame make a marker fragment shorter.

    Returns
    -------
    LabelingCase
    """
    if mode not in ("shuffle", "fragment"):
        raise MocapkitError(f"mode must be 'shuffle' or 'fragment', got {mode!r}")
    if ghosts < 0 or drop < 0 or noise < 0:
        raise MocapkitError("ghosts, drop and noise must be >= 0")
    rng = np.random.default_rng(seed)
    cols = [c for t in templates for c in truth_columns(trial, t)]
    if len(set(cols)) != len(cols):
        raise MocapkitError("two templates share a trial marker")
    pos = trial.positions[:, cols].copy()
    F, T = pos.shape[:2]
    if F == 0:
        raise MocapkitError("the trial has no frames", trial.source.get("path"))
    mm = unit_scale(trial.units) / 1000.0  # data units per mm
    if noise:
        pos += rng.normal(scale=noise * mm, size=pos.shape)
    seen = ~np.isnan(pos).any(axis=2)
    restart = None
    if mode == "fragment" and fragment_range is not None:
        hidden, restart = _fragment_runs(rng, F, T, min(drop, T), fragment_range)
    else:
        hidden = _events(rng, F, min(drop, T), occlusion_life, seen)
    seen &= ~hidden
    # ghosts ride on a visible marker at a fixed offset, with a little jitter
    n_slots_g = max(ghosts * 4, 1)
    anchor = rng.integers(0, T, size=n_slots_g)
    on = (
        _events(rng, F, ghosts, ghost_life, seen[:, anchor])
        if ghosts
        else np.zeros((F, n_slots_g), dtype=bool)
    )
    direction = rng.normal(size=(F, n_slots_g, 3))
    direction /= np.linalg.norm(direction, axis=2, keepdims=True)
    # a new offset at each ghost's birth, kept while it lives
    born = on & ~np.vstack([np.zeros((1, n_slots_g), dtype=bool), on[:-1]])
    dist = rng.uniform(20.0, 150.0, size=(F, n_slots_g)) * mm
    offset = direction * dist[:, :, None]
    idx = np.where(born, np.arange(F)[:, None], 0)
    idx = np.maximum.accumulate(idx, axis=0)
    offset = offset[idx, np.arange(n_slots_g)]
    gpos = pos[:, anchor] + offset + rng.normal(scale=0.5 * mm, size=offset.shape)
    gpos[~on] = np.nan
    allpos = np.concatenate([np.where(seen[:, :, None], pos, np.nan), gpos], axis=1)
    truth_col = np.concatenate([np.arange(T), np.full(n_slots_g, -1)])
    if mode == "shuffle":
        frames, truth = [], []
        for f in range(F):
            keep = np.flatnonzero(~np.isnan(allpos[f]).any(axis=1))
            keep = rng.permutation(keep)
            frames.append(allpos[f, keep])
            truth.append(truth_col[keep])
        seq = PointCloudSequence.from_frames(
            frames, rate=trial.rate, units=trial.units, first_frame=trial.first_frame
        )
        return LabelingCase(seq, np.concatenate(truth).astype(np.int64), T)
    return _fragmented(trial, allpos, truth_col, rng, fragment_life, T, restart)


def _fragment_runs(
    rng: np.random.Generator, F: int, T: int, drop: int, length: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """(F, T) hidden and (F, T) restart masks: each column a chain of fragments of
    ``length`` frames (uniform) and gaps (geometric, mean set so that ``drop`` columns
    are hidden per frame on average; 0 frames = a cut); ``restart`` marks the first frame
    of every fragment but the first."""
    lo, hi = int(length[0]), int(length[1])
    if lo < 1 or hi < lo:
        raise MocapkitError(f"fragment_range must be 1 <= lo <= hi, got {length!r}")
    hidden = np.zeros((F, T), dtype=bool)
    restart = np.zeros((F, T), dtype=bool)
    share = drop / T if T else 0.0
    gap = 0.5 * (lo + hi) * share / (1.0 - share) if share < 1.0 else float(F)
    for c in range(T):
        f = 0
        while f < F:
            if f > 0:
                restart[f, c] = True
            f += int(rng.integers(lo, hi + 1))
            g = int(rng.geometric(1.0 / (gap + 1.0))) - 1 if gap > 0 else 0
            hidden[f : f + g, c] = True
            f += g
    return hidden, restart


def _fragmented(
    trial: Trial,
    allpos: np.ndarray,
    truth_col: np.ndarray,
    rng: np.random.Generator,
    life: float,
    T: int,
    restart: np.ndarray | None = None,
) -> LabelingCase:
    """Cut every column into fragments (at gaps and at random, or for the first ``T``
    columns where ``restart`` says) and pack them, in random order, into ``*N`` channels,
    one frame apart at least so that no two join."""
    import heapq

    F, C = allpos.shape[:2]
    seen = ~np.isnan(allpos).any(axis=2)
    cut = rng.random((F, C)) < 1.0 / life
    if restart is not None:
        cut[:, :T] = restart
    start = seen & (np.vstack([np.ones((1, C), dtype=bool), ~seen[:-1]]) | cut)
    frags = []  # (first frame, last frame, column)
    for c in range(C):
        s = np.flatnonzero(start[:, c])
        for k, f0 in enumerate(s):
            stop = s[k + 1] if k + 1 < s.size else F
            run = np.flatnonzero(~seen[f0:stop, c])
            f1 = f0 + (run[0] if run.size else stop - f0)
            frags.append((int(f0), int(f1), c))
    frags.sort(key=lambda x: (x[0], rng.random()))
    ends: list[tuple[int, int]] = []  # (last frame used + 1, channel)
    channel_of = []
    n_chan = 0
    for f0, f1, _ in frags:
        if ends and ends[0][0] < f0:
            _, ch = heapq.heappop(ends)
        else:
            ch, n_chan = n_chan, n_chan + 1
        channel_of.append(ch)
        heapq.heappush(ends, (f1, ch))
    perm = rng.permutation(max(n_chan, 1))
    positions = np.full((F, n_chan, 3), np.nan)
    owner = np.full((F, n_chan), -1)
    for (f0, f1, c), ch in zip(frags, channel_of, strict=True):
        positions[f0:f1, perm[ch]] = allpos[f0:f1, c]
        owner[f0:f1, perm[ch]] = truth_col[c]
    out = Trial(
        positions,
        [f"*{k}" for k in range(n_chan)],
        rate=trial.rate,
        units=trial.units,
        first_frame=trial.first_frame,
        source={"format": "fragments"},
    )
    observed = ~out.missing
    return LabelingCase(out, owner[observed], T)


def _match_instances(res: LabelResult, truth: np.ndarray, groups: list[np.ndarray]) -> np.ndarray:
    """(T,) truth slot of each result slot: interchangeable instances of one template
    are matched to the truth copies they overlap most."""
    T = len(res.names)
    mapping = np.arange(T)
    n_inst = len(res.instances)
    if n_inst < 2:
        return mapping
    overlap = np.zeros((n_inst, n_inst))
    inst_of = np.concatenate([np.full(s.size, k) for k, s in enumerate(res.instances)])
    ok = (res.labels >= 0) & (truth >= 0)
    np.add.at(overlap, (inst_of[res.labels[ok]], inst_of[truth[ok]]), 1)
    size = np.array([s.size for s in res.instances])
    overlap[size[:, None] != size[None, :]] = -1  # only copies of the same template
    rows, cols = linear_sum_assignment(-overlap)
    for r, c in zip(rows, cols, strict=True):
        mapping[res.instances[r]] = res.instances[c]
    return mapping


def label_metrics(res: LabelResult, truth: np.ndarray) -> dict:
    """Score labels against the truth.

    Returns
    -------
    dict
        ``accuracy``: correct / observed marker-frames; ``wrong_rate``: wrong labels
        (wrong marker, or a ghost labeled) / observed marker-frames; ``missed_rate``;
        ``rf``: frames in which every present marker is correctly labeled and no label is
        wrong; ``swaps``: times a slot moves from one true marker to another between
        consecutive labeled frames; ``fps``.
    """
    truth = np.asarray(truth, dtype=np.int64)
    lab = res.labels.copy()
    mapping = _match_instances(res, truth, res.instances)
    lab[lab >= 0] = mapping[lab[lab >= 0]]
    seq = res.sequence
    frame_of = np.repeat(np.arange(seq.n_frames), seq.counts)
    observed = truth >= 0
    correct = observed & (lab == truth)
    wrong = (lab >= 0) & (lab != truth)
    n_obs = max(int(observed.sum()), 1)
    bad_frame = np.bincount(frame_of[(observed & ~correct) | wrong], minlength=seq.n_frames)
    # swaps: the true identity under one slot changes
    has = np.flatnonzero(lab >= 0)
    order = has[np.lexsort((frame_of[has], lab[has]))]
    same_slot = lab[order][1:] == lab[order][:-1]
    changed = truth[order][1:] != truth[order][:-1]
    return {
        "marker_frames": int(observed.sum()),
        "accuracy": float(correct.sum() / n_obs),
        "wrong_rate": float(wrong.sum() / n_obs),
        "missed_rate": float((observed & (lab < 0)).sum() / n_obs),
        "ghosts_labeled": int(((truth < 0) & (lab >= 0)).sum()),
        "rf": float((bad_frame == 0).mean()),
        "swaps": int((same_slot & changed).sum()),
        "fps": res.fps,
    }


def rescaled_subject(trial: Trial, template: Template, scale: float) -> Trial:
    """Another subject: the trial's body scaled by ``scale`` about the origin, each rigid
    group of ``template`` moved rigidly with its scaled centroid (plates keep their shape).

    Parameters
    ----------
    trial : Trial
        Labeled with the template's marker names.
    template : Template
    scale : float

    Returns
    -------
    Trial
        A copy, (F, N, 3) positions changed.
    """
    out = trial.copy()
    pos = out.positions * scale
    for group in template.rigid_groups:
        cols = [trial.labels.index(n) for n in group if n in trial.labels]
        block = trial.positions[:, cols]
        seen = np.isfinite(block).all(axis=2, keepdims=True)
        # of the visible markers: the plate moves as one whatever is hidden
        centre = np.where(seen, block, 0.0).sum(axis=1, keepdims=True) / np.maximum(
            seen.sum(axis=1, keepdims=True), 1
        )
        pos[:, cols] = block + (scale - 1.0) * centre
    out.positions = pos
    return out


def truth_names(case: LabelingCase, template: Template) -> np.ndarray:
    """(N,) object array: the true marker name of every point of ``case`` (one instance
    of ``template``), None for ghosts."""
    names = np.array(template.marker_names + [None], dtype=object)
    return names[np.where(case.truth >= 0, case.truth, len(names) - 1)]


def score_labels(labeled, truth, raw, names: list[str]) -> dict:
    """Labels of ``labeled`` scored against the markers of ``truth`` by position.

    A marker's label is right in a frame when the point it holds is that marker's true
    point, wrong when it holds another point (another marker's, a ghost), missing when the
    raw capture holds the marker's true point and the label is empty.

    Parameters
    ----------
    labeled, truth, raw : Trial
        The labeler's output; the labeled trial the raw capture was made from; the raw
        capture (every point the labeler was given).
    names : list of str
        The markers to score.

    Returns
    -------
    dict
        ``points`` (true marker points in the raw capture), ``right``, ``wrong``,
        ``missing`` (counts) and their fractions of ``points`` (``*_rate``).
    """
    tol = MATCH_MM * unit_scale(truth.units) / 1000.0  # unit_scale: units per metre
    true = truth.positions[:, [truth.index(n) for n in names]]
    got = np.full_like(true, np.nan)
    for k, n in enumerate(names):
        if n in labeled.labels:
            got[:, k] = labeled.positions[:, labeled.labels.index(n)]
    held = ~np.isnan(got).any(axis=2)
    same = (np.abs(got - true) <= tol).all(axis=2)
    in_raw = np.zeros(held.shape, dtype=bool)
    for f in range(raw.n_frames):
        pts = raw.positions[f][~np.isnan(raw.positions[f]).any(axis=1)]
        if len(pts):
            in_raw[f] = (np.abs(true[f][:, None] - pts[None]).max(axis=2) <= tol).any(axis=1)
    n = int(in_raw.sum())
    out = {
        "points": n,
        "right": int((held & same).sum()),
        "wrong": int((held & ~same).sum()),
        "missing": int((in_raw & ~held).sum()),
    }
    for key in ("right", "wrong", "missing"):
        out[f"{key}_rate"] = out[key] / max(n, 1)
    return out


def name_metrics(res: LabelResult, names: np.ndarray) -> dict:
    """Score labels by marker name against ``names`` (:func:`truth_names`): for results
    whose markers are not the truth's slots (a template adapted to another subject leaves
    markers out).

    Returns
    -------
    dict
        ``accuracy`` and ``wrong_rate`` per observed marker-frame as in
        :func:`label_metrics`, ``labeled_points``.
    """
    slot_names = np.array(list(res.names) + [None], dtype=object)
    got = slot_names[np.where(res.labels >= 0, res.labels, len(res.names))]
    observed = np.array([n is not None for n in names])
    labeled = res.labels >= 0
    n = max(int(observed.sum()), 1)
    return {
        "marker_frames": int(observed.sum()),
        "accuracy": float((observed & labeled & (got == names)).sum() / n),
        "wrong_rate": float((labeled & (got != names)).sum() / n),
        "labeled_points": int(labeled.sum()),
    }


def evaluate_labeling(
    trial: Trial,
    templates: Sequence[Template],
    *,
    ghosts: int = 3,
    drop: int = 5,
    mode: str = "shuffle",
    noise: float = 0.0,
    seed: int = 0,
    **options,
) -> dict:
    """Corrupt a labeled trial, label it and score the labels (``mocapkit eval label``)."""
    case = corrupt(trial, templates, ghosts=ghosts, drop=drop, mode=mode, noise=noise, seed=seed)
    res = label(case.data, templates, **options)
    out = label_metrics(res, case.truth)
    out.update(
        frames=res.sequence.n_frames,
        markers=case.n_slots,
        ghosts=ghosts,
        drop=drop,
        mode=mode,
        noise_mm=noise,
        seed=seed,
        swaps_repaired=len(res.swaps),
        labeler_rf=res.rf,
    )
    return out


def rf_vs_tolerance(
    trial: Trial,
    template: Template,
    tolerances: Sequence[float] = (2, 5, 10, 15, 20, 25, 30, 35, 40),
    *,
    n_frames: int = 100,
    ghosts: int = 0,
    seed: int = 0,
) -> list[dict]:
    """The seed's Fig. 11: single-frame identification of ``n_frames`` random frames per
    absolute link tolerance (mm); RF is the fraction of frames whose whole template is
    identified correctly."""
    from mocapkit.identify import identify

    rng = np.random.default_rng(seed)
    case = corrupt(trial, [template], ghosts=ghosts, drop=0, seed=seed)
    seq = case.data
    frames = np.sort(rng.choice(seq.n_frames, size=min(n_frames, seq.n_frames), replace=False))
    mm = unit_scale(trial.units) / 1000.0
    out = []
    for tol in tolerances:
        tpl = scaled_template(template, trial.units).with_tolerance(tol * mm, "absolute")
        ok = 0
        for f in frames:
            rows = slice(seq.offsets[f], seq.offsets[f + 1])
            res = identify(seq.frame(f), [tpl])
            truth = case.truth[rows]
            want = np.array(
                [
                    np.flatnonzero(truth == m)[0] if (truth == m).any() else -1
                    for m in range(tpl.n_markers)
                ]
            )
            got = res.instances[0].indices if res.instances else np.full_like(want, -1)
            ok += bool((got == want).all())
        out.append(
            {"tolerance_mm": float(tol), "rf": ok / len(frames), "frames": int(len(frames))}
        )
    return out


def rf_vs_points(
    trial: Trial,
    template: Template,
    points: Sequence[int] = (40, 80, 120, 160, 200),
    *,
    n_frames: int = 300,
    seed: int = 0,
    **options,
) -> list[dict]:
    """The seed's Table 12: RF against the number of points per frame. Scenes hold as many
    copies of the subject as fit (shifted 2 m apart and started at different frames) and
    ghost points up to the count; all copies are labeled as instances of one template."""
    M = template.n_markers
    cols = truth_columns(trial, template)
    F = min(n_frames, trial.n_frames)
    mm = unit_scale(trial.units) / 1000.0
    out = []
    for n_points in points:
        k = max(1, n_points // M)
        pos, labels = [], []
        for c in range(k):
            start = (c * trial.n_frames // k) % max(trial.n_frames - F, 1)
            shift = np.array([2000.0 * c, 0.0, 0.0]) * mm
            pos.append(trial.positions[start : start + F, cols] + shift)
            labels += [f"C{c}:{n}" for n in template.marker_names]
        scene = Trial(np.concatenate(pos, axis=1), labels, rate=trial.rate, units=trial.units)
        copies = []
        for c in range(k):
            t = scaled_template(template, trial.units)
            t = Template(f"C{c}", t.markers, t.links, t.tolerance, t.tolerance_mode, units=t.units)
            copies.append(t)
        extra = max(n_points - k * M, 0)
        drop = max(k * M - n_points, 0)
        case = corrupt(scene, copies, ghosts=extra, drop=drop, seed=seed)
        res = label(case.data, [template], instances=k, **options)
        m = label_metrics(res, case.truth)
        out.append(
            {
                "points": int(n_points),
                "instances": k,
                "ghosts": extra,
                "drop": drop,
                "rf": m["rf"],
                "accuracy": m["accuracy"],
                "wrong_rate": m["wrong_rate"],
                "fps": m["fps"],
            }
        )
    return out
