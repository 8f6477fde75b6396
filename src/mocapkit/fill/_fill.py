"""``fill``: every gap of a trial by one method, or by the expected best one (``auto``)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.fill._analysis import GapInfo, analyze_gaps
from mocapkit.fill._bones import learned_links, project_bones
from mocapkit.fill._interp import linear_fill, spline_fill, woltring_fill, woltring_gcv
from mocapkit.fill._pca import PCAFiller
from mocapkit.fill._rigid import pattern_fill, rigid_fill
from mocapkit.fill._segments import (
    distance_spread,
    learn_segments,
    segments_from_template,
    template_links,
)
from mocapkit.fill._sigma import state_sigma
from mocapkit.trial import Trial

SHORT_GAP_SECONDS = 0.2  # auto: a cubic spline is the most accurate up to here
SPLINE_REACH_SECONDS = 0.5  # model averaging drops the splines beyond this gap length
RIGID_REL_SPREAD = 0.08  # learned rigid donors: distance varies by less than 8 %
AVERAGE_CANDIDATES = ("spline", "pattern", "rigid", "pca")


@dataclass
class Window:
    """Rows ``offset .. offset + len(x)`` of the positions around one gap ``s .. e - 1``
    (window rows) of marker ``m``; ``x`` may hide more of ``m`` than the trial does."""

    x: np.ndarray
    offset: int
    m: int
    s: int
    e: int

    @property
    def rows(self) -> np.ndarray:
        return np.arange(self.s, self.e)


class Problem:
    """What the fills of one trial share: the predictor positions, marker relations and
    caches.

    ``base`` holds the observed samples plus every gap of at most ``short`` frames filled
    by cubic spline, so that scattered dropouts of other markers do not stop the
    model-based methods from using them.
    """

    def __init__(
        self,
        trial: Trial,
        templates: Sequence = (),
        short: int = 0,
        smoothing: float | None = None,
    ):
        self.trial = trial
        self.rate = trial.rate
        self.observed = ~trial.missing
        self.templates = list(templates)
        self.links = template_links(trial, templates) if templates else []
        self.short = short
        self.smoothing = smoothing
        self._lam: dict[int, float] = {}
        self.external: dict[str, dict] = {}  # whole-trial estimates (the LSTM), by method
        self.short_choice: dict[tuple[int, int], str] = {}

    # what only the model-based methods need is built on first use
    @cached_property
    def spread(self) -> tuple[np.ndarray, np.ndarray]:
        return distance_spread(self.trial.positions)

    @property
    def mean(self) -> np.ndarray:
        return self.spread[0]

    @property
    def std(self) -> np.ndarray:
        return self.spread[1]

    @cached_property
    def segments(self) -> list[list[int]]:
        groups = segments_from_template(self.trial, self.templates) if self.templates else []
        return groups or learn_segments(self.trial, spread=self.spread)

    @cached_property
    def base(self) -> np.ndarray:
        base = self.trial.positions.copy()
        if self.short > 0:
            for m, rows in _short_gap_rows(self.observed, self.short).items():
                base[rows, m] = spline_fill(self.trial.positions[:, m], rows)
        return base

    @cached_property
    def pca(self) -> PCAFiller:
        return PCAFiller(self.base, self.observed, self.mean)

    def window(self, m: int, s: int, e: int, context: int) -> Window:
        """The rows around gap ``s .. e - 1`` of ``m``: other markers as in ``base``, ``m``
        as observed (its own short gaps are not prefilled for it)."""
        a, b = max(s - context, 0), min(e + context, self.trial.n_frames)
        x = self.base[a:b].copy()
        x[:, m] = self.trial.positions[a:b, m]
        return Window(x, a, m, s - a, e - a)

    def lam(self, m: int) -> float:
        if self.smoothing is not None:
            return self.smoothing
        if m not in self._lam:
            self._lam[m] = woltring_gcv(self.trial.positions[:, m])
        return self._lam[m]

    def donors(
        self, w: Window, k: int, max_rel: float | None = None, pool: Sequence[int] | None = None
    ) -> list[int]:
        """Up to ``k`` markers of ``pool`` (default all) observed through the gap and its
        ends, most rigidly linked to ``w.m`` first."""
        # visible in base first (cheap), then in the window, which may hide more markers
        rows = slice(w.s - 1, w.e + 1)
        seen = self.base_finite[w.offset + w.s - 1 : w.offset + w.e + 1].all(axis=0)
        cand = np.arange(self.std.shape[0]) if pool is None else np.asarray(pool, int)
        spread = self.std[w.m, cand]
        ok = (cand != w.m) & seen[cand] & np.isfinite(spread)
        if max_rel is not None:
            ok &= spread <= max_rel * self.mean[w.m, cand]
        out = []
        for i in np.argsort(np.where(ok, spread, np.inf), kind="stable"):
            if not ok[i] or len(out) == k:
                break
            if np.isfinite(w.x[rows, cand[i]]).all():
                out.append(int(cand[i]))
        return out

    @cached_property
    def base_finite(self) -> np.ndarray:
        return np.isfinite(self.base).all(axis=2)

    def segment_of(self, m: int) -> list[int]:
        for seg in self.segments:
            if m in seg:
                return [c for c in seg if c != m]
        return []


def _short_gap_rows(observed: np.ndarray, short: int) -> dict[int, np.ndarray]:
    from mocapkit.gaps import find_gaps

    out: dict[int, list] = {}
    for g in find_gaps(~observed, interior=True):
        if g.length <= short:
            out.setdefault(g.marker, []).append(np.arange(g.start, g.start + g.length))
    return {m: np.concatenate(r) for m, r in out.items()}


# -- methods on one gap: (problem, window) -> (L, 3) estimate, or None if not applicable --
def _linear(p: Problem, w: Window):
    return linear_fill(w.x[:, w.m], w.rows)


def _spline(p: Problem, w: Window):
    c = max(2 * (w.e - w.s), 30)  # a cubic spline's reach: beyond this it changes nothing
    a = max(w.s - c, 0)
    return spline_fill(w.x[a : w.e + c, w.m], w.rows - a)


def _woltring(p: Problem, w: Window):
    c = max(2 * (w.e - w.s), 60)
    a = max(w.s - c, 0)
    return woltring_fill(w.x[a : w.e + c, w.m], w.rows - a, p.lam(w.m))


def _pattern(p: Problem, w: Window):
    donors = p.donors(w, k=3)
    if not donors:
        return None
    weights = 1.0 / np.maximum(p.std[w.m, donors], 1e-9) ** 2
    return pattern_fill(w.x, w.m, w.s, w.e, donors, weights)


def _rigid(p: Problem, w: Window):
    donors = p.donors(w, k=5, pool=p.segment_of(w.m))
    if len(donors) < 3:
        donors = p.donors(w, k=4, max_rel=RIGID_REL_SPREAD)
    return rigid_fill(w.x, w.m, w.s, w.e, donors)


def _pca(p: Problem, w: Window):
    return p.pca.fill(w.x, w.offset, w.m, w.s, w.e)


def _external(name: str) -> Callable:
    def run(p: Problem, w: Window):
        est = p.external.get(name)
        if est is None:
            return None
        key = (w.m, w.offset + w.s, w.offset + w.e)
        return est.get(key)

    return run


GAP_METHODS: dict[str, Callable[[Problem, Window], np.ndarray | None]] = {
    "linear": _linear,
    "spline": _spline,
    "woltring": _woltring,
    "pattern": _pattern,
    "rigid": _rigid,
    "pca": _pca,
    "lstm": _external("lstm"),
}


# -- model averaging (Tits et al. 2018) -----------------------------------------------------
def _test_intervals(w: Window, ok: np.ndarray, n: int = 2) -> list[tuple[int, int]]:
    """Stretches of ``w.m`` as long as the gap (or shorter, down to a quarter), observed
    (``ok``, window rows) with a margin, just before and just after the gap: where the
    candidates are scored."""
    length = w.e - w.s
    margin = max(length // 4, 3)
    out = []
    for side in (-1, 1):
        for want in (length, length // 2, length // 4):
            if want < 3:
                break
            if side < 0:
                a, b = w.s - margin - want, w.s - margin
            else:
                a, b = w.e + margin, w.e + margin + want
            if a >= 1 and b + 1 <= len(ok) and ok[a - 1 : b + 1].all():
                out.append((a, b))
                break
    return out[:n]


def _judging_intervals(p: Problem, w: Window, learned_first: bool) -> list[tuple[int, int]]:
    """The :func:`_test_intervals` of gap ``w`` that model averaging scores candidates on;
    none when the learned model is first in line and they are under half the gap's
    length: stretches that short cannot judge a gap this long (the frame-wise candidates
    look as good as the network there and are not over the gap; bench_lstm, 600-frame
    gaps tested on 150 frames: 6.0 cm against 3.5 cm for the network alone), so the
    model is trusted."""
    tests = _test_intervals(w, p.observed[w.offset : w.offset + len(w.x), w.m])
    if learned_first and 2 * sum(b - a for a, b in tests) < w.e - w.s:
        return []
    return tests


def _absent(w: Window) -> np.ndarray:
    """(M,) bool: ``w.m`` and every marker that is not visible through the real gap."""
    absent = ~np.isfinite(w.x[w.s - 1 : w.e + 1]).all(axis=(0, 2))
    absent[w.m] = True
    return absent


def _hide(w: Window, a: int, b: int) -> Window:
    """The window with rows ``a .. b - 1`` hidden for ``w.m`` and for every marker that is
    not visible through the real gap: the test stretch copies the gap's visibility."""
    absent = _absent(w)
    x = w.x.copy()
    x[a:b, absent] = np.nan
    return Window(x, w.offset, w.m, a, b)


