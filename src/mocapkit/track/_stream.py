"""Frame-by-frame labeling: :class:`Labeler` (live capture, and the batch forward pass).

Each frame: predict every tracked marker with its Kalman filter, make one globally optimal
gated assignment of markers to points, reject labels whose links leave their ranges, update
the filters, then try to find lost markers again: first from the links to their labeled
neighbours, then by identification anchored on the instance's labeled markers, and for an
instance that vanished, by full identification of the unlabeled points.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mocapkit._backend import core
from mocapkit.errors import MocapkitError
from mocapkit.template.model import Template
from mocapkit.track._assign import assign, gate_threshold, mahalanobis2
from mocapkit.track._fast import bound_step, cap_costs, link_lengths, out_of_range
from mocapkit.track._kalman import (
    DEFAULT_ACCELERATION,
    DEFAULT_NOISE,
    DEFAULT_SPEED,
    KalmanBank,
    unit_scale,
)
from mocapkit.track._recover import Recovery
from mocapkit.track._rigid import is_rigid, tracking_links

MAX_POINTS = 2000  # a frame with more points is a reconstruction failure, not a body
RIGID_SLACK = 15.0  # mm, see Labeler's rigid_slack
_NO_SNAPSHOT = np.empty((0, 0, 3))  # (for the C++ _advance: no snapshots kept)


@dataclass
class _Instance:
    """One tracked copy of a template and where its markers live in the slot arrays."""

    template: int
    number: int
    slots: np.ndarray  # (M,) slot of each template marker
    next_reid: int = 0  # first frame at which anchored identification may run again
    reid_wait: int = 1
    unstick: tuple | None = None  # the last fresh identification of it (Recovery._unstick)


def instance_names(templates: Sequence[Template], counts: Sequence[int]) -> list[str]:
    """Label prefix of each instance, as :func:`mocapkit.identify.trajectory_labels`
    writes them: ``Name`` (``Name2``, ``Name3``... for the later instances) when a template
    has several instances or shares a marker name with another template, else none (the
    template's own marker names: a seed table's ``Board4_1_1``...)."""
    if sum(counts) == 1:
        return [""]
    seen: dict[str, int] = {}
    for t in templates:
        for label in set(t.marker_names):
            seen[label] = seen.get(label, 0) + 1
    names = []
    for t, n in zip(templates, counts, strict=True):
        prefix = n > 1 or any(seen[label] > 1 for label in t.marker_names)
        names += [(t.name if k == 0 else f"{t.name}{k + 1}") if prefix else "" for k in range(n)]
    return names


def _instance_counts(templates: Sequence[Template], instances) -> list[int]:
    if isinstance(instances, int | np.integer):
        counts = [int(instances)] * len(templates)
    else:
        counts = [int(n) for n in instances]
    if len(counts) != len(templates):
        raise MocapkitError(f"{len(counts)} instance counts for {len(templates)} templates")
    if any(n < 0 for n in counts) or sum(counts) == 0:
        raise MocapkitError("instance counts must be >= 0 and not all zero")
    return counts


class Labeler(Recovery):
    """Label the points of a live capture frame by frame.

    Parameters
    ----------
    templates : list of Template
    instances : int or list of int
        Copies of each template in the volume (subjects wearing the same marker set).
    rate : float
        Frames per second.
    units : str
        Length unit of the points (``"mm"``, ``"m"``...).
    model : {"cv", "ca"}
        Constant-velocity or constant-acceleration Kalman filters.
    acceleration : float, optional
        1-sigma reachable acceleration in m/s^2 (default 120).
    noise : float, optional
        1-sigma measurement noise in mm (default 1).
    gate : float
        Probability that a marker's own point lies inside its Mahalanobis gate.
    link_slack : float, optional
        Extra length in mm that links may stretch while tracking, beyond the template's
        ranges (default 5 noise sigmas): identification needs tight ranges to search, but a
        tracked marker is known from its filter and the links only guard against swaps.
    rigid_slack : float, optional
        The same for the links of a rigid template (:func:`~mocapkit.track.is_rigid`)
        with a reference pose (default 15 mm): every pair of its markers is checked, so a
        swap still breaks several links by far more, while reconstructed markers of a
        moving board stray 5-15 mm from its rigid shape (measured on 8Board1.txt), which
        5 mm would reject.
    max_coast : int, optional
        Frames a marker is predicted without a point before it is lost (default 0.05 s).
    identify : bool
        Run identification to start and recover instances (off: only tracks started
        from ``known`` labels are followed).
    verify_every : float
        Seconds between checks of the tracked labels by a fresh identification (0: never);
        the first comes 0.1 s after an instance is identified (and after a doubt), then
        while the checks agree with the tracks the interval doubles, up to 4 times this.
        Two checks in a row that see a tracked point belong to another marker (an
        identification that started left for right, say) relabel the markers involved,
        unless a check has confirmed either track since it started (then the track is
        trusted over one frame's identification); :attr:`exchanges` lists the
        relabelings.
    identify_options : dict, optional
        Passed to :func:`mocapkit.identify.identify` (``budget``, ``max_missing``...).

    Attributes
    ----------
    names : list of str
        Label of every slot (template marker of one instance), ``Name:Marker`` when there
        are several instances.
    frame : int
        Frames pushed so far.
    flags : set of str
        What happened in the last frame (``identify``, ``reid``, ``reacquired``,
        ``link_rejected``, ``lost``).
    """

    def __init__(
        self,
        templates: Sequence[Template],
        instances: int | Sequence[int] = 1,
        *,
        rate: float,
        units: str = "mm",
        model: str = "cv",
        acceleration: float | None = None,
        noise: float | None = None,
        gate: float = 0.9999,
        link_slack: float | None = None,
        rigid_slack: float | None = None,
        max_coast: int | None = None,
        identify: bool = True,
        verify_every: float = 1.0,
        identify_options: dict | None = None,
        max_points: int = MAX_POINTS,
    ):
        templates = list(templates)
        if not templates:
            raise MocapkitError("no template given")
        if not rate > 0:
            raise MocapkitError(f"frame rate must be positive, got {rate}")
        self.templates, self.rate = templates, float(rate)
        self.counts = _instance_counts(templates, instances)
        scale = unit_scale(units)  # data units per metre
        self.units = units
        noise_mm = DEFAULT_NOISE if noise is None else noise
        slack_mm = 5.0 * noise_mm if link_slack is None else float(link_slack)
        rigid_mm = max(slack_mm, RIGID_SLACK if rigid_slack is None else float(rigid_slack))
        self._compile_links(scale, slack_mm, rigid_mm)
        self._index_slot_links(scale)
        T = len(self.names)
        acc = (DEFAULT_ACCELERATION if acceleration is None else acceleration) * scale
        sigma = noise_mm * scale / 1000.0
        self.kf = KalmanBank(
            T, rate, model=model, acceleration=acc, noise=sigma, speed=DEFAULT_SPEED * scale
        )
        self.gate = gate_threshold(gate)
        # the test of the common frame, in C++ when built (see _push_tracked); it writes
        # into these, and the last positions and link lengths trade places with them
        self._step = bound_step(
            self.gate, self._link_a, self._link_b, self._link_mid, self._link_half, self.link_step
        )
        # the same when some markers are lost (see _nearest_tracked), with its scratch
        self._nearest = bound_step(
            self.gate,
            self._link_a,
            self._link_b,
            self._link_mid,
            self._link_half,
            self.link_step,
            "nearest_step",
        )
        self._taken = np.empty(64, dtype=np.int64)
        self._ext = core()  # the frame's bookkeeping in C++ when built (see _advance)
        self._best = np.empty(T, dtype=np.int64)
        self._spare_last = np.empty((T, 3))
        self._spare_len = np.empty(len(self.link))
        self.max_coast = max(2, round(0.05 * rate)) if max_coast is None else int(max_coast)
        self.scale = scale
        self.reach = 0.25 * scale  # how far a lost marker is looked for around its estimate
        self.use_identify = bool(identify)
        self.identify_options = dict(identify_options or {})
        self.max_points = int(max_points)
        self._reset_state(T, verify_every)
        self.stats = {
            "identify": 0,
            "reid": 0,
            "reacquired": 0,
            "link_rejected": 0,
            "fast_frames": 0,
        }

    def _compile_links(self, scale: float, slack_mm: float, rigid_mm: float) -> None:
        """Every instance's slots and names, and the links tracking checks: their ends
        (``link``), ranges widened by the slack (``link_lo``, ``link_hi``; a rigid
        template's by ``rigid_mm``) and how much a length may change in one frame."""
        prefixes = instance_names(self.templates, self.counts)
        self.instances: list[_Instance] = []
        names, links, lo, hi, slacks, slot = [], [], [], [], [], 0
        rigid_slots = []
        for t, (tpl, n) in enumerate(zip(self.templates, self.counts, strict=True)):
            if tpl.n_markers == 0:
                raise MocapkitError(f"template {tpl.name!r} has no markers")
            # a rigid template with a reference pose checks all its pairwise distances
            tlink, tlo, thi = tracking_links(tpl)
            rigid = tpl.reference is not None and is_rigid(tpl)
            rigid_slots.append(np.full(tpl.n_markers * n, rigid))
            tslack = np.full(len(tlink), (rigid_mm if rigid else slack_mm) * scale / 1000.0)
            for k in range(n):
                slots = np.arange(slot, slot + tpl.n_markers)
                prefix = prefixes[len(self.instances)]
                self.instances.append(_Instance(t, k, slots))
                names += [f"{prefix}:{m}" if prefix else m for m in tpl.marker_names]
                links.append(slots[tlink])
                lo.append(tlo)
                hi.append(thi)
                slacks.append(tslack)
                slot += tpl.n_markers
        self.names = names
        self._rigid_slot = np.concatenate(rigid_slots)
        self.link = np.concatenate(links).reshape(-1, 2)
        slack = np.concatenate(slacks)
        self.link_lo = np.maximum(np.concatenate(lo) - slack, 0.0)
        self.link_hi = np.concatenate(hi) + slack
        self._link_mid = 0.5 * (self.link_lo + self.link_hi)
        self._link_half = 0.5 * (self.link_hi - self.link_lo)
        # A link's length changes little from one frame to the next (half its range at
        # most): a marker taking its neighbour's point breaks this even when the new
        # length is still in range.
        self.link_step = slack + 0.5 * (np.concatenate(hi) - np.concatenate(lo))
        # last measured length of each link, kept over short losses (half a second): a
        # marker found again on its neighbour's point changes a rigid link's length
        self.prev_len = np.full(len(self.link), np.nan)
        self._len_frame = np.full(len(self.link), -(10**9), dtype=np.int64)
        self._len_keep = max(1, round(0.5 * self.rate))

    def _index_slot_links(self, scale: float) -> None:
        """Per slot: its links, their other ends and ranges (re-acquisition), how far a
        coasting marker may be found; per instance, how far around it a lost marker is
        looked for."""
        T = len(self.names)
        # the two ends of every link, contiguous (indexing with them is the hot path)
        self._link_a = np.ascontiguousarray(self.link[:, 0])
        self._link_b = np.ascontiguousarray(self.link[:, 1])
        # largest link range of each instance: how far around its labeled markers a lost
        # one is looked for by anchored identification
        self._margins = [
            float(self.link_hi[np.isin(self.link[:, 0], i.slots)].max(initial=0.0))
            for i in self.instances
        ]
        self.slot_instance = np.concatenate(
            [np.full(i.slots.size, k) for k, i in enumerate(self.instances)]
        )
        # links of each slot, for re-acquisition from labeled neighbours
        self._slot_links = [np.flatnonzero((self.link == s).any(axis=1)) for s in range(T)]
        # the other end of each of them, and their ranges (re-acquisition gathers these
        # for every lost marker in every frame)
        self._slot_other = [
            np.where(self.link[k, 0] == s, self.link[k, 1], self.link[k, 0])
            for s, k in enumerate(self._slot_links)
        ]
        self._slot_lo = [self.link_lo[k] for k in self._slot_links]
        self._slot_hi = [self.link_hi[k] for k in self._slot_links]
        # how far a coasting marker may be found from its prediction: half its shortest
        # link (the nearest neighbour it could be mistaken for), 1 cm at least
        self._coast_reach = np.array(
            [
                max(0.5 * self.link_lo[k].min(initial=np.inf), 0.01 * scale)
                for k in self._slot_links
            ]
        )

    def _reset_state(self, T: int, verify_every: float) -> None:
        """The tracking state of ``T`` slots at the start of a trial: none active, no
        track, no check done."""
        self.max_wait = max(1, round(0.1 * self.rate))  # longest wait between identifications
        self.active = np.zeros(T, dtype=bool)
        self.miss = np.zeros(T, dtype=np.int64)
        self.last = np.full((T, 3), np.nan)  # last observed position of each slot
        self.snapshot = np.full((T, T, 3), np.nan) if T <= 600 else None
        self.frame = 0
        self._next_try = np.zeros(T, dtype=np.int64)  # re-acquisition attempts per slot
        self._try_wait = np.ones(T, dtype=np.int64)
        self.flags: set[str] = set()
        self._next_search = np.zeros(len(self.templates), dtype=np.int64)
        self._search_wait = np.ones(len(self.templates), dtype=np.int64)
        self._verify_period = max(0, round(verify_every * self.rate))
        self._next_verify = self._verify_period
        self._verify_wait = self._verify_period
        # disagreements (tracked as j, identified as k) that the last check saw, and in
        # how many checks in a row
        self._doubts: dict[tuple[int, int], int] = {}
        # relabelings by the checks: (frame, ((from slot, to slot, since frame), ...),
        # slots relabeled)
        self.exchanges: list[tuple[int, tuple, tuple]] = []
        # tracks given up for a fresh identification: (frame, slots, frames they started)
        self.released: list[tuple[int, np.ndarray, np.ndarray]] = []
        self._agreed = np.full(T, -1, dtype=np.int64)
        # first frame a check agreed with each slot's label (-1: none yet)
        self.first_agreed = np.full(T, -1, dtype=np.int64)
        # checks that agreed with each slot's label since its track started
        self.agreements = np.zeros(T, dtype=np.int64)
        self.track_start = np.zeros(T, dtype=np.int64)  # frame each track began
        self._settled = False  # see push

    @property
    def n_slots(self) -> int:
        return len(self.names)

    # -- one frame ------------------------------------------------------------------------
    def push(self, points: np.ndarray, known: np.ndarray | None = None) -> np.ndarray:
        """Label the points of the next frame.

        Parameters
        ----------
        points : (N, 3) array_like
            The frame's points, in any order.
        known : (N,) array_like of int, optional
            Slots already known for some points (-1 elsewhere); they are kept as given
            (the batch backward pass carries forward labels this way).

        Returns
        -------
        (N,) ndarray of int64
            Slot of every point (index into :attr:`names`), -1 for unlabeled.
        """
        pts = self._check(points)
        N, T = len(pts), self.n_slots
        self.flags = set()
        # the last frame took the fast path: every marker is still tracked and seen
        settled, self._settled = self._settled, False
        self.kf.predict()
        due = self.use_identify and self._verify_period > 0 and self.frame >= self._next_verify
        if due:
            pass  # the general path checks the labels by identification
        elif known is None and N >= T and (settled or (self.active.all() and not self.miss.any())):
            # (a coasting marker needs the reach of _cap_coasting: not this path)
            labels = self._push_tracked(pts)
            if labels is not None:
                return labels
        elif known is None and self.active.any():
            found = self._nearest_tracked(pts)
            if found is not None:
                return self._finish(*found, pts)
        assigned = np.full(T, -1, dtype=np.int64)
        forced = np.zeros(T, dtype=bool)
        if known is not None:
            known = np.asarray(known, dtype=np.int64).reshape(-1)
            if known.size != N or (known >= T).any():
                raise MocapkitError(
                    f"frame {self.frame}: known labels must be {N} slot numbers below {T}"
                )
            kp = np.flatnonzero(known >= 0)
            if np.unique(known[kp]).size != kp.size:
                raise MocapkitError(f"frame {self.frame}: a slot is known for two points")
            assigned[known[kp]] = kp
            forced[known[kp]] = True
        taken = np.zeros(N, dtype=bool)
        taken[assigned[assigned >= 0]] = True
        score = np.zeros(T)
        tracks = np.flatnonzero(self.active & ~forced)
        free = np.flatnonzero(~taken)
        if tracks.size and free.size:
            cost = mahalanobis2(
                self.kf.position[tracks], self.kf.innovation_var(tracks), pts[free]
            )
            self._cap_coasting(cost, tracks)
            a = assign(cost, self.gate)
            hit = a >= 0
            assigned[tracks[hit]] = free[a[hit]]
            score[tracks[hit]] = cost[hit, a[hit]]
        lengths = self._reject_links(assigned, pts, forced, score)
        started = (assigned >= 0) & ~self.active
        upd = np.flatnonzero((assigned >= 0) & self.active)
        if upd.size:
            self.kf.update(pts[assigned[upd]], upd)
        if started.any():
            self._start(np.flatnonzero(started), assigned, pts)
        if due:
            self._verify(assigned, pts)
            lengths = None  # it may relabel
        return self._finish(assigned, lengths, pts)

    def _finish(
        self, assigned: np.ndarray, lengths: np.ndarray | None, pts: np.ndarray
    ) -> np.ndarray:
        """Look for lost markers among the points left, advance the frame, and turn the
        slot -> point assignment into point labels (``lengths``: the assignment's link
        lengths, if known)."""
        if len(pts) > np.count_nonzero(assigned >= 0) and self._recover(assigned, pts):
            lengths = None  # markers found: more links measured
        have = np.flatnonzero(assigned >= 0)
        self._advance(assigned, pts, lengths, have)
        labels = np.full(len(pts), -1, dtype=np.int64)
        labels[assigned[have]] = have
        self.frame += 1
        return labels

    def _nearest_tracked(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """:meth:`_push_tracked` for the tracked markers when some are lost: the lost ones
        are then looked for by :meth:`_finish`. Returns the assignment (filters updated)
        and its link lengths, or ``None`` when the general path is needed."""
        act = np.flatnonzero(self.active)
        if len(pts) < act.size:
            return None
        cap2 = self._coasting_reach2(act)  # the gates of coasting markers, as below
        assigned = np.empty(self.n_slots, dtype=np.int64)
        d = np.empty(len(self.link))
        if len(self._taken) < len(pts):
            self._taken = np.empty(2 * len(pts), dtype=np.int64)
        if not self._nearest(
            self.kf.position,
            self.kf.innovation_var(),
            act,
            cap2,
            pts,
            self.prev_len,
            assigned,
            d,
            self._taken[: len(pts)],
        ):
            return None
        self.kf.update(pts[assigned[act]], act)
        self.stats["fast_frames"] += 1
        return assigned, d

    def _push_tracked(self, pts: np.ndarray) -> np.ndarray | None:
        """The common frame: every marker tracked, each nearest to its own point, inside
        its gate, no two on one point and every link in range. Then the nearest points are
        the optimal assignment and the general path is not needed (``None`` if it is)."""
        labels = np.empty(len(pts), dtype=np.int64)
        z, d = self._spare_last, self._spare_len
        if not self._step(
            self.kf.position,
            self.kf.innovation_var(),
            pts,
            self.prev_len,
            self._best,
            labels,
            z,
            d,
        ):
            return None
        self.kf.update(z)
        # the step's outputs become the state, the state's arrays the next outputs
        self.last, self._spare_last = z, self.last
        self.prev_len, self._spare_len = d, self.prev_len
        self._len_frame.fill(self.frame)
        self.stats["fast_frames"] += 1  # (no marker was missing: miss stays 0)
        self._settled = True
        self.frame += 1
        return labels

    def _check(self, points) -> np.ndarray:
        pts = np.ascontiguousarray(points, dtype=np.float64)  # (the C++ steps take this)
        if pts.size == 0:
            return np.empty((0, 3))
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise MocapkitError(
                f"frame {self.frame}: points must have shape (N, 3), got {pts.shape}"
            )
        if len(pts) > self.max_points:
            raise MocapkitError(
                f"frame {self.frame}: {len(pts)} points (limit "
                f"{self.max_points}): not a frame of markers"
            )
        # one sum first (a NaN or inf anywhere makes it non-finite), the full test only
        # to tell an overflow of huge coordinates from a bad one
        if not math.isfinite(pts.sum()) and not np.isfinite(pts).all():
            raise MocapkitError(
                f"frame {self.frame}: NaN or infinite coordinates; drop "
                "missing points before labeling"
            )
        return pts

    # -- ambiguity ------------------------------------------------------------------------
    def _cap_coasting(self, cost: np.ndarray, tracks: np.ndarray) -> None:
        """Close the gates of coasting markers of non-rigid templates, in place, beyond
        half the shortest link to a neighbour (or a frame's move at their speed, when
        further). Predicted over
        several frames with the accelerations a body can reach, a marker's gate grows
        over its neighbours' points (a lost toe marker's over the fifth metatarsal's),
        and a point that far is as likely theirs."""
        if (self.miss[tracks] > 0).any():
            cap_costs(cost, self.kf.innovation_var(tracks), self._coasting_reach2(tracks))

    def _coasting_reach2(self, tracks: np.ndarray) -> np.ndarray:
        """(K,) squared reach of each of ``tracks`` that is coasting, ``+inf`` for the
        others (see :meth:`_cap_coasting`)."""
        cap2 = np.full(tracks.size, np.inf)
        rows = np.flatnonzero(self.miss[tracks] > 0)
        if rows.size:
            cap2[rows] = self._reach(tracks[rows]) ** 2
        return cap2

    def _reach(self, slots: np.ndarray) -> np.ndarray:
        """(K,) how far from its prediction each coasting marker may take a point (see
        :meth:`_cap_coasting`)."""
        # a fast marker (a serving hand at 50 Hz) needs its gate: it moves further in a
        # frame than its neighbours are apart
        v = self.kf.velocity[slots]
        step = np.sqrt(np.add.reduce(v * v, axis=1)) / self.rate  # as np.linalg.norm
        reach = np.maximum(self._coast_reach[slots], step)
        # a rigid template checks every pair of its markers within a few millimetres: a
        # neighbour's point fails them, and a board marker straying from its shape by
        # more than the reach is still its own
        reach[self._rigid_slot[slots]] = np.inf
        return reach

    def _contested(self, assigned: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """(N,) bool: points inside the gate of a tracked marker left without a point (it
        may be that marker's, rejected by the link checks): not for other markers. (The
        whole gate, not the reach of :meth:`_cap_coasting`: with the reach, the wrists
        of the 50 Hz tennis serve took each other's points twice as often.)"""
        rivals = np.flatnonzero(self.active & (assigned < 0))
        if rivals.size == 0:
            return np.zeros(len(pts), dtype=bool)
        cost = mahalanobis2(self.kf.position[rivals], self.kf.innovation_var(rivals), pts)
        return (cost < self.gate).any(axis=0)

    # -- link validation ----------------------------------------------------------------
    def _out_of_range(self, d: np.ndarray) -> np.ndarray:
        """(L,) bool: link lengths ``d`` (L,) out of range or changed too much since the
        last frame (NaN, an end unlabeled or no previous length, compares False)."""
        return out_of_range(d, self._link_mid, self._link_half, self.prev_len, self.link_step)

    def _link_lengths(self, assigned: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """(L,) length of every link with both ends labeled, NaN elsewhere."""
        return link_lengths(pts, assigned[self._link_a], assigned[self._link_b])

    def _reject_links(
        self, assigned: np.ndarray, pts: np.ndarray, forced: np.ndarray, score: np.ndarray
    ) -> np.ndarray | None:
        """Unlabel markers until no labeled link is out of range: each round drops the
        marker in most bad links (ties: the least likely under its filter). A missing
        label is better than a wrong one. Returns the link lengths of the final
        assignment (``None`` if the rounds ran out)."""
        T = self.n_slots
        for _ in range(T):
            d = self._link_lengths(assigned, pts)
            bad = self._out_of_range(d)
            if not bad.any():
                return d
            ends = self.link[bad].ravel()
            count = np.bincount(ends, minlength=T).astype(float)
            count[forced] = 0.0
            worst = int(np.argmax(count + score / (self.gate + 1.0)))
            if count[worst] == 0:
                return d
            assigned[worst] = -1
            self.flags.add("link_rejected")
            self.stats["link_rejected"] += 1

    # -- starting, coasting and losing tracks -------------------------------------------
    def _start(self, slots: np.ndarray, assigned: np.ndarray, pts: np.ndarray) -> None:
        """Start filters at their new points, with the best velocity at hand: from the
        marker's own last position when it was seen recently, else the median velocity of
        its tracked link neighbours (a body part moves with its neighbours), else zero with
        the wide initial uncertainty (the seed's problem at the first frames)."""
        z = pts[assigned[slots]]
        v = np.zeros((slots.size, 3))
        var = np.full(slots.size, self.kf.P0[1, 1])
        moving = self.active & (assigned >= 0)
        for k, s in enumerate(slots):
            elapsed = self.miss[s] + 1
            if elapsed <= 4 * self.max_coast and not np.isnan(self.last[s, 0]):
                v[k] = (z[k] - self.last[s]) * (self.rate / elapsed)
                var[k] = self.kf.P0[1, 1] / 16.0
                continue
            links = self.link[self._slot_links[s]]
            nb = links[links != s]
            nb = nb[moving[nb]]
            if nb.size:
                v[k] = np.median(self.kf.velocity[nb], axis=0)
                var[k] = self.kf.P0[1, 1] / 4.0
        self.kf.start(slots, z, v, var)
        self.active[slots] = True
        self.agreements[slots] = 0
        self.track_start[slots] = self.frame
        self.miss[slots] = 0

    def _advance(
        self,
        assigned: np.ndarray,
        pts: np.ndarray,
        lengths: np.ndarray | None = None,
        have: np.ndarray | None = None,
    ) -> None:
        """Carry the frame's assignment into the state: last positions, link lengths,
        coasting counts, and losing markers that coasted too long (``have``: the slots
        with a point, if known). In C++ when built (``mocapkit._core.advance``, a dozen
        NumPy passes less); :meth:`_advance_reference` is the reference."""
        d = self._link_lengths(assigned, pts) if lengths is None else lengths
        if self._ext is not None:
            # (the state arrays are the Labeler's own, of the layout the binding takes)
            snap = _NO_SNAPSHOT if self.snapshot is None else self.snapshot
            if self._ext.advance(
                assigned,
                pts,
                d,
                self.frame,
                self._len_keep,
                self.max_coast,
                self.active,
                self.miss,
                self.last,
                snap,
                self.prev_len,
                self._len_frame,
                self._try_wait,
                self._next_try,
            ):
                self.flags.add("lost")
            return
        self._advance_reference(assigned, pts, d, have)

    def _advance_reference(
        self, assigned: np.ndarray, pts: np.ndarray, d: np.ndarray, have: np.ndarray | None = None
    ) -> None:
        """:meth:`_advance` in NumPy, ``d`` the frame's link lengths."""
        # slot numbers rather than a mask: a few of them, indexed several times
        seen = np.flatnonzero(assigned >= 0) if have is None else have
        newly = self.active & (self.miss == 0)  # seen last frame
        newly[seen] = False  # and not in this one
        if self.snapshot is not None and newly.any():
            # where every slot was when this one was last seen: lets it be looked for later
            # where its neighbours' motion since then puts it
            self.snapshot[np.flatnonzero(newly)] = self.last
        self.last[seen] = pts[assigned[seen]]
        now = ~np.isnan(d)
        np.copyto(self.prev_len, d, where=now)
        self._len_frame[now] = self.frame
        # kept _len_keep frames at most: frame - measured > keep
        self.prev_len[self._len_frame < self.frame - self._len_keep] = np.nan
        self.miss += 1
        self.miss[seen] = 0
        self._try_wait[seen] = 1
        self._next_try[seen] = 0
        lost = self.active & (self.miss > self.max_coast)
        if lost.any():
            self.active[lost] = False
            self.flags.add("lost")
