"""Stated uncertainty of filled samples: a 1-sigma isotropic standard deviation per sample.

Calibrated on the trial itself, the way ``auto`` chooses its method: for every group of
filled gaps (the markers whose gap starts and ends on the same rows), up to three stretches
of the same length (or half, a quarter) where those markers are observed are hidden
elsewhere in the trial, together with every marker that is missing during the real gap
(the stretch copies the gap's visibility); one more fill of the trial by the same method
(two at most, :data:`ROUNDS`) reconstructs them all. Their 3D errors ``e`` against the
observed positions give, per marker, the scale ``k`` of

    sigma(d) = c * k * d ** p,   d = frames to the nearest observed edge of the gap,

``p`` fitted over all the trial's stretches (errors grow away from the gap's edges),
``k`` of a gap shrunk towards the trial's pooled value for the same method (one stretch is
a noisy judge) and scaled by the body's activity during the gap, and ``c`` the inflation of
the method's family: real fill errors have heavier tails than a Gaussian of the same RMS,
so ``c`` is the factor that puts 95 % of the stretches' errors (each stretch judged without
itself) inside the 95 % radius (:data:`RADIUS_95` sigma), averaged in log with
:data:`INFLATION`, the value found on captures that neither the benchmarks nor the tests
score (:func:`inflations`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mocapkit.fill._analysis import GapInfo
from mocapkit.trial import Trial

RADIUS_95 = 2.795  # sqrt of the chi-square(3) 95 % quantile: 95 % of 3D errors within it
INFLATION = 1.25  # c of the calibration captures (benchmarks/bench_fill_uncertainty)
INFLATION_PRIOR = 8.0  # with fewer stretches than this the trial's own c counts less
TRIAL_WEIGHT = 0.5  # at most this share of log c comes from the trial's own stretches
INFLATION_RANGE = (0.5, 4.0)
EXPONENT = 0.75  # p when the trial has too few stretches to fit it
EXPONENT_RANGE = (0.0, 1.5)
PRIOR_WEIGHT = 1.0  # the pooled scale counts as this many stretches of the gap's own
STRETCHES_PER_GAP = 3
BETA = 1.0  # scale ~ (activity + offset)^beta when the trial has too few stretches to fit
BETA_RANGE = (0.25, 1.5)
ACTIVITY_OFFSET = 0.1  # of the trial's median body speed: a still body is not error-free
MIN_FIT = 6
TRIM = 0.1  # the pooled scale leaves out the worst tenth of the trial's stretches
ROUNDS = 2  # refills at most
TOLERATED = 2  # markers a stretch may find hidden, or hide, beyond its gap's own
SEARCH_GAPS = 12  # look for stretches within this many gap lengths of the gap first


@dataclass
class Stretch:
    """Rows ``a .. b - 1`` hidden for ``markers`` (scored) and ``absent`` (hidden only)."""

    group: int
    markers: list[int]
    absent: np.ndarray
    a: int
    b: int
    round: int = 0
    errors: dict[int, np.ndarray] = field(default_factory=dict)  # marker -> (b - a,)
    bends: dict[int, float] = field(default_factory=dict)  # marker -> :func:`activity`


def edge_distance(length: int) -> np.ndarray:
    """(L,) frames from each row of a gap of ``length`` to its nearest observed edge (1
    next to an edge)."""
    i = np.arange(length)
    return np.minimum(i + 1, length - i).astype(np.float64)


def gap_groups(gaps: list[GapInfo]) -> list[list[GapInfo]]:
    """Filled gaps by (start, stop): markers hidden together are validated together."""
    groups: dict[tuple[int, int], list[GapInfo]] = {}
    for g in gaps:
        groups.setdefault((g.start, g.stop), []).append(g)
    return list(groups.values())


def _free_starts(free: np.ndarray, length: int, margin: int) -> np.ndarray:
    """Starts ``a`` with ``free[a - margin : a + length + margin]`` all true."""
    span = length + 2 * margin
    if span > free.size:
        return np.empty(0, dtype=np.int64)
    csum = np.concatenate([[0], np.cumsum(free, dtype=np.int64)])
    return np.flatnonzero(csum[span:] - csum[:-span] == span) + margin


def _candidates(starts: np.ndarray, s: int, e: int, length: int) -> list[int]:
    """Starts nearest to the gap ``s .. e`` first: the nearest before and after it, then
    the others by distance."""
    if starts.size == 0:
        return []
    before, after = starts[starts + length <= s], starts[starts >= e]
    first = ([int(before[-1])] if before.size else []) + ([int(after[0])] if after.size else [])
    dist = np.minimum(np.abs(starts - s), np.abs(starts - e))
    rest = starts[np.argsort(dist, kind="stable")][: 4 * STRETCHES_PER_GAP + 8]
    return first + [int(a) for a in rest if int(a) not in first]


class _Rounds:
    """Stretches hidden together in one refill must not hide, around one another, markers
    that the other's real gap had observed: each refill (round) keeps the rows and
    markers hidden so far, a stretch goes to the first round it does not disturb."""

    def __init__(self, shape: tuple[int, int], n: int = ROUNDS):
        self.hidden = [np.zeros(shape, dtype=bool) for _ in range(n)]

    def place(self, lo: int, hi: int, absent: np.ndarray) -> int | None:
        for r, h in enumerate(self.hidden):
            others = h[lo:hi].any(axis=0)
            if others.any() and (
                (others & ~absent).sum() > TOLERATED or (absent & ~others).sum() > TOLERATED
            ):
                continue
            return r
        return None


def choose_stretches(
    observed: np.ndarray, groups: list[list[GapInfo]], n: int = STRETCHES_PER_GAP
) -> list[Stretch]:
    """Observed stretches to hide, as long as each group's gap or shorter (half, a
    quarter), nearest to it, not overlapping one another for the same marker, spread over
    at most :data:`ROUNDS` refills (:class:`_Rounds`).

    Parameters
    ----------
    observed : (F, M) ndarray of bool
        Samples observed in the trial (before filling).
    groups : list of list of GapInfo
        :func:`gap_groups`.
    """
    n_frames = observed.shape[0]
    taken = np.zeros_like(observed)
    rounds = _Rounds(observed.shape)
    out = []
    for k, group in enumerate(groups):
        g0 = group[0]
        s, e, length = g0.start, g0.stop, g0.length
        cols = [g.marker for g in group]
        absent = ~observed[max(s - 1, 0) : min(e + 1, n_frames)].all(axis=0)
        absent[cols] = True
        free = (observed[:, cols] & ~taken[:, cols]).all(axis=1)
        for want in (length, length // 2, length // 4):
            if want < 1 or (want < length and want < 3):
                break
            margin = max(want // 4, 3)
            reach = SEARCH_GAPS * length + 200
            lo, hi = max(s - reach, 0), min(e + reach, n_frames)
            starts = _free_starts(free[lo:hi], want, margin) + lo
            if starts.size == 0:
                starts = _free_starts(free, want, margin)
            picked = 0
            for a in _candidates(starts, s, e, want):
                if picked == n:
                    break
                a0, b0 = max(a - margin, 0), a + want + margin
                if taken[a0:b0, cols].any():
                    continue
                r = rounds.place(a0, b0, absent)
                if r is None:
                    continue
                rounds.hidden[r][a0:b0] |= absent
                taken[a0:b0, cols] = True
                out.append(Stretch(k, cols, absent.copy(), a, a + want, r))
                picked += 1
            if picked:
                break
    return out


def hidden_copy(base: Trial, stretches: list[Stretch]) -> tuple[Trial, np.ndarray]:
    """``base`` with every stretch hidden; and the (F, M) mask of the scored samples."""
    t = base.copy()
    t.fill_sigma = None
    mask = np.zeros(base.positions.shape[:2], dtype=bool)
    for st in stretches:
        t.positions[st.a : st.b, st.absent] = np.nan
        mask[st.a : st.b, st.markers] = True
    return t, mask


def body_speed(x: np.ndarray) -> np.ndarray:
    """(F,) mean frame-to-frame displacement of the markers with a position in both
    frames (the first frame repeats the second): how fast the body moves."""
    step = np.linalg.norm(np.diff(x, axis=0), axis=2)
    ok = np.isfinite(step)
    n = ok.sum(axis=1)
    v = np.where(n > 0, np.where(ok, step, 0.0).sum(axis=1) / np.maximum(n, 1), np.nan)
    v = np.concatenate([v[:1], v]) if v.size else np.zeros(x.shape[0])
    return np.where(np.isfinite(v), v, np.nanmedian(v) if np.isfinite(v).any() else 0.0)


def activity(speed: np.ndarray, a: int, b: int) -> float:
    """Mean :func:`body_speed` over rows ``a - 1 .. b``: a gap while the body moves fast
    is harder than a calm one of the same length (stretches found in the calm part of a
    capture would otherwise under-state a gap in its fast part)."""
    return float(np.mean(speed[max(a - 1, 0) : b + 1]))


def score_stretches(
    truth: np.ndarray, filled: np.ndarray, stretches: list[Stretch], speed: np.ndarray
) -> None:
    """3D errors of each stretch's markers (NaN where the fill left it empty) and the
    :func:`activity` during it."""
    for st in stretches:
        for m in st.markers:
            diff = filled[st.a : st.b, m] - truth[st.a : st.b, m]
            st.errors[m] = np.linalg.norm(diff, axis=1)
            st.bends[m] = activity(speed, st.a, st.b)


def fit_exponent(stretches: list[Stretch]) -> float:
    """``p`` of ``e ~ k d^p``: least squares of ``log e`` on ``log d`` within each
    stretch-marker (its own ``k``), pooled; :data:`EXPONENT` with too little to fit."""
    sxx = sxy = 0.0
    n = 0
    for st in stretches:
        x = np.log(edge_distance(st.b - st.a))
        if x.size < 4:
            continue
        for e in st.errors.values():
            ok = np.isfinite(e) & (e > 0)
            if ok.sum() < 4:
                continue
            xs, ys = x[ok] - x[ok].mean(), np.log(e[ok])
            ys = ys - ys.mean()
            sxx += float(xs @ xs)
            sxy += float(xs @ ys)
            n += 1
    if n < 3 or sxx <= 0:
        return EXPONENT
    return float(np.clip(sxy / sxx, *EXPONENT_RANGE))


def _scale2(e: np.ndarray, p: float) -> float | None:
    """``k^2`` fitting ``E[e^2] = 3 k^2 d^{2p}`` over one stretch, None if unfilled."""
    d = edge_distance(e.size) ** (2 * p)
    ok = np.isfinite(e)
    if not ok.any():
        return None
    return float(np.sum(e[ok] ** 2) / (3.0 * np.sum(d[ok])))


def _family(method: str | None) -> str:
    return (method or "").split("(")[0].strip()


@dataclass
class SigmaModel:
    """What the trial's stretches taught: the exponent ``p``, the bend exponent ``beta``
    and offset of the activity, the per-(group, marker) scales and the pooled scale of each
    method family, all scales divided by ``(bend + offset)^(2 beta)``; and the inflation
    ``c`` of each family that puts 95 % of the stretches' own errors inside the 95 %
    radius when each stretch is judged without itself (:func:`inflations`)."""

    exponent: float
    beta: float
    offset: float
    local: dict[tuple[int, int], list[float]]
    pooled: dict[str, float]
    overall: float | None
    inflation: dict[str, float] = field(default_factory=dict)
    inflation_all: float = INFLATION

    def combine(self, own: list[float], prior: float | None) -> float:
        """``k^2`` from a gap's own stretches and the pooled scale (NaN with neither)."""
        if prior is None and not own:
            return float("nan")
        if prior is None:
            return float(np.mean(own))
        if not own:
            return prior
        return (sum(own) + PRIOR_WEIGHT * prior) / (len(own) + PRIOR_WEIGHT)

    def bend(self, bend: float) -> float:
        b = bend if np.isfinite(bend) else 0.0
        return (b + self.offset) ** (2 * self.beta)

    def scale2(self, k: int, g: GapInfo, bend_gap: float) -> tuple[float, str]:
        """``k^2`` of gap ``g`` of group ``k`` (the body's :func:`activity` during it
        ``bend_gap``) and where it comes from."""
        own = self.local.get((k, g.marker), [])
        prior = self.pooled.get(_family(g.method), self.overall)
        k2 = self.combine(own, prior)
        if not np.isfinite(k2):
            return k2, "none"
        return k2 * self.bend(bend_gap), "validation" if own else "pooled"

    def factor(self, method: str | None) -> float:
        """The inflation ``c`` of the method's family."""
        return self.inflation.get(_family(method), self.inflation_all)