def average_fill(
    p: Problem,
    w: Window,
    candidates: Sequence[str] = AVERAGE_CANDIDATES,
    validation: dict | None = None,
    bones: bool = False,
) -> tuple[np.ndarray | None, dict]:
    """Model averaging: each candidate's estimate weighted by ``1 / e^2``, ``e`` its RMS
    error when it reconstructs observed stretches of the same marker next to the gap,
    with the markers that are missing in the gap hidden there too.

    ``validation`` carries whole-trial candidates' estimates on those stretches (keyed
    by method, then by ``(marker, start, stop)`` in trial rows). With ``bones`` the
    average is projected onto the link lengths (:func:`project_bones`) when that lowers
    the error on the test stretches.

    Returns
    -------
    estimate : (L, 3) ndarray or None
    info : dict
        ``weights`` and ``errors`` per candidate (validation RMS, trial units) and
        ``bones`` (whether the projection was applied).
    """
    est = {}
    if w.e - w.s > SPLINE_REACH_SECONDS * p.rate:  # splines never compete on long gaps
        candidates = [c for c in candidates if c not in INTERPOLATORS] or list(candidates)
    for name in candidates:
        e = GAP_METHODS[name](p, w)
        if e is not None and np.isfinite(e).all():
            est[name] = e
    if not est:
        return None, {}
    tests = _judging_intervals(p, w, candidates[0] in p.external)
    trials = []  # per test stretch: (window, truth, {name: estimate})
    for a, b in tests:
        hw = _hide(w, a, b)
        got = {}
        for name in est:
            if name in p.external:
                e = (validation or {}).get(name, {}).get((w.m, w.offset + a, w.offset + b))
            else:
                e = GAP_METHODS[name](p, hw)
            if e is not None and np.isfinite(e).all():
                got[name] = e
        trials.append((hw, w.x[a:b, w.m], got))
    err = {}
    for name in est:
        sq = [np.sum((got[name] - truth) ** 2, axis=1) for _, truth, got in trials if name in got]
        if sq:
            err[name] = float(np.sqrt(np.mean(np.concatenate(sq))))
    if not err:  # nowhere to test: trust the order of the candidate list
        name = next(n for n in candidates if n in est)
        out = _bone_projection(p, w, est[name]) if bones else est[name]
        return out, {"weights": {name: 1.0}, "errors": {}, "bones": bones}
    best = min(err.values())
    floor = max(best, 1e-9 * (1.0 + np.abs(w.x[w.s - 1, w.m]).max()))
    # candidates far worse than the best only add noise: keep those within 3x
    weights = {n: 1.0 / max(e, floor) ** 2 for n, e in err.items() if e <= 3.0 * best}
    total = sum(weights.values())
    weights = {n: v / total for n, v in weights.items()}
    out = sum(weights[n] * est[n] for n in weights)
    use_bones = False
    if bones:
        plain = projected = 0.0
        for hw, truth, got in trials:
            if not all(n in got for n in weights):
                continue
            avg = sum(weights[n] * got[n] for n in weights)
            plain += float(np.sum((avg - truth) ** 2))
            projected += float(np.sum((_bone_projection(p, hw, avg) - truth) ** 2))
        use_bones = projected < plain
        if use_bones:
            out = _bone_projection(p, w, out)
    return out, {"weights": weights, "errors": err, "bones": use_bones}


