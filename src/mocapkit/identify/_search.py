"""Public single-frame identification: argument checks, dispatch to the C++ core or the
Python reference, and the result objects."""

from __future__ import annotations

import copy
import dataclasses
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mocapkit._backend import core
from mocapkit.errors import MocapkitError
from mocapkit.identify._compile import (
    AMBIGUITY_MARGIN,
    MIN_SUPPORT,
    CompiledTemplate,
    compile_template,
)
from mocapkit.identify._reference import (
    AMBIGUOUS,
    ANCHORED,
    BUDGET,
    MIRRORED,
    PARTIAL,
    RELAXED,
    RawFrame,
    RawInstance,
    identify_frame_reference,
)
from mocapkit.template.model import Template
from mocapkit.trial import PointCloudSequence

FLAG_NAMES = {
    PARTIAL: "partial",
    MIRRORED: "mirrored_rejected",
    ANCHORED: "anchored",
    AMBIGUOUS: "ambiguous",
    BUDGET: "budget_exhausted",
    RELAXED: "relaxed",
}
DEFAULT_BUDGET = 200_000
DEFAULT_RELAX = 2.0


def _scaled(template: Template, factor: float) -> Template:
    """A copy with every tolerance (template and per-link) times ``factor``."""
    out = copy.deepcopy(template)
    out.tolerance *= factor
    for l in out.links:
        if l.tolerance is not None:
            l.tolerance *= factor
    return out


def _flag_set(bits: int) -> set[str]:
    return {name for bit, name in FLAG_NAMES.items() if bits & bit}


@dataclass
class InstanceMatch:
    """One identified template instance.

    Attributes
    ----------
    template : int
        Index into the templates passed to :func:`identify`.
    instance : int
        0, 1, ... among the instances of that template in this frame (best first).
    indices : (M,) ndarray of int64
        Point index per template marker, -1 where the marker was not found.
    residual : float
        RMS of ``distance - expected length`` over the links between found markers.
    n_found : int
    flags : set of str
        ``"partial"``, ``"mirrored_rejected"`` (a mirror image was seen and rejected),
        ``"anchored"``, ``"budget_exhausted"``, ``"relaxed"`` (found by the tolerant
        second pass), ``"ambiguous"`` (some markers left unlabeled because an alternative
        assignment fits as well).
    """

    template: int
    instance: int
    indices: np.ndarray
    residual: float
    n_found: int
    flags: set[str] = field(default_factory=set)


@dataclass
class Identification:
    """The result for one frame.

    Attributes
    ----------
    instances : list of InstanceMatch
        Sorted by template, then instance.
    unassigned : (K,) ndarray of int64
        Finite points that received no label.
    flags : set of str
        ``"budget_exhausted"``, ``"mirrored_rejected"``.
    nodes : int
        Search nodes used.
    """

    instances: list[InstanceMatch]
    unassigned: np.ndarray
    flags: set[str]
    nodes: int

    def of(self, template: int) -> list[InstanceMatch]:
        """The instances of one template."""
        return [m for m in self.instances if m.template == template]


@dataclass
class SequenceIdentification:
    """Frame-by-frame results of :meth:`Matcher.identify_sequence`.

    ``seconds`` is the wall time spent on each frame (measured inside the core when it
    runs), ``cpu_seconds`` the CPU time of the thread (one core, whatever else the machine
    runs).
    """

    frames: list[Identification]
    seconds: np.ndarray
    cpu_seconds: np.ndarray


def _build(raw: RawFrame, finite: np.ndarray) -> Identification:
    instances = [
        InstanceMatch(
            r.template,
            r.instance,
            np.asarray(r.indices, np.int64),
            float(r.residual),
            int(r.n_found),
            _flag_set(int(r.flags)),
        )
        for r in raw.instances
    ]
    instances.sort(key=lambda m: (m.template, m.instance))
    labeled = np.zeros(finite.size, dtype=bool)
    for m in instances:
        labeled[m.indices[m.indices >= 0]] = True
    unassigned = np.flatnonzero(finite & ~labeled).astype(np.int64)
    return Identification(instances, unassigned, _flag_set(raw.flags), int(raw.nodes))


def _raw_from_flat(flat, sizes: list[int]) -> list[RawInstance]:
    tmpl, inst, indices, residual, n_found, flags = flat
    out, start = [], 0
    for k in range(tmpl.size):
        m = sizes[int(tmpl[k])]
        out.append(
            RawInstance(
                int(tmpl[k]),
                int(inst[k]),
                indices[start : start + m],
                float(residual[k]),
                int(n_found[k]),
                int(flags[k]),
            )
        )
        start += m
    return out


