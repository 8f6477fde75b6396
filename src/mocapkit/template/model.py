"""The template model: named markers, links with length ranges, bone chains, rigid groups
and an optional reference pose (seed paper, section III.A.1)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mocapkit.errors import MocapkitError

ABSOLUTE = "absolute"  # tolerance in the template's units (mm in the seed paper)
RELATIVE = "relative"  # tolerance as a fraction of the length (Cortex "ExtraStretch")
MEASURED = "measured"  # a reference pose the subject took
MODEL = "model"  # a skeleton's default pose (a .vsk's: every joint at zero)
MAX_MARKERS = 500  # marker sets have tens to a couple of hundred markers; more would hang matching


@dataclass
class Marker:
    """A named marker; ``line`` is where a reader found it (for messages, not compared)."""

    name: str
    required: bool = True
    line: int | None = field(default=None, compare=False, repr=False)


@dataclass
class Link:
    """Two markers whose distance stays within ``[min, max]`` (plus the tolerance).

    ``tolerance`` overrides the template's tolerance for this link when not ``None``.
    """

    a: str
    b: str
    min: float
    max: float
    tolerance: float | None = None
    line: int | None = field(default=None, compare=False, repr=False)

    @property
    def pair(self) -> frozenset[str]:
        """The two marker names, unordered."""
        return frozenset((self.a, self.b))


@dataclass
class Template:
    """A marker set of one subject or rigid object.

    Parameters
    ----------
    name : str
        Used as the ``Name:`` prefix of labels when several instances are labeled.
    markers : list of Marker
    links : list of Link
    tolerance : float
        Default link tolerance; see ``tolerance_mode``.
    tolerance_mode : {"absolute", "relative"}
        ``"absolute"``: a link accepts ``[min - tol, max + tol]``; ``"relative"``:
        ``[min (1 - tol), max (1 + tol)]``.
    chains : list of list of str
        Ordered markers on the same bone chain (for the bone-length representation).
    rigid_groups : list of list of str
        Markers that move as one body.
    reference : (M, 3) ndarray, optional
        Marker coordinates of one labeled frame (NaN where unknown), in template order.
    reference_pose : {"measured", "model"}
        ``"measured"``: the reference is a pose the subject took (a frame of a trial, a
        Cortex ModelPose); ``"model"``: a skeleton's default pose (a ``.vsk``'s, every
        joint at zero), whose limbs need not be where the subject holds them.
    posture : (M, 3) ndarray, optional
        A motion's typical posture (the frame whose distances between every two markers
        are nearest their medians), which labeling by pose starts from when the
        template's ranges fit no frame; None: the reference pose.
    units : str
    extra : dict
        Format-specific content that mocapkit does not use but keeps when rewriting.
    origin : str, optional
        The file the template was read from (for messages; not compared).
    """

    name: str
    markers: list[Marker]
    links: list[Link] = field(default_factory=list)
    tolerance: float = 0.0
    tolerance_mode: str = ABSOLUTE
    chains: list[list[str]] = field(default_factory=list)
    rigid_groups: list[list[str]] = field(default_factory=list)
    reference: np.ndarray | None = None
    units: str = "mm"
    reference_pose: str = MEASURED
    posture: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    origin: str | None = field(default=None, compare=False, repr=False)

    def __eq__(self, other) -> bool:
        """Same markers, links, chains, groups, tolerance, units, extra, reference pose
        and posture."""
        if not isinstance(other, Template):
            return NotImplemented
        return (
            _same_pose(self.reference, other.reference)
            and _same_pose(self.posture, other.posture)
            and all(
                getattr(self, k) == getattr(other, k)
                for k in (
                    "name",
                    "markers",
                    "links",
                    "tolerance",
                    "tolerance_mode",
                    "chains",
                    "rigid_groups",
                    "reference_pose",
                    "units",
                    "extra",
                )
            )
        )

    __hash__ = None  # mutable, compared by value

    def __post_init__(self):
        if self.tolerance_mode not in (ABSOLUTE, RELATIVE):
            raise MocapkitError(
                f"template {self.name!r}: tolerance_mode must be "
                f"'absolute' or 'relative', got {self.tolerance_mode!r}"
            )
        if self.reference_pose not in (MEASURED, MODEL):
            raise MocapkitError(
                f"template {self.name!r}: reference_pose must be "
                f"'measured' or 'model', got {self.reference_pose!r}"
            )
        self.reference = self._pose_array(self.reference, "reference pose")
        self.posture = self._pose_array(self.posture, "posture")

    @property
    def marker_names(self) -> list[str]:
        return [m.name for m in self.markers]

    @property
    def n_markers(self) -> int:
        return len(self.markers)

    def index(self, name: str) -> int:
        """Position of a marker in :attr:`markers`."""
        for k, m in enumerate(self.markers):
            if m.name == name:
                return k
        raise MocapkitError(f"template {self.name!r} has no marker {name!r}")

    @property
    def link_index(self) -> np.ndarray:
        """(K, 2) int marker positions of each link's two ends."""
        names = {m.name: k for k, m in enumerate(self.markers)}
        try:
            return np.array(
                [[names[l.a], names[l.b]] for l in self.links], dtype=np.int64
            ).reshape(-1, 2)
        except KeyError as exc:
            raise MocapkitError(
                f"template {self.name!r}: link names unknown marker {exc.args[0]!r}"
            ) from None

    def neighbours(self, name: str) -> list[str]:
        """Markers linked to ``name``, in link order."""
        return [l.b if l.a == name else l.a for l in self.links if name in (l.a, l.b)]

    def link_tolerances(self) -> np.ndarray:
        """(K,) tolerance in force for each link (the link's own, else the template's)."""
        return np.array(
            [self.tolerance if l.tolerance is None else l.tolerance for l in self.links],
            dtype=np.float64,
        )

    def link_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(K,) lower and upper accepted length of each link, tolerance applied."""
        lo = np.array([l.min for l in self.links], dtype=np.float64)
        hi = np.array([l.max for l in self.links], dtype=np.float64)
        tol = self.link_tolerances()
        if self.tolerance_mode == ABSOLUTE:
            return np.maximum(lo - tol, 0.0), hi + tol
        return lo * (1.0 - tol), hi * (1.0 + tol)

    def with_tolerance(self, tolerance: float, mode: str | None = None) -> Template:
        """A copy whose every link uses ``tolerance`` (per-link overrides dropped)."""
        import copy

        out = copy.deepcopy(self)
        out.tolerance = float(tolerance)
        out.tolerance_mode = mode or self.tolerance_mode
        for l in out.links:
            l.tolerance = None
        return out

    def _pose_array(self, pose, what: str) -> np.ndarray | None:
        """``pose`` as an (M, 3) float array (None stays None), or an error naming it."""
        if pose is None:
            return None
        out = np.asarray(pose, dtype=np.float64)
        if out.shape != (len(self.markers), 3):
            raise MocapkitError(
                f"template {self.name!r}: {what} must have shape "
                f"({len(self.markers)}, 3), got {out.shape}"
            )
        return out

    def scaled(self, factor: float) -> Template:
        """A copy for a body ``factor`` times this one's size: every link's range and
        the reference pose (about its centroid) scaled, tolerances as they are (they
        are the markers' wobble, which does not grow with the body).

        Examples
        --------
        >>> from mocapkit.template.model import Link, Marker, Template
        >>> t = Template("bar", [Marker("a"), Marker("b")], [Link("a", "b", 100.0, 110.0)])
        >>> t.scaled(1.1).links[0].max
        121.00000000000001
        """
        import copy

        if not np.isfinite(factor) or factor <= 0:
            raise ValueError(
                f"template {self.name!r}: scale factor must be positive, got {factor}"
            )
        out = copy.deepcopy(self)
        for l in out.links:
            l.min, l.max = l.min * factor, l.max * factor
        if out.reference is not None:
            ref = out.reference
            ok = np.isfinite(ref).all(axis=1)
            centre = ref[ok].mean(axis=0) if ok.any() else np.zeros(3)
            out.reference = centre + factor * (ref - centre)
        return out

    def __repr__(self) -> str:
        return (
            f"Template({self.name!r}, {self.n_markers} markers, {len(self.links)} links, "
            f"tolerance {self.tolerance:g} {self.tolerance_mode})"
        )


def _same_pose(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    """Both None, or equal arrays (NaN equal to NaN)."""
    if a is None or b is None:
        return a is None and b is None
    return bool(np.array_equal(a, b, equal_nan=True))