# -- fill -------------------------------------------------------------------------------
METHOD_NAMES = (
    "auto",
    "linear",
    "spline",
    "woltring",
    "pattern",
    "rigid",
    "pca",
    "average",
    "lstm",
)


def _context(p: Problem, length: int, method: str) -> int:
    if method in ("linear", "spline", "woltring"):
        return max(2 * length, 60)
    # the model-based methods see the gap's ends and the stretches model averaging tests
    # them on (the PCA learns from the whole trial, not from the window)
    return 2 * length + 30


ABSURD = 1e12  # coordinates beyond this (any unit) are corrupt data, not a capture


def fill(
    trial: Trial,
    method: str = "auto",
    max_gap: int | None = None,
    template=None,
    *,
    smoothing: float | None = None,
    bones: bool | None = None,
    short_gap: float = SHORT_GAP_SECONDS,
    candidates: Sequence[str] | None = None,
    lstm: bool | None = None,
    sigma: bool = True,
    max_sigma: float | None = None,
    progress: Callable[[int], None] | None = None,
) -> tuple[Trial, dict]:
    """Fill the gaps of a trial.

    Parameters
    ----------
    trial : Trial
        Not modified.
    method : str
        ``linear``, ``spline`` (cubic), ``woltring`` (quintic smoothing spline),
        ``pattern`` (donor), ``rigid`` (Kabsch on >= 3 segment markers), ``pca``
        (Gløersen & Federolf), ``average`` (Tits et al. model averaging of spline,
        pattern, rigid and PCA), ``lstm`` (:mod:`mocapkit.fill.lstm`) or ``auto``: a cubic
        spline for gaps up to ``short_gap`` seconds, model averaging (with the LSTM among
        the candidates when a matching model is installed) for longer ones.
    max_gap : int, optional
        Leave gaps longer than this many frames empty (they are reported).
    template : Template or list of Template, optional
        Rigid groups or chains give segment membership (else learned from the trial);
        links give the bone lengths kept by the projection.
    smoothing : float, optional
        Woltring penalty; default by generalised cross-validation.
    bones : bool, optional
        Project filled long gaps onto link lengths (template links, else the trial's most
        rigid pairs). Default on for ``auto`` and ``average``.
    candidates : sequence of str, optional
        Methods that ``average`` and ``auto`` combine.
    lstm : bool, optional
        ``False`` keeps ``auto`` from adding the LSTM to its candidates (by default it
        does when :func:`mocapkit.fill.lstm.model_matches` the trial).
    sigma : bool
        State a 1-sigma uncertainty for every filled sample (:mod:`mocapkit.fill._sigma`:
        observed stretches like each gap are hidden and filled once more by the same
        method); ``False`` skips that second fill.
    max_sigma : float, optional
        Leave filled samples whose stated sigma is above this many mm empty (reported in
        ``left``).
    progress : callable, optional
        Called with the number of gaps done since the last call.

    Returns
    -------
    filled : Trial
        A copy; gaps filled, ``filled`` marks the new samples, ``fill_sigma`` (F, M) their
        stated sigma (trial units, NaN elsewhere), one log entry added.
    report : dict
        Per gap: marker, frame, length, method, (for averaging) the weights and
        ``sigma_mm`` (one per frame); gaps left empty with the reason.
    """
    t0 = time.perf_counter()
    _check_fill_arguments(trial, method, max_gap, smoothing, max_sigma, sigma)
    templates = (
        []
        if template is None
        else (list(template) if isinstance(template, list | tuple) else [template])
    )
    short = int(round(short_gap * trial.rate))
    cands = tuple(candidates or AVERAGE_CANDIDATES)
    for c in cands:
        if c not in GAP_METHODS:
            raise MocapkitError(f"unknown candidate method {c!r}")
    if bones is None:
        bones = method in ("auto", "average")

    out = trial.copy()
    gaps = analyze_gaps(trial, interior=False)
    todo = _gaps_to_fill(gaps, max_gap)
    if not todo:
        return _finish(out, trial, gaps, method, max_gap, t0)

    p = Problem(trial, templates, short=short, smoothing=smoothing)
    has_long = any(g.length > short for g in todo)
    lstm_ok = method == "lstm" or (
        method == "auto" and lstm is not False and has_long and _lstm_available(trial)
    )
    if method == "lstm" and not lstm_ok:
        raise MocapkitError("method 'lstm' needs mocapkit.fill.lstm (and torch)")
    if method == "auto" and lstm_ok:
        # first in line: where a long gap leaves nowhere to test the candidates, the
        # learned model is the one trusted (bench_lstm: 600-frame gaps 3.5 cm against
        # 5.5 cm for the first classical candidate)
        cands = ("lstm",) + cands
    validation = {}
    if lstm_ok:
        try:
            validation = _run_external(p, todo, short, method, cands)
        except MocapkitError:
            if method == "lstm":
                raise
            p.external.clear()  # auto goes on without the network

    batched: dict[tuple[int, str], list[GapInfo]] = {}
    for g in todo:
        name = method
        if method == "auto":
            name = _short_method(p, g.marker, g.length) if g.length <= short else "average"
        if name in INTERPOLATORS and not (bones and g.length > short):
            batched.setdefault((g.marker, name), []).append(g)
            continue
        _fill_by_model(out, p, g, name, method, (cands, validation), bones, short)
        if progress is not None:
            progress(1)
    # interpolations: one curve per marker through all its samples fills all its gaps
    for (m, name), group in batched.items():
        _fill_by_curve(out, p, trial, m, name, group)
        if progress is not None:
            progress(len(group))
    for g in todo:
        g.visible_neighbours = [
            trial.labels[o]
            for o in p.segment_of(g.marker)
            if p.observed[g.start - 1 : g.stop + 1, o].all()
        ]
    if sigma:

        def refill(t: Trial) -> Trial:
            return fill(
                t,
                method,
                max_gap,
                template,
                smoothing=smoothing,
                bones=bones,
                short_gap=short_gap,
                candidates=candidates,
                lstm=lstm,
                sigma=False,
            )[0]

        _state_sigma(out, trial, [g for g in todo if g.method], refill, max_sigma, gaps)
    return _finish(out, trial, gaps, method, max_gap, t0)