def fit_beta(pairs: list[tuple[float, float]], offset: float) -> float:
    """``beta`` of ``k ~ (activity + offset)^beta``: least squares of ``log k^2`` on
    ``log(activity + offset)`` over the trial's stretch-markers; :data:`BETA` with few."""
    if len(pairs) < MIN_FIT:
        return BETA
    k2, b = np.array(pairs).T
    ok = np.isfinite(k2) & (k2 > 0) & np.isfinite(b)
    if ok.sum() < MIN_FIT:
        return BETA
    x, y = np.log(b[ok] + offset), np.log(k2[ok])
    x = x - x.mean()
    if float(x @ x) <= 1e-12:
        return BETA
    return float(np.clip(0.5 * (x @ (y - y.mean())) / (x @ x), *BETA_RANGE))


@dataclass
class _Scored:
    """One stretch-marker: its gap group, marker, method family, ``k^2`` normalised by
    the activity, the activity, and the 3D errors along the stretch."""

    group: int
    marker: int
    family: str
    k2n: float
    bend: float
    errors: np.ndarray


def fit_model(groups: list[list[GapInfo]], stretches: list[Stretch], offset: float) -> SigmaModel:
    """Exponents, local and pooled scales, and inflations from scored stretches."""
    p = fit_exponent(stretches)
    raw = []  # (group, marker, family, k^2, bend, errors)
    for st in stretches:
        for m, e in st.errors.items():
            k2 = _scale2(e, p)
            if k2 is None:
                continue
            method = next(g.method for g in groups[st.group] if g.marker == m)
            b = st.bends.get(m, float("nan"))
            raw.append((st.group, m, _family(method), k2, b if np.isfinite(b) else 0.0, e))
    beta = fit_beta([(r[3], r[4]) for r in raw], offset)
    scored = [
        _Scored(k, m, name, k2 / (b + offset) ** (2 * beta), b, e) for k, m, name, k2, b, e in raw
    ]
    local: dict[tuple[int, int], list[float]] = {}
    fam: dict[str, list[float]] = {}
    for s in scored:
        local.setdefault((s.group, s.marker), []).append(s.k2n)
        fam.setdefault(s.family, []).append(s.k2n)
    pooled = {name: _trimmed_mean(v) for name, v in fam.items()}
    every = [k2 for v in fam.values() for k2 in v]
    model = SigmaModel(p, beta, offset, local, pooled, _trimmed_mean(every) if every else None)
    model.inflation, model.inflation_all = inflations(model, scored)
    return model


