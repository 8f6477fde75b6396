"""Labeling over time: Kalman tracking of identified markers, re-identification, swap
repair and fragment voting (seed paper, section III.A.6).

``label(trial, templates)`` labels a whole trial; ``Labeler`` labels a live stream frame by
frame and gives the same labels as ``label(..., backward=False, repair=False,
fragments=False)``.
"""

from mocapkit.track._adapt import adapt_template, adapt_templates
from mocapkit.track._assign import assign, gate_threshold, mahalanobis2
from mocapkit.track._file import label_file, read_label_templates
from mocapkit.track._fragments import fragment_ids, vote_fragments
from mocapkit.track._kalman import KalmanBank, process_noise, transition, unit_scale
from mocapkit.track._labeler import LabelResult, check_links, label, scaled_template
from mocapkit.track._rigid import is_rigid, learn_references, tracking_links
from mocapkit.track._stream import Labeler, instance_names
from mocapkit.track._swaps import Swap, detect_swaps, drop_spikes, repair_swaps

__all__ = [
    "KalmanBank",
    "LabelResult",
    "Labeler",
    "Swap",
    "adapt_template",
    "adapt_templates",
    "assign",
    "check_links",
    "detect_swaps",
    "drop_spikes",
    "fragment_ids",
    "gate_threshold",
    "instance_names",
    "is_rigid",
    "label",
    "label_file",
    "learn_references",
    "mahalanobis2",
    "process_noise",
    "read_label_templates",
    "repair_swaps",
    "scaled_template",
    "tracking_links",
    "transition",
    "unit_scale",
    "vote_fragments",
]