def _check_fill_arguments(
    trial: Trial, method: str, max_gap, smoothing, max_sigma, sigma: bool
) -> None:
    """:class:`MocapkitError` for arguments :func:`fill` cannot work with, or a trial
    with nothing to fill from."""
    if method not in METHOD_NAMES:
        raise MocapkitError(
            f"unknown fill method {method!r}; use one of {', '.join(METHOD_NAMES)}"
        )
    if max_gap is not None and int(max_gap) < 1:
        raise MocapkitError(f"max_gap must be at least 1 frame, got {max_gap}")
    if smoothing is not None and not (np.isfinite(smoothing) and smoothing > 0):
        raise MocapkitError(f"smoothing must be a finite number > 0, got {smoothing}")
    _check_max_sigma(max_sigma, sigma)
    if trial.n_markers == 0 or not np.isfinite(trial.positions).any():
        raise MocapkitError(
            "nothing to fill: the trial has no observed marker sample", trial.source.get("path")
        )
    big = float(np.nanmax(np.abs(trial.positions)))
    if big > ABSURD:  # differences and squares would overflow: not a position
        raise MocapkitError(
            f"coordinates reach {big:.3g} {trial.units}: not a physical position",
            trial.source.get("path"),
        )


def _gaps_to_fill(gaps: list[GapInfo], max_gap) -> list[GapInfo]:
    """The interior gaps no longer than ``max_gap``; the others get their note."""
    todo = []
    for g in gaps:
        if not g.interior:
            g.note = "before the first or after the last observation"
        elif max_gap is not None and g.length > max_gap:
            g.note = f"longer than max_gap ({max_gap} frames)"
        else:
            todo.append(g)
    return todo


