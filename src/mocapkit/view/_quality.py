"""The quality of one trial at a glance: per-marker coverage and gaps (with the fill method
and stated uncertainty where known), per-link length statistics, suspected swaps and the
labeler's per-frame confidence."""

from __future__ import annotations

import re
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np

from mocapkit.gaps import missing_runs
from mocapkit.trial import Trial, split_subject
from mocapkit.units import MM_PER_UNIT
from mocapkit.view._links import TrialLinks

SWAP_CLIP = 25.0  # largest squared z-score one link adds per frame
SWAP_FLOOR_MM = 2.0  # link lengths vary at least this much (reconstruction noise)
SWAP_BAD = 9.0  # mean squared z-score per link above which a frame's pattern is wrong
SWAP_RATIO = 0.25  # ... and exchanging the two markers must bring it below this share
SWAP_MIN_RUN = 3  # frames a suspected swap must last


@dataclass
class GapEntry:
    """One run of frames where a marker is not observed.

    ``method`` is the fill method of its filled samples (None when none is filled);
    ``filled`` counts them; ``sigma_mm`` is the median stated uncertainty of the fill
    (None where the fill stated none)."""

    start: int
    length: int
    method: str | None = None
    filled: int = 0
    sigma_mm: float | None = None


@dataclass
class MarkerQuality:
    """Coverage (fraction 0-1 of the trial's frames where the marker is observed; filled
    samples do not count) and gaps of one labeled trajectory."""

    name: str
    column: int
    coverage: float
    gaps: list[GapEntry] = field(default_factory=list)


@dataclass
class LinkQuality:
    """Length of one template link over the frames where both ends have a position
    (observed or filled), in mm."""

    a: str
    b: str
    median_mm: float | None
    p99_dev_mm: float | None
    frames_out_of_range: int
    filled_frames_out_of_range: int
    frames_measured: int
    min_mm: float
    max_mm: float


@dataclass
class SuspectedSwap:
    """Frames ``frame : frame + frames`` where the link lengths of markers ``a`` and ``b``
    fit clearly better with the two exchanged."""

    frame: int
    frames: int
    markers: tuple[str, str]


@dataclass
class QualityReport:
    """What :func:`quality_report` measured.

    Attributes
    ----------
    markers : list of MarkerQuality
        Every labeled trajectory of the trial.
    links : list of LinkQuality
    swaps : list of SuspectedSwap
    status : (F, M) ndarray of uint8
        0 missing, 1 observed, 2 filled (for plots).
    lengths : (F, K) ndarray
        Each link's length per frame in mm, NaN where an end has no position.
    confidence : (F,) ndarray, optional
        The labeler's per-frame confidence, when it stated one.
    summary : dict
    """

    markers: list[MarkerQuality]
    links: list[LinkQuality]
    swaps: list[SuspectedSwap]
    status: np.ndarray
    lengths: np.ndarray
    labels: list[str]
    confidence: np.ndarray | None = None
    summary: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The report as JSON keys: ``markers``, ``links``, ``swaps``, ``confidence``,
        ``summary``."""
        markers = {}
        for m in self.markers:
            markers[m.name] = {
                "coverage": m.coverage,
                "gaps": [[g.start, g.length, g.method] for g in m.gaps],
                "filled_samples": sum(g.filled for g in m.gaps),
                "sigma_mm": [g.sigma_mm for g in m.gaps],
            }
        return {
            "markers": markers,
            "links": [asdict(k) for k in self.links],
            "swaps": [
                {"frame": s.frame, "frames": s.frames, "markers": list(s.markers)}
                for s in self.swaps
            ],
            "confidence": None if self.confidence is None else self.confidence.tolist(),
            "summary": self.summary,
        }


def marker_keys(trial: Trial) -> list[tuple[int, str]]:
    """(column, name) of every labeled trajectory; a repeated name gets ``#2``, ``#3``."""
    seen: dict[str, int] = {}
    out = []
    for c in np.flatnonzero(~trial.unlabeled).tolist():
        name = trial.labels[c]
        seen[name] = seen.get(name, 0) + 1
        out.append((c, name if seen[name] == 1 else f"{name}#{seen[name]}"))
    return out