def inflations(model: SigmaModel, scored: list[_Scored]) -> tuple[dict[str, float], float]:
    """The inflation ``c`` per method family and over all: each stretch is judged as a gap
    would be, by its group's other stretches and the pooled scale (not by itself); ``c``
    is the 95 % quantile of its errors over the stated sigma, in units of the 95 % radius
    (the errors of real fills have heavier tails than a Gaussian of the same RMS),
    and averaged in log with :data:`INFLATION` (the calibration captures' value), the
    trial's own share :data:`TRIAL_WEIGHT` ``* n / (n +`` :data:`INFLATION_PRIOR` ``)``
    for ``n`` stretches: a stretch is judged by one own stretch fewer than a gap, and the
    margin it needs and the markers hidden around it make it a little harder than the
    gaps (alone, the trial's ``c`` states 98-99 % for the splines)."""
    ratios: dict[str, list[np.ndarray]] = {}
    for s in scored:
        own = list(model.local.get((s.group, s.marker), []))
        own.remove(s.k2n)
        k2 = model.combine(own, model.pooled.get(s.family, model.overall))
        if not (np.isfinite(k2) and k2 > 0):
            continue
        sig = np.sqrt(k2 * model.bend(s.bend)) * edge_distance(s.errors.size) ** model.exponent
        r = s.errors / sig
        ratios.setdefault(s.family, []).append(r[np.isfinite(r)])

    def shrunk(parts: list[np.ndarray]) -> float:
        r = np.concatenate(parts) if parts else np.empty(0)
        if r.size == 0:
            return INFLATION
        c = max(float(np.quantile(r, 0.95)) / RADIUS_95, 1e-6)
        w = TRIAL_WEIGHT * len(parts) / (len(parts) + INFLATION_PRIOR)
        return float(
            np.clip(np.exp(w * np.log(c) + (1 - w) * np.log(INFLATION)), *INFLATION_RANGE)
        )

    per = {name: shrunk(parts) for name, parts in ratios.items()}
    return per, shrunk([r for parts in ratios.values() for r in parts])