def _fill_by_model(
    out: Trial,
    p: Problem,
    g: GapInfo,
    name: str,
    method: str,
    averaging: tuple,
    bones: bool,
    short: int,
) -> None:
    """Fill gap ``g`` of ``out`` with method ``name`` (a model over a window of the
    trial, or the average of ``averaging`` = (candidates, validation)), projected on
    the bone lengths where asked; ``g`` gets its method or the note of why not."""
    w = p.window(g.marker, g.start, g.stop, _context(p, g.length, method))
    if name == "average":
        cands, validation = averaging
        est, info = average_fill(p, w, cands, validation, bones=bones)
        if info.get("weights"):
            g.method = (
                "average(" + ", ".join(f"{k} {v:.2f}" for k, v in info["weights"].items()) + ")"
            )
            if info.get("bones"):
                g.method += " + bones"
    else:
        est = GAP_METHODS[name](p, w)
        g.method = name
    if est is None or not np.isfinite(est).all():
        g.method, g.note = None, f"{name}: not applicable (too few visible markers)"
        return
    if bones and name != "average" and g.length > short:
        est = _bone_projection(p, w, est)
    out.positions[g.start : g.stop, g.marker] = est
    out.filled[g.start : g.stop, g.marker] = True


def _fill_by_curve(
    out: Trial, p: Problem, trial: Trial, m: int, name: str, group: list[GapInfo]
) -> None:
    """Fill the gaps ``group`` of marker ``m`` with one interpolating curve ``name``
    through all its samples; a non-finite estimate (overflow) leaves its gap empty,
    with a note."""
    rows = np.concatenate([np.arange(g.start, g.stop) for g in group])
    est = _interpolate(p, name, trial.positions[:, m], rows, m)
    k = 0
    for g in group:
        e, k = est[k : k + g.length], k + g.length
        if np.isfinite(e).all():
            out.positions[g.start : g.stop, m] = e
            out.filled[g.start : g.stop, m] = True
            g.method = name
        else:
            g.method, g.note = None, f"{name}: non-finite estimate"