class Matcher:
    """Templates compiled once for the identification of many frames.

    Parameters
    ----------
    templates : list of Template
    instances : int or list of int
        Most instances of each template per frame.
    max_missing : int or list of int, optional
        Markers an instance may lack; default 1 for up to 5 markers, about 20% above.
    min_support : int
        Consistent links to other found markers that each found marker needs; a marker
        with fewer links in the template is never labeled.
    relax : float or None
        A second pass with every tolerance times ``relax`` (and one more marker allowed
        missing, keeping at least 3) looks for the instances the first pass did not find,
        among the points it left; ``None`` or 1 disables it.
    ambiguity : float or None
        Markers that an alternative explains as well (a swap with another found marker,
        a move onto a free point or onto a marker not found, and on non-rigid templates
        two pairs swapped or two or three points relabeled together; every changed link
        in range, weighted squared residual of the changed links up by at most
        ``ambiguity`` per link; 1 is the whole accepted half-width) are left unlabeled
        (-1) and the instance is flagged ``"ambiguous"``: a wrong label is worse than a
        missing one. ``None`` disables the check.
    """

    def __init__(
        self,
        templates: Sequence[Template],
        instances: int | Sequence[int] = 1,
        max_missing: int | Sequence[int | None] | None = None,
        min_support: int = MIN_SUPPORT,
        relax: float | None = DEFAULT_RELAX,
        ambiguity: float | None = AMBIGUITY_MARGIN,
    ):
        self.templates = list(templates)
        if not self.templates:
            raise MocapkitError("identify needs at least one template")
        for t in self.templates:
            if not isinstance(t, Template):
                raise MocapkitError(f"templates must be Template objects, got {type(t).__name__}")
        n = len(self.templates)
        self.quotas = _per_template(instances, n, "instances")
        if any(q < 0 for q in self.quotas):
            raise MocapkitError("instances must be >= 0")
        missing = _per_template(max_missing, n, "max_missing")
        self.compiled: list[CompiledTemplate] = [
            compile_template(t, k, min_support)
            for t, k in zip(self.templates, missing, strict=True)
        ]
        if relax is not None and float(relax) != 1.0:
            if not float(relax) > 1.0:
                raise MocapkitError(f"relax must be > 1 (a wider tolerance), got {relax}")
            self.compiled += [
                compile_template(
                    _scaled(t, float(relax)),
                    min(ct.max_missing + 1, max(ct.n_markers - 3, ct.max_missing)),
                    min_support,
                )
                for t, ct in zip(self.templates, self.compiled, strict=True)
            ]
        if ambiguity is not None and not float(ambiguity) >= 0.0:
            raise MocapkitError(f"ambiguity must be >= 0 or None, got {ambiguity}")
        margin = -1.0 if ambiguity is None else float(ambiguity)
        self.compiled = [dataclasses.replace(ct, ambiguity=margin) for ct in self.compiled]
        self.relax, self.ambiguity = relax, ambiguity
        self.sizes = [ct.n_markers for ct in self.compiled[:n]]
        self._core = None

    def _core_matcher(self):
        ext = core()
        if ext is None:
            return None
        if self._core is None:
            cts = self.compiled
            cat = np.concatenate
            self._core = ext.Matcher(
                [ct.n_markers for ct in cts],
                np.cumsum([0] + [ct.link_a.size for ct in cts]).tolist(),
                cat([ct.link_a for ct in cts]).tolist(),
                cat([ct.link_b for ct in cts]).tolist(),
                cat([ct.lo for ct in cts]).tolist(),
                cat([ct.hi for ct in cts]).tolist(),
                cat([ct.center for ct in cts]).tolist(),
                cat([ct.weight for ct in cts]).tolist(),
                cat([ct.order for ct in cts]).tolist(),
                cat([ct.need for ct in cts]).tolist(),
                cat([ct.support for ct in cts]).tolist(),
                [ct.max_missing for ct in cts],
                np.cumsum([0] + [ct.quad_sign.size for ct in cts]).tolist(),
                cat([ct.quads.reshape(-1) for ct in cts]).tolist(),
                cat([ct.quad_sign for ct in cts]).tolist(),
                [int(ct.mirror_strict) for ct in cts],
                [ct.ambiguity for ct in cts],
                list(self.quotas),
            )
        return self._core

    def _engine(self, use_core: bool | None):
        if use_core is False:
            return None
        matcher = self._core_matcher()
        if use_core and matcher is None:
            raise MocapkitError("use_core=True but the C++ extension is not available")
        return matcher

    def identify(
        self,
        points,
        *,
        anchors=None,
        candidates=None,
        mirror_check: bool = True,
        budget: int = DEFAULT_BUDGET,
        use_core: bool | None = None,
    ) -> Identification:
        """Identify one frame; see :func:`mocapkit.identify.identify`."""
        pts = _as_points(points)
        finite = np.isfinite(pts).all(axis=1)
        usable = finite.copy()
        if candidates is not None:
            cand = np.asarray(candidates)
            if cand.shape != (len(pts),) or cand.dtype != bool:
                raise MocapkitError(
                    f"candidates must be a ({len(pts)},) bool array, got {cand.dtype} {cand.shape}"
                )
            usable &= cand
        anchor_list = self._anchors(anchors, pts, finite)
        budget = _check_budget(budget)
        matcher = self._engine(use_core)
        if matcher is None:
            raw = identify_frame_reference(
                self.compiled, self.quotas, pts, usable, anchor_list, budget, bool(mirror_check)
            )
        else:
            flat, flags, nodes = matcher.identify(
                pts,
                usable.astype(np.uint8),
                [t for t, _ in anchor_list],
                [int(p) for _, a in anchor_list for p in a],
                budget,
                bool(mirror_check),
            )
            raw = RawFrame(_raw_from_flat(flat, self.sizes), int(flags), int(nodes))
        return _build(raw, finite)

    def identify_sequence(
        self,
        frames: PointCloudSequence,
        *,
        mirror_check: bool = True,
        budget: int = DEFAULT_BUDGET,
        use_core: bool | None = None,
        progress: bool = False,
    ) -> SequenceIdentification:
        """Identify every frame of a point-cloud sequence independently."""
        if not isinstance(frames, PointCloudSequence):
            raise MocapkitError("identify_sequence expects a PointCloudSequence")
        budget = _check_budget(budget)
        matcher = self._engine(use_core)
        out: list[Identification] = []
        if matcher is not None:
            inst_off, flat, flags, nodes, time_ns, cpu_ns = matcher.identify_sequence(
                frames.points, frames.offsets, budget, bool(mirror_check)
            )
            raws = _raw_from_flat(flat, self.sizes)
            for f in range(frames.n_frames):
                frame_raw = RawFrame(
                    raws[inst_off[f] : inst_off[f + 1]], int(flags[f]), int(nodes[f])
                )
                out.append(_build(frame_raw, np.ones(frames.counts[f], dtype=bool)))
            return SequenceIdentification(
                out, np.asarray(time_ns, np.float64) * 1e-9, np.asarray(cpu_ns, np.float64) * 1e-9
            )
        import time

        from tqdm import tqdm

        seconds, cpu = np.zeros(frames.n_frames), np.zeros(frames.n_frames)
        for f in tqdm(
            range(frames.n_frames),
            disable=None if progress else True,
            desc="identify",
            unit="frame",
        ):
            t0, c0 = time.perf_counter(), time.thread_time()
            out.append(
                self.identify(
                    frames.frame(f), mirror_check=mirror_check, budget=budget, use_core=False
                )
            )
            seconds[f], cpu[f] = time.perf_counter() - t0, time.thread_time() - c0
        return SequenceIdentification(out, seconds, cpu)

    def _anchors(self, anchors, pts: np.ndarray, finite: np.ndarray):
        if not anchors:
            return []
        out = []
        for item in anchors or []:
            try:
                t, idx = item
            except (TypeError, ValueError):
                raise MocapkitError("each anchor must be (template_index, indices)") from None
            t = int(t)
            if not 0 <= t < len(self.compiled):
                raise MocapkitError(
                    f"anchor names template {t}, but there are {len(self.compiled)}"
                )
            idx = np.asarray(idx, dtype=np.int64).reshape(-1)
            m = self.compiled[t].n_markers
            if idx.size != m:
                raise MocapkitError(
                    f"anchor of template {self.templates[t].name!r} needs "
                    f"{m} indices, got {idx.size}"
                )
            known = idx[idx >= 0]
            if (idx < -1).any() or (known >= len(pts)).any():
                raise MocapkitError(
                    f"anchor of template {self.templates[t].name!r} names a point out of range"
                )
            if not finite[known].all():
                raise MocapkitError(
                    f"anchor of template {self.templates[t].name!r} names a missing (NaN) point"
                )
            if np.unique(known).size != known.size:
                raise MocapkitError(
                    f"anchor of template {self.templates[t].name!r} uses a point twice"
                )
            out.append((t, idx))
        everything = np.concatenate([a[a >= 0] for _, a in out]) if out else np.empty(0)
        if np.unique(everything).size != everything.size:
            raise MocapkitError("two anchors share a point")
        return out