def sample_status(trial: Trial) -> np.ndarray:
    """(F, M) uint8: 0 missing, 1 observed, 2 filled."""
    return np.where(trial.missing, 0, np.where(trial.filled, 2, 1)).astype(np.uint8)


def _default_method(trial: Trial) -> str:
    """The method of the latest fill step of the log (``"filled"`` when none is logged)."""
    for entry in reversed(trial.log):
        if entry.get("step") == "fill":
            return str(entry.get("params", {}).get("method") or "filled")
        if entry.get("step") == "fill_lstm":
            return "lstm"
    return "filled"


def _fill_lookup(fill_report: dict | None) -> dict[tuple[str, int], dict]:
    """Filled gaps of a ``mocapkit fill --report`` by (label, start row)."""
    out = {}
    for g in (fill_report or {}).get("filled", []):
        if isinstance(g, dict) and "label" in g and "start" in g:
            out[(str(g["label"]), int(g["start"]))] = g
    return out


def _sigma(entry: dict | None) -> float | None:
    sigma = None if entry is None else entry.get("sigma_mm")
    if sigma is None:
        return None
    values = np.asarray(sigma, dtype=np.float64).reshape(-1)
    values = values[np.isfinite(values)]
    return float(np.median(values)) if values.size else None


def marker_quality(
    trial: Trial, status: np.ndarray, fill_report: dict | None = None
) -> list[MarkerQuality]:
    """Coverage and gap list of every labeled trajectory.

    A gap is a run of frames where the marker is not observed (missing or filled); its
    method comes from ``fill_report`` (``mocapkit fill --report``) where it lists the gap,
    else from the log's latest fill step.
    """
    default = _default_method(trial)
    lookup = _fill_lookup(fill_report)
    n = max(trial.n_frames, 1)
    out = []
    for c, name in marker_keys(trial):
        s = status[:, c]
        gaps = []
        for start, length in zip(*missing_runs(s != 1), strict=True):
            filled = int((s[start : start + length] == 2).sum())
            entry = lookup.get((trial.labels[c], int(start)))
            method = None
            if filled:
                method = str(entry["method"]) if entry and entry.get("method") else default
            gaps.append(GapEntry(int(start), int(length), method, filled, _sigma(entry)))
        out.append(MarkerQuality(name, int(c), float((s == 1).sum() / n), gaps))
    return out


