"""Single-frame identification of markers by template graph matching.

The seed paper's Algorithm 1 (sorted pairs, candidate edges per link, candidate points
per marker, depth-first search over the template), extended with partial matches,
best-residual choice with deterministic ties, joint assignment of several templates and
instances, a mirror check against the reference pose and a per-frame node budget.
The search runs in the C++ core; ``_reference.py`` is the pure Python reference that
gives identical results.
"""

from mocapkit._geometry import rigid_align
from mocapkit.identify._compile import CompiledTemplate, compile_template, default_max_missing
from mocapkit.identify._hierarchy import identify_by_parts, plate_templates, rigid_pairs
from mocapkit.identify._output import (
    identification_report,
    identify_frames,
    to_trial,
    trajectory_labels,
)
from mocapkit.identify._pose import estimate_reference
from mocapkit.identify._search import (
    DEFAULT_BUDGET,
    Identification,
    InstanceMatch,
    Matcher,
    SequenceIdentification,
    identify,
    matcher_for,
)

__all__ = [
    "CompiledTemplate",
    "DEFAULT_BUDGET",
    "Identification",
    "InstanceMatch",
    "Matcher",
    "SequenceIdentification",
    "compile_template",
    "default_max_missing",
    "estimate_reference",
    "identification_report",
    "identify",
    "identify_by_parts",
    "identify_frames",
    "matcher_for",
    "plate_templates",
    "rigid_align",
    "rigid_pairs",
    "to_trial",
    "trajectory_labels",
]