def _per_template(value, n: int, name: str) -> list:
    if value is None or isinstance(value, int | np.integer):
        return [None if value is None else int(value)] * n
    values = list(value)
    if len(values) != n:
        raise MocapkitError(f"{name} needs one value per template ({n}), got {len(values)}")
    return [None if v is None else int(v) for v in values]


def _check_budget(budget) -> int:
    budget = int(budget)
    if budget < 1:
        raise MocapkitError(f"budget must be >= 1 search node, got {budget}")
    return budget


def _as_points(points) -> np.ndarray:
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise MocapkitError(f"points must have shape (N, 3), got {pts.shape}")
    return pts


# compiled matchers kept (least recently used dropped): enough for a labeling by parts
# (a dozen plate templates plus the completions at a few subject scales) not to thrash
_CACHE: OrderedDict = OrderedDict()
CACHE_SIZE = 64


def _fingerprint(t: Template) -> tuple:
    ref = None if t.reference is None else t.reference.tobytes()
    return (
        t.name,
        tuple(m.name for m in t.markers),
        tuple((l.a, l.b, l.min, l.max, l.tolerance) for l in t.links),
        t.tolerance,
        t.tolerance_mode,
        tuple(map(tuple, t.rigid_groups)),
        ref,
    )


def matcher_for(
    templates, instances=1, max_missing=None, relax=DEFAULT_RELAX, ambiguity=AMBIGUITY_MARGIN
) -> Matcher:
    """A :class:`Matcher`, reused while the templates and options are unchanged."""
    if isinstance(templates, Matcher):
        return templates
    if isinstance(templates, Template):
        templates = [templates]
    templates = list(templates)
    key = (
        tuple(_fingerprint(t) if isinstance(t, Template) else id(t) for t in templates),
        instances if isinstance(instances, int) else tuple(instances),
        max_missing if max_missing is None or isinstance(max_missing, int) else tuple(max_missing),
        relax,
        ambiguity,
    )
    hit = _CACHE.get(key)
    if hit is None:
        hit = Matcher(templates, instances, max_missing, relax=relax, ambiguity=ambiguity)
        _CACHE[key] = hit
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    else:
        _CACHE.move_to_end(key)
    return hit


