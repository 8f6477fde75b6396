"""Gap analysis: every gap of a trial with the neighbours visible while it lasts."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from mocapkit.gaps import find_gaps
from mocapkit.trial import Trial


@dataclass
class GapInfo:
    """One gap of one marker.

    ``start`` is the first missing row (0-based) and ``frame`` the file's number for it;
    ``interior`` is False for a gap that runs to the start or end of the trial;
    ``visible_neighbours`` lists the same-segment markers observed through the gap and at
    both ends (the ones a rigid-body fill can use). ``sigma_mm`` is the stated 1-sigma
    uncertainty of each filled frame in mm (None for a frame left empty by ``max_sigma``),
    ``sigma_source`` what it was calibrated on (``validation``: stretches of the same
    markers hidden and refilled; ``pooled``: the trial's other stretches; ``prior``).
    """

    marker: int
    label: str
    start: int
    length: int
    frame: int
    interior: bool
    seconds: float
    visible_neighbours: list[str] = field(default_factory=list)
    method: str | None = None
    note: str | None = None
    sigma_mm: list[float | None] | None = None
    sigma_source: str | None = None

    @property
    def stop(self) -> int:
        return self.start + self.length

    def as_dict(self) -> dict:
        return asdict(self)


def analyze_gaps(
    trial: Trial, segments: list[list[int]] | None = None, interior: bool = False
) -> list[GapInfo]:
    """Every gap of every marker, with its visible segment neighbours.

    Parameters
    ----------
    trial : Trial
    segments : list of list of int, optional
        Trial columns of each segment (template rigid groups or
        :func:`~mocapkit.fill.learn_segments`); without, no neighbours are listed.
    interior : bool
        Only gaps with an observed sample on both sides.

    Returns
    -------
    list of GapInfo
        Sorted by marker, then start.
    """
    missing = trial.missing
    seg_of: dict[int, list[int]] = {}
    for seg in segments or []:
        for c in seg:
            seg_of[c] = [o for o in seg if o != c]
    out = []
    for g in find_gaps(missing, interior=interior):
        inside = g.start > 0 and g.start + g.length < trial.n_frames
        rows = slice(max(g.start - 1, 0), min(g.start + g.length + 1, trial.n_frames))
        seen = [o for o in seg_of.get(g.marker, []) if not missing[rows, o].any()]
        out.append(
            GapInfo(
                g.marker,
                trial.labels[g.marker],
                g.start,
                g.length,
                trial.first_frame + g.start,
                inside,
                g.length / trial.rate,
                [trial.labels[o] for o in seen],
            )
        )
    return out
