"""Filling a trial's gaps with a trained model."""

from __future__ import annotations

import dataclasses

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.fill.lstm._bundle import LstmModel, _torch, load_model
from mocapkit.fill.lstm._features import fill_unknown
from mocapkit.trial import Trial, split_subject

TO_MM = {"mm": 1.0, "cm": 10.0, "dm": 100.0, "m": 1000.0, "in": 25.4}


def unit_scale(units: str) -> float:
    """Factor from ``units`` to millimetres (the unit the models work in)."""
    try:
        return TO_MM[units.strip().lower()]
    except KeyError:
        raise MocapkitError(
            f"unknown length unit {units!r}; the LSTM knows {sorted(TO_MM)}"
        ) from None


def subject_columns(trial: Trial, markers: list[str]) -> tuple[list[list[int]], list[str]]:
    """Columns of each subject carrying the whole marker set, in model order, and the
    markers the closest subject lacks (empty when one subject matches)."""
    names = set(markers)
    groups: dict[str, dict[str, list[int]]] = {}
    for c, label in enumerate(trial.labels):
        subject, name = split_subject(label)
        if name in names:
            groups.setdefault(subject, {}).setdefault(name, []).append(c)
    matches, lacking = [], list(markers)
    for cols in groups.values():
        dup = [n for n, c in cols.items() if len(c) > 1]
        if dup:
            raise MocapkitError(f"marker names {dup} appear twice for one subject")
        absent = [m for m in markers if m not in cols]
        if not absent:
            matches.append([cols[m][0] for m in markers])
        elif len(absent) < len(lacking):
            lacking = absent
    return matches, ([] if matches else lacking)


def model_matches(trial: Trial, model=None) -> bool:
    """True when ``fill_lstm`` can fill ``trial``: some subject carries every marker of
    ``model``, and no subject that does has one of them missing in every frame.

    Parameters
    ----------
    trial : Trial
    model : LstmModel, str or Path, optional
        A loaded model or a model directory; the shipped default when omitted.
    """
    subjects = subject_columns(trial, load_model(model).markers)[0]
    seen = ~trial.missing
    return bool(subjects) and all(seen[:, cols].any(axis=0).all() for cols in subjects)