def _check_max_sigma(max_sigma: float | None, sigma: bool) -> None:
    if max_sigma is None:
        return
    if not sigma:
        raise MocapkitError("max_sigma needs the stated uncertainty (sigma=True)")
    if not (np.isfinite(max_sigma) and max_sigma > 0):
        raise MocapkitError(f"max_sigma must be a finite number of mm > 0, got {max_sigma}")


def _state_sigma(
    out: Trial,
    trial: Trial,
    done: list[GapInfo],
    refill: Callable,
    max_sigma: float | None,
    gaps: list[GapInfo],
) -> None:
    """``out.fill_sigma`` for the new samples (earlier fills' sigma kept), each gap's
    ``sigma_mm``; with ``max_sigma`` the samples above it emptied and reported."""
    from mocapkit.units import MM_PER_UNIT

    new = state_sigma(trial, out, done, refill)
    old = trial.fill_sigma
    out.fill_sigma = new if old is None else np.where(np.isnan(new), old, new)
    mm = MM_PER_UNIT.get(trial.units.strip().lower(), 1.0)
    for g in done:
        s = new[g.start : g.stop, g.marker] * mm
        g.sigma_mm = [round(float(v), 3) for v in s]
        if max_sigma is None or not (s > max_sigma).any():
            continue
        over = s > max_sigma
        rows = np.arange(g.start, g.stop)[over]
        out.positions[rows, g.marker] = np.nan
        out.filled[rows, g.marker] = False
        out.fill_sigma[rows, g.marker] = np.nan
        g.sigma_mm = [None if o else v for o, v in zip(over, g.sigma_mm, strict=True)]
        note = f"stated sigma above max_sigma ({max_sigma:g} mm)"
        if over.all():
            g.method, g.note = None, note
            continue
        from mocapkit.gaps import missing_runs

        for a, n in zip(*missing_runs(over), strict=True):
            gaps.append(
                GapInfo(
                    g.marker,
                    g.label,
                    g.start + int(a),
                    int(n),
                    g.frame + int(a),
                    True,
                    n / trial.rate,
                    note=note,
                )
            )