def identify(
    points,
    templates,
    *,
    instances: int | Sequence[int] = 1,
    max_missing: int | Sequence[int] | None = None,
    anchors=None,
    candidates=None,
    mirror_check: bool = True,
    budget: int = DEFAULT_BUDGET,
    use_core: bool | None = None,
    relax: float | None = DEFAULT_RELAX,
    ambiguity: float | None = AMBIGUITY_MARGIN,
) -> Identification:
    """Label one frame's points by matching templates (seed Algorithm 1, extended).

    Parameters
    ----------
    points : (N, 3) array_like
        One frame; rows with NaN are ignored.
    templates : list of Template or Matcher
    instances : int or list of int
        Most instances per template (several subjects wearing one marker set).
    max_missing : int or list of int, optional
        Markers an instance may lack (default 1 for up to 5 markers, ~20% above). Each
        found marker needs 2 consistent links to other found markers.
    anchors : list of (int, (M,) array_like of int), optional
        Known partial assignments to complete (``-1`` unknown), one instance each.
    candidates : (N,) bool ndarray, optional
        Points the search may use; the others stay unassigned.
    mirror_check : bool
        Reject mirror images of the reference pose (templates with a reference).
    budget : int
        Search nodes for the frame; when spent, the best so far is returned and
        ``"budget_exhausted"`` is flagged.
    use_core : bool, optional
        ``False`` forces the Python reference, ``True`` requires the C++ core.
    relax : float or None
        Tolerance factor of the second pass for instances not found (see :class:`Matcher`).
    ambiguity : float or None
        Margin of the ambiguity check: markers an alternative assignment explains as well
        are left unlabeled and the instance flagged ``"ambiguous"`` (see :class:`Matcher`).

    Returns
    -------
    Identification
    """
    return matcher_for(templates, instances, max_missing, relax, ambiguity).identify(
        points,
        anchors=anchors,
        candidates=candidates,
        mirror_check=mirror_check,
        budget=budget,
        use_core=use_core,
    )
