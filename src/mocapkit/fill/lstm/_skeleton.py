"""Bone trees built from marker chains, and the chains of the CMU 41-marker set."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mocapkit.errors import MocapkitError

# The CMU Graphics Lab 41-marker set (Vicon), as in mocaprecovery/data/85_12.c3d.  Each chain
# starts at a marker already placed (or at the root LFWT) and walks outwards along the body,
# so that every marker has exactly one parent: the marker it is measured from in F1 = E F.
# Where a joint separates two markers, the pair whose distance varies least over the CMU
# captures was chosen (thigh from the back of the pelvis: 8-21 mm s.d.; from the front:
# 23-61 mm).
CMU41_CHAINS: list[list[str]] = [
    ["LFWT", "RFWT"],
    ["LFWT", "LBWT", "RBWT"],
    ["LBWT", "LTHI", "LKNE", "LSHN", "LANK", "LHEE"],
    ["LANK", "LMT5", "LTOE"],
    ["RBWT", "RTHI", "RKNE", "RSHN", "RANK", "RHEE"],
    ["RANK", "RMT5", "RTOE"],
    ["LFWT", "STRN", "CLAV", "C7", "RBAC"],
    ["STRN", "T10"],
    ["CLAV", "LFHD", "LBHD"],
    ["CLAV", "RFHD", "RBHD"],
    ["CLAV", "LSHO", "LUPA", "LELB", "LFRM", "LWRA", "LWRB", "LFIN"],
    ["CLAV", "RSHO", "RUPA", "RELB", "RFRM", "RWRA", "RWRB", "RFIN"],
]
CMU41_MARKERS: list[str] = list(dict.fromkeys(m for chain in CMU41_CHAINS for m in chain))
CMU41_CENTRE: list[str] = ["LFWT", "RFWT", "LBWT", "RBWT"]  # the hips: the seed's origin

# Distal markers are occluded most often in real captures (hands at the body, feet on the
# floor): the training masks pick them this many times more often than the others.
_DISTAL = re.compile(r"WR|FIN|HAN|HND|ANK|HEE|TOE|MT\d|FOOT|FT", re.IGNORECASE)


def occlusion_weights(markers: Sequence[str], distal: float = 3.0) -> np.ndarray:
    """(M,) relative chance that a marker is picked for a training gap."""
    w = np.array([distal if _DISTAL.search(m) else 1.0 for m in markers])
    return w / w.sum()


@dataclass(frozen=True)
class BoneTree:
    """Markers joined by bones: every marker has one parent or is a root.

    Attributes
    ----------
    markers : list of str
        Marker names, in the order of the representation's rows.
    parent : (M,) ndarray of int
        Row of each marker's parent, -1 for roots (measured from the origin).
    order : (M,) ndarray of int
        Rows in topological order: a parent always comes before its children.
    """

    markers: list[str]
    parent: np.ndarray
    order: np.ndarray

    @property
    def n_markers(self) -> int:
        return len(self.markers)

    @property
    def bones(self) -> np.ndarray:
        """(M,) bool, True for rows that are a bone (a marker with a parent)."""
        return self.parent >= 0

    def children(self, row: int) -> np.ndarray:
        return self._children[row]

    # built on first use (the decode walks the tree for every gap)
    @cached_property
    def _children(self) -> list[np.ndarray]:
        return [np.flatnonzero(self.parent == r) for r in range(len(self.parent))]

    @cached_property
    def _walks(self) -> dict:
        return {}  # neighbourhood walks by (marker, radius), see _fit.neighbourhood

    def chains(self) -> list[list[str]]:
        """Each bone as a two-marker chain (enough to rebuild the tree)."""
        return [[self.markers[p], self.markers[k]] for k, p in enumerate(self.parent) if p >= 0]


def bone_tree(markers: Sequence[str], chains: Sequence[Sequence[str]]) -> BoneTree:
    """Build the bone tree of ``markers`` from chains ``[[P1, P2, ..., Pn], ...]``.

    Consecutive names in a chain are joined by a bone, the first being the parent.  Markers
    in no chain are roots.  A marker with two parents, an unknown name or a cycle is an error.
    """
    markers = [str(m) for m in markers]
    if len(set(markers)) != len(markers):
        raise MocapkitError("duplicate marker names in the bone tree")
    row = {m: i for i, m in enumerate(markers)}
    parent = np.full(len(markers), -1, dtype=np.int64)
    for chain in chains:
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            for name in (a, b):
                if name not in row:
                    raise MocapkitError(
                        f"bone chain names marker {name!r}, which is not in the marker set"
                    )
            if parent[row[b]] >= 0 and parent[row[b]] != row[a]:
                raise MocapkitError(
                    f"marker {b!r} has two parents in the bone chains "
                    f"({markers[parent[row[b]]]!r} and {a!r})"
                )
            parent[row[b]] = row[a]
    return BoneTree(markers, parent, _topological_order(parent, markers))


def _topological_order(parent: np.ndarray, markers: list[str]) -> np.ndarray:
    depth = np.full(len(parent), -1)
    for k in range(len(parent)):
        path, j = [], k
        while j >= 0 and depth[j] < 0:
            if j in path:
                raise MocapkitError(f"the bone chains form a cycle through {markers[j]!r}")
            path.append(j)
            j = parent[j]
        d = -1 if j < 0 else depth[j]
        for j in reversed(path):
            d += 1
            depth[j] = d
    return np.argsort(depth, kind="stable")