INTERPOLATORS = ("linear", "spline", "woltring")


def _interpolate(p: Problem, name: str, x: np.ndarray, rows: np.ndarray, m: int) -> np.ndarray:
    if name == "linear":
        return linear_fill(x, rows)
    if name == "spline":
        return spline_fill(x, rows)
    return woltring_fill(x, rows, p.lam(m))


def _short_method(p: Problem, m: int, length: int, n_tests: int = 32) -> str:
    """Cubic or Woltring spline for short gaps of marker ``m``: whichever reconstructs
    ``n_tests`` hidden observed stretches of about this length, spread evenly over the
    trial, better (the Woltring spline must win by 30 %: the cubic one keeps fast
    movements that the smoothing takes off). Lengths are tested in powers of 2."""
    length = 1 << max(int(length) - 1, 0).bit_length()
    key = (m, length)
    if key not in p.short_choice:
        ctx = max(2 * length, 12)
        ok = p.observed[:, m]
        n = len(ok)
        # any observed stretch with observed edges, other gaps around it or not: fully
        # observed spans cluster where the motion is calm, and would test only there
        span = length + 2
        csum = np.concatenate([[0], np.cumsum(ok)])
        starts = np.flatnonzero(csum[span:] - csum[:-span] == span) + 1  # gap starts
        choice = "spline"
        if starts.size:
            picks = starts[
                np.linspace(0, starts.size - 1, min(n_tests, starts.size)).astype(np.int64)
            ]
            err = {"spline": 0.0, "woltring": 0.0}
            for s in picks:
                a, b = max(s - ctx, 0), min(s + length + ctx, n)
                x = p.trial.positions[a:b, m].copy()
                truth = x[s - a : s - a + length].copy()
                x[s - a : s - a + length] = np.nan
                rows = np.arange(s - a, s - a + length)
                for name in err:
                    err[name] += float(np.sum((_interpolate(p, name, x, rows, m) - truth) ** 2))
            choice = "woltring" if err["woltring"] < 0.7 * err["spline"] else "spline"
        p.short_choice[key] = choice
    return p.short_choice[key]