def pair_lengths(positions: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(F, K) distance of each pair of columns (``pairs`` (K, 2)) of ``positions``
    (F, M, 3), NaN where either is missing."""
    return np.linalg.norm(positions[:, pairs[:, 0]] - positions[:, pairs[:, 1]], axis=2)


def _mm(trial: Trial) -> float | None:
    return MM_PER_UNIT.get(trial.units.strip().lower())


def link_quality(
    trial: Trial, links: TrialLinks, status: np.ndarray
) -> tuple[list[LinkQuality], np.ndarray]:
    """Median length, p99 of the deviation from it, and frames out of range per link.

    Returns the list and the (F, K) lengths in mm."""
    k_mm = _mm(trial) or 1.0
    d = pair_lengths(trial.positions, links.pairs) * k_mm  # (F, K)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(d, axis=0) if len(d) else np.full(links.n_links, np.nan)
        dev = np.nanpercentile(np.abs(d - med), 99, axis=0) if len(d) else med
    lo, hi = links.lo * k_mm, links.hi * k_mm
    with np.errstate(invalid="ignore"):
        out = (d < lo) | (d > hi)
    filled = (status[:, links.pairs[:, 0]] == 2) | (status[:, links.pairs[:, 1]] == 2)
    labels = trial.labels
    stats = []
    for k, (a, b) in enumerate(links.pairs.tolist()):
        stats.append(
            LinkQuality(
                labels[a],
                labels[b],
                _finite(med[k]),
                _finite(dev[k]),
                int(out[:, k].sum()),
                int((out[:, k] & filled[:, k]).sum()),
                int(np.isfinite(d[:, k]).sum()),
                float(lo[k]),
                float(hi[k]),
            )
        )
    return stats, d


def _finite(x) -> float | None:
    return float(x) if np.isfinite(x) else None


_SIDE = re.compile(r"^(L|R|Left|Right|l|r|left|right)(?=[A-Z_.]|$)")


def _mirror(name: str) -> str | None:
    """The other side's name (``LKNE`` -> ``RKNE``), or None."""
    subject, marker = split_subject(name)
    m = _SIDE.match(marker)
    if not m:
        return None
    side = m.group(1)
    other = {
        "L": "R",
        "R": "L",
        "l": "r",
        "r": "l",
        "Left": "Right",
        "Right": "Left",
        "left": "right",
        "right": "left",
    }[side]
    return (f"{subject}:" if subject else "") + other + marker[len(side) :]


def _swap_pairs(trial: Trial, links: TrialLinks) -> list[tuple[int, int]]:
    """Linked pairs and left/right namesakes: the markers a labeler confuses."""
    pairs = {tuple(sorted(p)) for p in links.pairs.tolist()}
    linked = set(links.pairs.reshape(-1).tolist())
    index = {label: c for c, label in enumerate(trial.labels)}
    for c in linked:
        other = index.get(_mirror(trial.labels[c]) or "")
        if other is not None and other in linked:
            pairs.add(tuple(sorted((c, other))))
    return sorted(pairs)


def suspected_swaps(trial: Trial, links: TrialLinks, status: np.ndarray) -> list[SuspectedSwap]:
    """Runs of frames where two markers' link-length patterns exchange.

    Each link's length is compared, as a squared z-score clipped at ``SWAP_CLIP``, with its
    median over the observed frames (robust spread, at least ``SWAP_FLOOR_MM``). A frame is
    suspect for markers ``a`` and ``b`` when their links fit badly as labeled (mean
    squared z-score above ``SWAP_BAD``) and well with the two exchanged (below
    ``SWAP_RATIO`` of that); suspect frames joined by frames where the exchange fits no
    worse are one run, reported when it holds ``SWAP_MIN_RUN`` suspect frames or more."""
    if not links.n_links:
        return []
    x = np.where((status == 1)[..., None], trial.positions, np.nan)
    d = pair_lengths(x, links.pairs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mu = np.nanmedian(d, axis=0)
        mad = np.nanmedian(np.abs(d - mu), axis=0)
    floor = SWAP_FLOOR_MM / (_mm(trial) or 1.0)
    sd = np.where(np.isfinite(mad), np.maximum(1.4826 * mad, floor), np.inf)
    out = []
    for a, b in _swap_pairs(trial, links):
        now, alt, n = _swap_scores(x, links.pairs, mu, sd, a, b)
        with np.errstate(invalid="ignore"):
            bad = (n > 0) & (now > SWAP_BAD * n) & (alt < SWAP_RATIO * now)
            # frames where the exchange fits no worse (the two markers pass close by)
            # join the suspect frames on either side into one run
            either = bad | ((n > 0) & (alt <= now))
        for start, length in zip(*missing_runs(either), strict=True):
            hit = np.flatnonzero(bad[start : start + length])
            if hit.size >= SWAP_MIN_RUN:
                out.append(
                    SuspectedSwap(
                        int(start + hit[0]),
                        int(hit[-1] - hit[0] + 1),
                        (trial.labels[a], trial.labels[b]),
                    )
                )
    return sorted(out, key=lambda s: (s.frame, s.markers))


def _swap_scores(
    x: np.ndarray, pairs: np.ndarray, mu: np.ndarray, sd: np.ndarray, a: int, b: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(F,) summed squared z-scores of the links of ``a`` and ``b`` (but the one joining
    them) as labeled and exchanged, and the number of links measured."""
    now = np.zeros(len(x))
    alt = np.zeros(len(x))
    n = np.zeros(len(x), dtype=np.int64)
    for me, other in ((a, b), (b, a)):
        rows = np.flatnonzero((pairs == me).any(axis=1) & ~(pairs == other).any(axis=1))
        if rows.size == 0:
            continue
        far = np.where(pairs[rows, 0] == me, pairs[rows, 1], pairs[rows, 0])
        z_now = _z2(np.linalg.norm(x[:, far] - x[:, [me]], axis=2), mu[rows], sd[rows])
        z_alt = _z2(np.linalg.norm(x[:, far] - x[:, [other]], axis=2), mu[rows], sd[rows])
        both = np.isfinite(z_now) & np.isfinite(z_alt)
        now += np.where(both, z_now, 0.0).sum(axis=1)
        alt += np.where(both, z_alt, 0.0).sum(axis=1)
        n += both.sum(axis=1)
    return now, alt, n


def _z2(d: np.ndarray, mu: np.ndarray, sd: np.ndarray) -> np.ndarray:
    return np.minimum(((d - mu) / sd) ** 2, SWAP_CLIP)


def quality_report(
    trial: Trial,
    links: TrialLinks,
    *,
    fill_report: dict | None = None,
    confidence: np.ndarray | None = None,
) -> QualityReport:
    """Measure one trial.

    Parameters
    ----------
    trial : Trial
    links : TrialLinks
        From :func:`~mocapkit.view.trial_links` (a template, the file's, or learned).
    fill_report : dict, optional
        ``mocapkit fill --report`` output: the method (and ``sigma_mm``) of each gap.
    confidence : (F,) array_like, optional
        The labeler's per-frame confidence.
    """
    status = sample_status(trial)
    markers = marker_quality(trial, status, fill_report)
    link_stats, lengths = link_quality(trial, links, status)
    swaps = suspected_swaps(trial, links, status)
    conf = None if confidence is None else np.asarray(confidence, dtype=np.float64)
    report = QualityReport(markers, link_stats, swaps, status, lengths, list(trial.labels), conf)
    report.summary = _summary(trial, links, report)
    return report


def _summary(trial: Trial, links: TrialLinks, r: QualityReport) -> dict:
    gaps = [g for m in r.markers for g in m.gaps]
    methods: dict[str, int] = {}
    for g in gaps:
        if g.method:  # "average(spline 0.1, pca 0.9) + bones" counts as "average"
            family = g.method.split("(")[0].split("+")[0].strip() or g.method
            methods[family] = methods.get(family, 0) + 1
    cov = [m.coverage for m in r.markers]
    worst = min(r.markers, key=lambda m: m.coverage, default=None)
    return {
        "file": trial.source.get("path"),
        "frames": trial.n_frames,
        "rate": trial.rate,
        "units": trial.units,
        "lengths_in": "mm" if _mm(trial) else trial.units,
        "labeled_markers": len(r.markers),
        "unlabeled_trajectories": int(trial.unlabeled.sum()),
        "coverage_mean": float(np.mean(cov)) if cov else None,
        "coverage_min": worst.coverage if worst else None,
        "worst_marker": worst.name if worst else None,
        "gaps": len(gaps),
        "gaps_unfilled": sum(1 for g in gaps if g.filled == 0),
        "gaps_filled": sum(1 for g in gaps if g.filled > 0),
        "samples_filled": int((r.status == 2).sum()),
        "fill_methods": methods,
        "links": len(r.links),
        "links_from": links.origin,
        "links_out_of_range": sum(1 for k in r.links if k.frames_out_of_range),
        "swaps": len(r.swaps),
        "confidence_mean": None if r.confidence is None else float(np.nanmean(r.confidence)),
    }