def _trimmed_mean(values: list[float], cut: float = TRIM) -> float:
    """Mean without the top ``cut`` share: one stretch that failed (a marker swapped, a
    channel that is no position) must not set every gap's scale."""
    v = np.sort(np.asarray(values, dtype=np.float64))
    keep = max(int(np.ceil(v.size * (1.0 - cut))), 1)
    return float(v[:keep].mean())


def _prior_scale2(trial: Trial, g: GapInfo) -> float:
    """Without any validation: the marker's frame-to-frame speed spread squared (a
    straight line from the edge drifts by about that per frame)."""
    x = trial.positions[:, g.marker]
    v = np.diff(x, axis=0)
    v = v[np.isfinite(v).all(axis=1)]
    if len(v) < 2:
        return float("nan")
    return float(np.mean(np.sum((v - v.mean(axis=0)) ** 2, axis=1)) / 3.0)


def state_sigma(
    trial: Trial, out: Trial, gaps: list[GapInfo], refill: Callable[[Trial], Trial]
) -> np.ndarray:
    """(F, M) 1-sigma of every filled sample of ``gaps`` (trial units), NaN elsewhere.

    Parameters
    ----------
    trial : Trial
        Before filling (its observed samples are the truth of the stretches).
    out : Trial
        Filled by the method; the stretches are hidden in it and filled again by
        ``refill`` (the same method and options).
    gaps : list of GapInfo
        The gaps filled; ``g.sigma_source`` is set on each.
    """
    sigma = np.full(trial.positions.shape[:2], np.nan)
    if not gaps:
        return sigma
    groups = gap_groups(gaps)
    stretches = choose_stretches(~trial.missing, groups)
    speed = body_speed(out.positions)
    for r in sorted({st.round for st in stretches}):
        batch = [st for st in stretches if st.round == r]
        hidden, _ = hidden_copy(out, batch)
        score_stretches(trial.positions, refill(hidden).positions, batch, speed)
    mm = max(_mm(trial.units), 1e-12)
    model = fit_model(groups, stretches, ACTIVITY_OFFSET * float(np.median(speed)))
    floor = 1e-3 / mm  # a micrometre: no fill is exact
    for k, group in enumerate(groups):
        for g in group:
            k2, source = model.scale2(k, g, activity(speed, g.start, g.stop))
            if not np.isfinite(k2):
                k2, source = _prior_scale2(trial, g), "prior"
            if not np.isfinite(k2):  # a marker seen in too few frames to move
                k2 = model.overall if model.overall is not None else (1.0 / _mm(trial.units))
            g.sigma_source = source
            c = model.factor(g.method)
            s = c * np.sqrt(max(k2, 0.0)) * edge_distance(g.length) ** model.exponent
            sigma[g.start : g.stop, g.marker] = np.maximum(s, floor)
    return sigma


def _mm(units: str) -> float:
    from mocapkit.units import MM_PER_UNIT

    return MM_PER_UNIT.get(str(units).strip().lower(), 1.0)