def predict_features(
    model: LstmModel,
    z: np.ndarray,
    unknown: np.ndarray,
    step: int = 1,
    needed: np.ndarray | None = None,
    phases: int | None = None,
) -> np.ndarray:
    """Run the network over a whole sequence in overlapping windows.

    Parameters
    ----------
    model : LstmModel
    z : (N, M, 3) ndarray
        Normalised features, zero where unknown.
    unknown : (N, M) ndarray of bool
    step : int
        Frames of the input per model frame: the ``step`` phases ``z[i::step]`` run as
        separate sequences at the model's rate; each phase's prediction is interpolated
        linearly to every frame and the phases are averaged (interleaving them raw would
        make the estimate zigzag between two slightly different predictions).
    needed : (N,) ndarray of bool, optional
        Frames that need a prediction; windows without any are skipped (their frames
        come back NaN).
    phases : int, optional
        Run only the first ``phases`` phases (all when omitted): one phase halves the time
        and, on the CMU benchmarks, changes gap errors by under 2 % (single-frame dropouts
        by 10-20 %).

    Returns
    -------
    (N, M, 3) ndarray
        Predicted normalised features.
    """
    torch = _torch()
    n, m, _ = z.shape
    win = model.window
    pieces = []  # (phase, start, length)
    runs = range(step if phases is None else max(1, min(step, phases)))
    for phase in runs:
        length = len(range(phase, n, step))
        # windows overlap by a quarter: enough for the cross-fade, cheap on long trials
        starts = list(range(0, max(length - win, 0) + 1, max(3 * win // 4, 1)))
        if starts[-1] + win < length:
            starts.append(length - win)
        rows_of = np.arange(phase, n, step)
        pieces += [
            (phase, s, min(win, length))
            for s in starts
            if needed is None or needed[rows_of[s : s + win]].any()
        ]
    out = np.zeros((step, n, 3 * m))
    weight = np.zeros((step, n))
    zin = z.reshape(n, 3 * m).astype(np.float32)
    uin = unknown.astype(np.float32)
    if not pieces:
        return np.full((n, m, 3), np.nan)
    for length in sorted({p[2] for p in pieces}):
        group = [p for p in pieces if p[2] == length]
        rows = [np.arange(ph, n, step)[s : s + length] for ph, s, _ in group]
        x = torch.from_numpy(np.stack([zin[r] for r in rows]))
        u = torch.from_numpy(np.stack([uin[r] for r in rows]))
        with torch.inference_mode():
            y = model.net(x, u).numpy().astype(np.float64)
        # triangular cross-fade: a window's middle, where it sees both sides, counts most
        w = np.minimum(np.arange(1, length + 1), np.arange(length, 0, -1)).astype(float)
        for (ph, _, _), r, yr in zip(group, rows, y, strict=True):
            out[ph, r] += w[:, None] * yr
            weight[ph, r] += w
    frames = np.arange(n)
    full = np.zeros((n, 3 * m))
    for ph in runs:
        at = np.arange(ph, n, step)
        with np.errstate(invalid="ignore", divide="ignore"):
            full += _interp_rows(frames, at, out[ph, at] / weight[ph, at, None])
    return (full / len(runs)).reshape(n, m, 3)


def _interp_rows(t: np.ndarray, at: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(len(t), C) linear interpolation of rows ``y`` known at sorted frames ``at``."""
    if len(at) == len(t):
        return y
    j = np.clip(np.searchsorted(at, t, side="right") - 1, 0, len(at) - 1)
    k = np.minimum(j + 1, len(at) - 1)
    span = np.maximum(at[k] - at[j], 1)
    w = np.clip((t - at[j]) / span, 0.0, 1.0)[:, None]
    return (1 - w) * y[j] + w * y[k]


def fill_positions(
    model: LstmModel,
    Y: np.ndarray,
    fill: np.ndarray,
    rate: float,
    match_edges: bool = True,
    phases: int | None = 1,
    fit: bool = True,
) -> np.ndarray:
    """Fill ``fill`` samples of (N, M, 3) millimetre positions in model marker order
    (``fit=False``: without the neighbourhood fit the model's config may ask for)."""
    torch = _torch()
    feat = model.featurizer
    centre = feat.centre(Y)
    X, known = feat.features(Y, centre)
    net = model.net
    mean = net.mean.numpy().reshape(-1, 3).astype(np.float64)
    std = net.std.numpy().reshape(-1, 3).astype(np.float64)
    if model.config.get("inputs", "zero") == "interp":
        X = fill_unknown(X, known)
    z = np.where(np.isfinite(X), (np.nan_to_num(X) - mean) / std, 0.0)
    step = max(1, int(round(rate / model.rate)))
    # frames near a fill sample (its gap edges and the neighbouring model frames)
    near = np.convolve(fill.any(axis=1), np.ones(4 * step + 1), mode="same") > 0
    with torch.inference_mode():
        zp = predict_features(model, z, ~known, step, needed=near, phases=phases)
    pred = zp * std + mean
    if not fit and feat.segment:
        feat = dataclasses.replace(feat, segment=0)
    # the fit at the network's own frames (the others are interpolated predictions)
    return feat.positions(pred, Y, centre, fill, match_edges, rate, every=step)


def fill_lstm(
    trial: Trial,
    mask: np.ndarray | None = None,
    model=None,
    *,
    match_edges: bool = True,
    phases: int | None = 1,
    fit: bool = True,
) -> Trial:
    """Fill missing markers with a trained LSTM; observed samples are never changed.

    Parameters
    ----------
    trial : Trial
        Each subject that carries the model's whole marker set is filled; other markers
        are left as they are.
    mask : (F, M) ndarray of bool, optional
        Fill only these samples (of those missing); all missing samples when omitted.
    model : LstmModel, str or Path, optional
        A loaded model or a model directory; the shipped CMU 41-marker model when omitted.
    match_edges : bool
        Shift each filled run linearly so that it meets the observed trajectory at both
        ends of the gap.
    phases : int or None
        For a trial faster than the model (120 Hz for a 60 Hz model), how many of its
        sub-sampled phases to run, each interpolated to every frame and averaged; ``None``
        runs all.  One (the default) is twice as fast as two and, on the CMU benchmarks,
        within 2 % on gaps (10-20 % worse on single-frame dropouts, which splines fill).
    fit : bool
        Place markers by fitting the predicted neighbourhood onto the observed one where
        the model's config asks for it (the shipped default does: on the CMU test parts
        it halves the error of 100-250-frame gaps); ``False`` is the fast path, about
        half the time, that places them from parent and children only.

    Returns
    -------
    Trial
        A copy with the samples filled, marked in ``filled`` and logged.
    """
    model = load_model(model)
    subjects, lacking = subject_columns(trial, model.markers)
    if not subjects:
        raise MocapkitError(
            f"the trial's marker set does not match the LSTM model "
            f"{model.name!r}: it lacks {lacking[:8]}"
            f"{' ...' if len(lacking) > 8 else ''}"
        )
    missing = trial.missing
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != missing.shape:
            raise MocapkitError(f"mask must have shape {missing.shape}, got {mask.shape}")
        missing = missing & mask
    scale = unit_scale(trial.units)
    out = trial.copy()
    n_filled = 0
    for cols in subjects:
        Y = trial.positions[:, cols] * scale
        empty = np.isnan(Y).any(axis=2).all(axis=0)
        if empty.any():
            raise MocapkitError(
                f"marker {trial.labels[cols[int(np.argmax(empty))]]!r} is "
                f"missing in every frame: the LSTM needs it seen at least once"
            )
        fill = missing[:, cols]
        if not fill.any():
            continue
        filled = fill_positions(model, Y, fill, trial.rate, match_edges, phases, fit) / scale
        ok = fill & np.isfinite(filled).all(axis=2)
        for j, c in enumerate(cols):
            out.positions[ok[:, j], c] = filled[ok[:, j], j]
            out.filled[ok[:, j], c] = True
        n_filled += int(ok.sum())
    out.add_log(
        "fill_lstm",
        model=model.name,
        model_path=str(model.path),
        samples=n_filled,
        match_edges=match_edges,
        phases=phases,
        fit=bool(fit and model.featurizer.segment),
    )
    return out
