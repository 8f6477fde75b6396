"""Gap-filling benchmarks on complete data: the seed paper's, Kucherenko et al.'s and
random protocols, every method scored on the same masks.

Methods are looked up in :data:`METHODS`, the registry of ``Trial -> Trial`` functions
that :mod:`mocapkit.fill` owns (:data:`mocapkit.fill.METHODS`, extended with
:func:`register_method`; ``mocapkit.fill.lstm`` adds its networks); the names here are
that registry's.

The seed paper (Li et al. 2021, section IV.B) scores 12 markers "which constitute the bones
of the arm and the calf" of the CMU 41-marker set (its Fig. 10 and 19 show shoulder, elbow
and wrist of each arm and knee, shin and ankle of each leg): :data:`SEED_MARKERS`. It
removes one wrist and one ankle, or both wrists and both ankles, for 0.1 s, then for 100 to
300 frames. The wrist is the CMU ``WRA`` marker (thumb side, the one the skeleton's bone
ends at).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.evaluate.corruption import (
    centre_on,
    dropout_mask,
    gap_mask,
    hide,
    random_gap_mask,
    spaced_starts,
)
from mocapkit.evaluate.metrics import fill_errors
from mocapkit.fill import DEFAULT_METHODS, registered_methods

# the fill registry's names, kept here for this module's users
from mocapkit.fill import METHODS as METHODS
from mocapkit.fill import learned_methods as learned_methods
from mocapkit.fill import register_method as register_method
from mocapkit.trial import Trial

SEED_MARKERS = (
    "LSHO",
    "LELB",
    "LWRA",
    "RSHO",
    "RELB",
    "RWRA",
    "LKNE",
    "LSHN",
    "LANK",
    "RKNE",
    "RSHN",
    "RANK",
)
SEED_REMOVED = {2: ("LWRA", "RANK"), 4: ("LWRA", "RWRA", "LANK", "RANK")}
SEED_LONG_GAPS = (100, 150, 200, 250, 300)
PELVIS_SETS = (("LFWT", "RFWT", "LBWT", "RBWT"), ("LASI", "RASI", "LPSI", "RPSI"))
KUCHERENKO_K = (3, 5, 15, 30)
KUCHERENKO_LENGTHS = (100, 600)
KUCHERENKO_START = 120
KUCHERENKO_DROPOUT = (0.1, 0.2, 0.3)
PROTOCOLS = ("seed", "kucherenko", "random")


@dataclass
class Scenario:
    """One set of hidden samples: ``mask`` (F, M) over the evaluated trial."""

    name: str
    group: str  # "short", "long", "fixed", "dropout", "random"
    mask: np.ndarray
    gap_frames: int | None
    markers: list[str]
    fraction: float | None = None


def _find(trial: Trial, names: Sequence[str]) -> list[int] | None:
    try:
        return [trial.index(n) for n in names]
    except MocapkitError:
        return None


def seed_scenarios(
    trial: Trial,
    seed: int = 0,
    gap_frames: int | None = None,
    long_gaps: Sequence[int] = SEED_LONG_GAPS,
    repeats: int = 6,
    context: float = 1.0,
) -> list[Scenario]:
    """The seed paper's masks: 2 and 4 markers for 0.1 s (``gap_frames``), then the
    wrist and ankle for each of ``long_gaps`` frames; each at ``repeats`` random places,
    with at least ``context`` gap lengths of observed frames around each long gap."""
    short = gap_frames or max(int(round(0.1 * trial.rate)), 1)
    out = []
    for n, names in SEED_REMOVED.items():
        cols = _find(trial, names)
        if cols is None:
            raise MocapkitError(
                f"the seed protocol removes {', '.join(names)}: the trial lacks some of them",
                trial.source.get("path"),
            )
        rng = np.random.default_rng([seed, n, short])
        starts = spaced_starts(trial.n_frames, short, repeats, rng)
        out.append(
            Scenario(
                f"{n} markers, {short} frames",
                "short",
                gap_mask(trial.missing.shape, cols, starts, short),
                short,
                list(names),
            )
        )
    cols = _find(trial, SEED_REMOVED[2])
    for length in long_gaps:
        margin = int(round(context * length))
        if length + 2 * margin + margin // 2 > trial.n_frames:  # no room for the context
            continue
        rng = np.random.default_rng([seed, 2, length])
        starts = spaced_starts(trial.n_frames, length, repeats, rng, margin)
        out.append(
            Scenario(
                f"2 markers, {length} frames",
                "long",
                gap_mask(trial.missing.shape, cols, starts, length),
                length,
                list(SEED_REMOVED[2]),
            )
        )
    return out


def pelvis_markers(trial: Trial) -> list[str]:
    """The 4 pelvis markers of a CMU (``*FWT``/``*BWT``) or Plug-in-Gait (``*ASI``/
    ``*PSI``) marker set."""
    for names in PELVIS_SETS:
        if _find(trial, names) is not None:
            return list(names)
    raise MocapkitError(
        "no pelvis markers (LFWT RFWT LBWT RBWT or LASI RASI LPSI RPSI) to centre on",
        trial.source.get("path"),
    )


def kucherenko_scenarios(
    trial: Trial,
    seed: int = 0,
    lengths: Sequence[int] = KUCHERENKO_LENGTHS,
    ks: Sequence[int] = KUCHERENKO_K,
    dropout: Sequence[float] = KUCHERENKO_DROPOUT,
) -> list[Scenario]:
    """Kucherenko et al. 2018: ``k`` random non-pelvis markers missing together for a
    gap starting at frame 120, and independent dropout of marker-frames."""
    pelvis = set(_find(trial, pelvis_markers(trial)))
    pool = np.array([c for c in range(trial.n_markers) if c not in pelvis])
    out = []
    for length in lengths:
        if KUCHERENKO_START + length + 1 > trial.n_frames:
            continue
        for k in ks:
            if k > pool.size:
                continue
            rng = np.random.default_rng([seed, k, length])
            cols = np.sort(rng.choice(pool, size=k, replace=False))
            out.append(
                Scenario(
                    f"{k} markers, {length} frames",
                    "fixed",
                    gap_mask(trial.missing.shape, cols, [KUCHERENKO_START], length),
                    length,
                    [trial.labels[c] for c in cols],
                )
            )
    for frac in dropout:
        rng = np.random.default_rng([seed, int(round(frac * 1000))])
        out.append(
            Scenario(
                f"dropout {frac:.0%}",
                "dropout",
                dropout_mask(trial.missing.shape, frac, rng, pool),
                None,
                [trial.labels[c] for c in pool],
                frac,
            )
        )
    return out


def random_scenarios(
    trial: Trial, seed: int = 0, gap_frames: Sequence[int] = (12, 60, 120), fraction: float = 0.1
) -> list[Scenario]:
    """Gaps of each length at random places in every marker (``fraction`` hidden)."""
    out = []
    for length in gap_frames:
        rng = np.random.default_rng([seed, length])
        out.append(
            Scenario(
                f"random {length}-frame gaps",
                "random",
                random_gap_mask(trial.missing.shape, length, fraction, rng),
                length,
                list(trial.labels),
                fraction,
            )
        )
    return out


def score_methods(
    truth: Trial,
    scenarios: Sequence[Scenario],
    methods: Sequence[str],
    progress: Callable[[int], None] | None = None,
    extra: Callable[[Trial, Trial, np.ndarray], dict] | None = None,
) -> list[dict]:
    """Run every method on every scenario (the same masks) and score it.

    ``extra(truth, filled, mask)``, when given, adds its own measures to each result.

    Returns
    -------
    list of dict
        One per scenario: its description and ``results[method]``, the
        :func:`~mocapkit.evaluate.metrics.fill_errors` plus ``seconds``.
    """
    registry = registered_methods()
    unknown = [m for m in methods if m not in registry]
    if unknown:
        raise MocapkitError(f"unknown method {unknown[0]!r}; known: {', '.join(registry)}")
    out = []
    for sc in scenarios:
        mask = sc.mask & ~truth.missing  # score only samples the truth has
        trial = hide(truth, mask, note=sc.name)
        results = {}
        for name in methods:
            t0 = time.perf_counter()
            filled = registry[name](trial)
            seconds = time.perf_counter() - t0
            if (
                filled.positions[~mask & ~truth.missing] != truth.positions[~mask & ~truth.missing]
            ).any():
                raise MocapkitError(f"method {name!r} changed observed samples")
            results[name] = fill_errors(truth, filled, mask) | {"seconds": round(seconds, 3)}
            if extra is not None:
                results[name] |= extra(truth, filled, mask)
            if progress is not None:
                progress(1)
        out.append(
            {
                "name": sc.name,
                "group": sc.group,
                "gap_frames": sc.gap_frames,
                "gap_seconds": None if sc.gap_frames is None else sc.gap_frames / truth.rate,
                "fraction": sc.fraction,
                "markers": sc.markers,
                "hidden_samples": int(mask.sum()),
                "results": results,
            }
        )
    return out


def build_scenarios(
    truth: Trial, protocol: str, seed: int = 0, gap_frames: int | None = None, repeats: int = 6
) -> list[Scenario]:
    """The scenarios of one protocol (``gap_frames`` overrides its gap lengths)."""
    if protocol == "seed":
        return seed_scenarios(truth, seed, gap_frames, repeats=repeats)
    if protocol == "kucherenko":
        lengths = KUCHERENKO_LENGTHS if gap_frames is None else (gap_frames,)
        return kucherenko_scenarios(truth, seed, lengths)
    if protocol == "random":
        lengths = (12, 60, 120) if gap_frames is None else (gap_frames,)
        return random_scenarios(truth, seed, lengths)
    raise MocapkitError(f"unknown protocol {protocol!r}; use one of {', '.join(PROTOCOLS)}")


def prepare_truth(truth: Trial, protocol: str, markers: Sequence[str] | None = None) -> Trial:
    """The trial the methods see: restricted to ``markers``, pelvis-centred for
    ``kucherenko``."""
    if markers:
        try:
            truth = truth.select(markers)
        except MocapkitError as exc:  # name the file the markers were looked for in
            raise MocapkitError(exc.reason, exc.path or truth.source.get("path")) from None
    if protocol == "kucherenko":
        truth = centre_on(truth, pelvis_markers(truth))
    return truth


def run_protocol(
    truth: Trial,
    protocol: str = "seed",
    methods: Sequence[str] | None = None,
    markers: Sequence[str] | None = None,
    gap_frames: int | None = None,
    seed: int = 0,
    repeats: int = 6,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Benchmark fill methods on complete data.

    Parameters
    ----------
    truth : Trial
        Complete (or nearly: samples it lacks are never scored).
    protocol : {"seed", "kucherenko", "random"}
    methods : sequence of str, optional
        Names in :data:`METHODS`; default :data:`DEFAULT_METHODS`.
    markers : sequence of str, optional
        Restrict the trial the methods see to these markers (the seed paper's own LSTM
        saw only :data:`SEED_MARKERS`).
    gap_frames : int, optional
        Gap length replacing the protocol's (its short gap for ``seed``).
    seed : int
        Fixes every random choice: the same arguments give the same masks.
    repeats : int
        Gap placements per ``seed`` scenario.

    Returns
    -------
    dict
        JSON-ready: the trial, the protocol and its ``scenarios`` with per-method results.
    """
    methods = list(DEFAULT_METHODS if methods is None else methods)
    truth = prepare_truth(truth, protocol, markers)
    scenarios = build_scenarios(truth, protocol, seed, gap_frames, repeats)
    return {
        "truth": str(truth.source.get("path", "")),
        "protocol": protocol,
        "seed": seed,
        "rate": truth.rate,
        "units": truth.units,
        "n_frames": truth.n_frames,
        "markers": list(truth.labels),
        "methods": methods,
        "scenarios": score_methods(truth, scenarios, methods, progress),
    }