def _bone_projection(p: Problem, w: Window, est: np.ndarray, n_std: float = 1.0) -> np.ndarray:
    """Template links keep their template lengths; without a template, the marker's most
    rigid partners keep the length measured at the two ends of the gap (blended across
    it), within ``n_std`` standard deviations of its variation over the trial."""
    links = [(b if a == w.m else a, lo, hi) for a, b, lo, hi in p.links if w.m in (a, b)]
    if links:
        partners = w.x[w.s : w.e][:, [j for j, _, _ in links]]
        return project_bones(est, partners, [(lo, hi) for _, lo, hi in links])
    links = learned_links(p.mean, p.std, w.m)
    if not links:
        return est
    cols = [j for j, _, _ in links]
    ends = w.x[[w.s - 1, w.e]]  # (2, M, 3): both ends are observed for the marker
    length = np.linalg.norm(ends[:, cols] - ends[:, [w.m]], axis=2)  # (2, K)
    mean = np.where(np.isfinite(length), length, p.mean[w.m, cols])
    a = ((np.arange(w.s, w.e) - (w.s - 1)) / float(w.e - w.s + 1))[:, None]
    centre = (1.0 - a) * mean[0] + a * mean[1]  # (L, K)
    half = n_std * p.std[w.m, cols]
    return project_bones(est, w.x[w.s : w.e][:, cols], (centre - half, centre + half))


def _lstm_available(trial: Trial) -> bool:
    try:
        from mocapkit.fill.lstm import model_matches
    except ImportError:
        return False
    try:
        return bool(model_matches(trial))
    except (MocapkitError, OSError, ValueError):  # no usable model installed
        return False


def _run_external(
    p: Problem, todo: list[GapInfo], short: int, method: str, cands: Sequence[str]
) -> dict:
    """Run the LSTM once on the gaps it may fill and once more on the test stretches of
    model averaging; store the first as a candidate and return the second."""
    from mocapkit.fill.lstm import fill_lstm

    long = [g for g in todo if method == "lstm" or g.length > short]
    mask = np.zeros(p.observed.shape, dtype=bool)
    for g in long:
        mask[g.start : g.stop, g.marker] = True
    filled = fill_lstm(p.trial, mask=mask).positions
    p.external["lstm"] = {
        (g.marker, g.start, g.stop): filled[g.start : g.stop, g.marker] for g in long
    }
    if method == "lstm" or "lstm" not in cands:
        return {}
    hidden = p.trial.copy()
    tests = {}
    for g in long:
        w = p.window(g.marker, g.start, g.stop, _context(p, g.length, "average"))
        absent = _absent(w)  # the test stretch copies the gap's visibility, as in _hide
        for a, b in _judging_intervals(p, w, cands[0] == "lstm"):
            tests[(g.marker, w.offset + a, w.offset + b)] = True
            hidden.positions[w.offset + a : w.offset + b, absent] = np.nan
    if not tests:
        return {}
    vmask = np.zeros(p.observed.shape, dtype=bool)
    for m, a, b in tests:
        vmask[a:b, m] = True
    pos = fill_lstm(hidden, mask=vmask).positions
    return {"lstm": {(m, a, b): pos[a:b, m] for m, a, b in tests}}


def _finish(
    out: Trial, trial: Trial, gaps: list[GapInfo], method: str, max_gap: int | None, t0: float
) -> tuple[Trial, dict]:
    # observed samples are never changed, whatever a method returned
    observed = ~trial.missing
    np.copyto(out.positions, trial.positions, where=observed[..., None])
    np.copyto(out.filled, trial.filled, where=observed)
    done = [g for g in gaps if g.method]
    left = [g for g in gaps if not g.method]
    n_new = int(out.filled.sum() - trial.filled.sum())
    out.add_log(
        "fill",
        method=method,
        max_gap=max_gap,
        gaps_filled=len(done),
        gaps_left=len(left),
        samples_filled=n_new,
    )
    report = {
        "method": method,
        "max_gap": max_gap,
        "n_gaps": len(gaps),
        "gaps_filled": len(done),
        "gaps_left": len(left),
        "samples_filled": n_new,
        "seconds": round(time.perf_counter() - t0, 3),
        "filled": [g.as_dict() for g in done],
        "left": [g.as_dict() for g in left],
    }
    return out, report
