"""How :class:`~mocapkit.track.Labeler` finds lost markers and instances again, and checks
its labels: link-based re-acquisition, anchored and full identification, and periodic
verification by identification. A mixin: the state lives in the Labeler."""

from __future__ import annotations

import numpy as np

from mocapkit.template.model import Template

# failed anchored identifications in a row (the back-off doubles: 1, 2, 4...) after which
# an instance is identified afresh, its tracked labels in doubt (see Recovery._unstick)
STUCK_TRIES = 4


def _identify(points: np.ndarray, templates: list[Template], **kwargs):
    """Single-frame identification (graph matching, :mod:`mocapkit.identify`)."""
    from mocapkit.identify import identify

    counts = kwargs.get("instances")
    if isinstance(counts, list) and len(counts) == 1:
        # one count as an int: identification reuses one compiled matcher per template
        # and options, and ``[1]`` and ``1`` would compile it twice
        kwargs["instances"] = int(counts[0])
    # The tracker settles near-symmetric markers by continuity and its periodic checks;
    # single-frame identification leaving them unlabeled (its ambiguity check) only starves
    # it: on HDM05 and the tennis serve that check tripled the wrong labels.
    kwargs.setdefault("ambiguity", None)
    return identify(points, templates, **kwargs)


def _median0(a: np.ndarray) -> np.ndarray:
    """``np.median(a, axis=0)`` of a (K, 3) array without NaN, with the same result (the
    middle value, or the mean of the two middle ones as ``(lo + hi) / 2``), at a fraction
    of the cost for the few rows of a marker's neighbours."""
    k = len(a)
    if k == 1:
        return a[0].copy()
    srt = np.sort(a, axis=0)
    if k % 2:
        return srt[k // 2]
    return (srt[k // 2 - 1] + srt[k // 2]) / 2.0


def _clear_pairs(
    slots: np.ndarray, points: np.ndarray, dist: np.ndarray, ratio: float = 0.5
) -> list[tuple[int, int]]:
    """Candidate (slot, point) pairs with distances: keep those where the point is the
    slot's only or clearly nearest candidate and the slot the point's (``ratio``)."""
    out = []
    for s, p, d in zip(slots, points, dist, strict=True):
        mine = dist[slots == s]
        theirs = dist[points == p]
        if mine.size > 1 and not d <= ratio * np.partition(mine, 1)[1]:
            continue
        if theirs.size > 1 and not d <= ratio * np.partition(theirs, 1)[1]:
            continue
        if d > mine.min() or d > theirs.min():
            continue
        out.append((int(s), int(p)))
    return out


class Recovery:
    """Re-acquisition, re-identification and verification of a :class:`Labeler`."""

    # -- checking tracked labels by identification -------------------------------------
    def _verify(self, assigned: np.ndarray, pts: np.ndarray) -> None:
        """Identify every tracked instance afresh on its points and the free ones.

        A disagreement is a tracked point that the identification gives to another marker
        of the instance (a left/right exchange, a cycle of hand markers, or an open chain
        of neighbours each one place off, which a wrong identification at the start
        leaves). When two checks in a row see the same disagreement about markers that no
        check has confirmed since their tracks started, the instance's markers involved
        take the identification's points (:meth:`_relabel`)."""
        free = self._free_mask(assigned, len(pts))
        seen: dict[tuple[int, int], int] = {}  # disagreements -> checks in a row
        relabeled = False
        for inst in self.instances:
            mine = assigned[inst.slots]
            if np.count_nonzero(mine >= 0) < 3:
                continue
            allowed = free.copy()
            allowed[mine[mine >= 0]] = True
            res = _identify(
                pts,
                [self.templates[inst.template]],
                instances=1,
                candidates=allowed,
                **self.identify_options,
            )
            self.stats["verified"] = self.stats.get("verified", 0) + 1
            if not res.instances:
                continue
            idx = np.asarray(res.instances[0].indices, dtype=np.int64)
            if idx.shape != mine.shape:
                continue
            ok = inst.slots[(mine >= 0) & (idx == mine)]
            self._agreed[ok] = self.frame
            self.first_agreed[ok[self.first_agreed[ok] < 0]] = self.frame
            owner = {int(p): j for j, p in enumerate(mine) if p >= 0}
            # (j, k): the point tracked as marker j is marker k, says the identification
            moves = {
                (int(inst.slots[owner[int(p)]]), int(inst.slots[k]))
                for k, p in enumerate(idx)
                if owner.get(int(p), k) != k
            }
            # Only markers that no check confirmed since their track started are
            # relabeled, when two checks in a row see the same: one frame's
            # identification is less certain than a track it confirmed (the
            # near-symmetric wrist markers of a 50 Hz tennis serve: it keeps changing its
            # mind where the tracks are right). Doubts about confirmed tracks are ignored,
            # and do not bring checks closer (they would keep doing so).
            votes = {
                (j, k): self._doubts.get((j, k), 0) + 1
                for j, k in moves
                if self.agreements[j] == 0 and self.agreements[k] == 0
            }
            sure = {m for m, n in votes.items() if n >= 2}
            self.agreements[ok] += 1
            if sure:
                self._relabel(inst, idx, sure, assigned)
                relabeled = True
            seen.update({m: n for m, n in votes.items() if m not in sure})
        # checks that keep agreeing are spaced out (up to 4 periods: they cost an
        # identification each); a doubt brings the next one within a tenth of a second
        self._doubts = seen
        if seen or relabeled:
            self._check_soon()
        else:
            self._verify_wait = min(2 * self._verify_wait, 4 * self._verify_period)
            self._next_verify = self.frame + self._verify_wait

    def _check_soon(self) -> None:
        """Verify within a tenth of a second (after a doubt, or a fresh identification:
        one frame's identification is the least certain labeling there is)."""
        if self._verify_period > 0:
            self._verify_wait = min(self.max_wait, self._verify_period)
            self._next_verify = (
                min(self._next_verify, self.frame + self._verify_wait)
                if self._next_verify > self.frame
                else self.frame + self._verify_wait
            )

    def _relabel(
        self, inst, idx: np.ndarray, confirmed: set[tuple[int, int]], assigned: np.ndarray
    ) -> None:
        """Give the markers of confirmed disagreements, and every marker whose point they
        take, the identification's points ``idx`` (M,) from this frame on; a marker whose
        filter followed the point hands its state over, the others start afresh."""
        local = {int(s): k for k, s in enumerate(inst.slots)}
        slots = {s for move in confirmed for s in move}
        owner = {int(assigned[s]): int(s) for s in inst.slots if assigned[s] >= 0}
        todo = list(slots)
        while todo:  # whoever holds a point given to one of them loses it
            p = int(idx[local[todo.pop()]])
            if p >= 0 and p in owner and owner[p] not in slots:
                slots.add(owner[p])
                todo.append(owner[p])
        group = np.array(sorted(slots), dtype=np.int64)
        new = idx[[local[int(s)] for s in group]]
        src = np.array([owner.get(int(p), -1) if p >= 0 else -1 for p in new])
        handed = src >= 0
        last, miss = self.last[src[handed]].copy(), self.miss[src[handed]].copy()
        began = self.track_start[src[handed]].copy()
        # the labels were wrong from where the track picked up its point, and since the
        # last check that agreed with any of them
        since = int(self._agreed[group].max()) + 1
        moves = tuple(
            (int(a), int(b), max(int(f), since))
            for a, b, f in zip(src[handed], group[handed], began, strict=True)
        )
        assigned[group] = new
        self.kf.copy_tracks(group[handed], src[handed])
        self.last[group[handed]], self.miss[group[handed]] = last, miss
        self.track_start[group[handed]] = began
        self.track_start[group[~handed]] = self.frame
        self.active[group] = handed
        self.agreements[group] = 0
        self.last[group[~handed]] = np.nan
        self.miss[group[~handed]] = self.max_coast + 1
        self.prev_len[np.isin(self.link, group).any(axis=1)] = np.nan
        self.exchanges.append((self.frame, moves, tuple(group.tolist())))
        self.flags.add("exchanged")
        self.stats["exchanged"] = self.stats.get("exchanged", 0) + 1

    # -- recovering lost markers and instances ------------------------------------------
    def _recover(self, assigned: np.ndarray, pts: np.ndarray) -> bool:
        """Look for lost markers and instances among the free points; whether any was
        found (``assigned`` (T,) gains their points, in place)."""
        before = assigned.copy()
        self._reacquire(assigned, pts)
        if self.use_identify:
            self._reidentify(assigned, pts)
            self._search(assigned, pts)
        new = np.flatnonzero((assigned >= 0) & (before < 0))
        if new.size:
            self._start(new, assigned, pts)
        return bool(new.size)

    def _estimate(self, s: int, assigned: np.ndarray, pts: np.ndarray) -> np.ndarray | None:
        """Where lost slot ``s`` should be: its last position moved as its labeled
        instance-mates moved since it was last seen."""
        if (
            self.snapshot is None
            or np.isnan(self.last[s]).any()
            or self.miss[s] > 4 * self.max_coast
        ):
            return None  # moved as its mates only over short losses (no rotation model)
        # its link neighbours first (same body part), else the whole instance
        links = self.link[self._slot_links[s]]
        for mates in (links[links != s], self.instances[self.slot_instance[s]].slots):
            ref = self.snapshot[s, mates]
            ok = (assigned[mates] >= 0) & ~np.isnan(ref).any(axis=1)
            if ok.any():
                shift = pts[assigned[mates[ok]]] - ref[ok]
                return self.last[s] + _median0(shift)
        return None

    def _reacquire(self, assigned: np.ndarray, pts: np.ndarray) -> None:
        """Find lost markers among the free points from the links to their labeled
        neighbours. A point is a candidate for a marker when it satisfies every such link
        (at least two) and lies within reach of where the marker is expected; a pairing is
        made only when the point is the marker's clear best and the marker the point's
        clear best (left and right markers are often both candidates)."""
        lost = np.flatnonzero((assigned < 0) & ~self.active & (self._next_try <= self.frame))
        if lost.size == 0:
            return
        # a marker away for over half a second is looked for less often (bounded work)
        away = lost[self.miss[lost] > 0.5 * self.rate]
        if away.size:
            self._try_wait[away] = np.minimum(self._try_wait[away] * 2, self.max_coast)
            self._next_try[away] = self.frame + self._try_wait[away]
        taken = self._contested(assigned, pts)
        taken[assigned[assigned >= 0]] = True
        free = np.flatnonzero(~taken)
        if free.size == 0:
            return
        at = pts[free][:, None, :]  # (F, 1, 3), against each lost marker's neighbours
        rows, cols, dists = [], [], []
        for s in lost:
            other = self._slot_other[s]
            known = assigned[other] >= 0
            n_known = np.count_nonzero(known)
            if other.size == 0 or n_known < min(2, other.size):
                continue
            lo, hi = self._slot_lo[s], self._slot_hi[s]
            if n_known < other.size:
                other, lo, hi = other[known], lo[known], hi[known]
            vec = at - pts[assigned[other]][None]
            d = np.sqrt(np.add.reduce(vec * vec, axis=2))  # np.linalg.norm(vec, axis=2)
            ok = ((d >= lo) & (d <= hi)).all(axis=1)
            cand = free[ok]
            if cand.size == 0:
                continue
            guess = self._estimate(s, assigned, pts)
            if guess is None:
                dist = np.full(cand.size, self.reach)  # anywhere the links allow
            else:
                # the estimate drifts while the marker is away (no rotation model)
                t_lost = (self.miss[s] + 1) / self.rate
                reach = min(self.reach, self.reach / 8.0 + 2.0 * self.scale * t_lost)
                vec = pts[cand] - guess
                dist = np.sqrt(np.add.reduce(vec * vec, axis=1))
                keep = dist <= reach
                cand, dist = cand[keep], dist[keep]
            rows += [s] * cand.size
            cols += cand.tolist()
            dists += dist.tolist()
        if not rows:
            return
        new = _clear_pairs(np.array(rows), np.array(cols), np.array(dists))
        if not new:
            return
        trial = assigned.copy()
        for s, p in new:
            trial[s] = p
        # the new labels must agree with each other too
        self._reject_links(trial, pts, assigned >= 0, np.zeros(self.n_slots))
        got = (trial >= 0) & (assigned < 0)
        if got.any():
            assigned[got] = trial[got]
            self.flags.add("reacquired")
            self.stats["reacquired"] += int(got.sum())

    def _free_mask(self, assigned: np.ndarray, n: int) -> np.ndarray:
        free = np.ones(n, dtype=bool)
        free[assigned[assigned >= 0]] = False
        return free

    def _reidentify(self, assigned: np.ndarray, pts: np.ndarray) -> None:
        """Anchored identification near instances that lost markers; fresh identification
        of those that it keeps failing to complete (:meth:`_unstick`)."""
        for k, inst in enumerate(self.instances):
            if self.frame < inst.next_reid:  # backing off (the cheap test first)
                continue
            slots = inst.slots
            have = assigned[slots] >= 0
            missing = ~have & ~self.active[slots]
            if have.all() or not have.any() or not missing.any():
                continue
            if not self._free_mask(assigned, len(pts)).any():
                return
            found = self._anchored(k, assigned, pts, have, missing)
            if not found and inst.reid_wait >= STUCK_TRIES:
                found = self._unstick(inst, assigned, pts)
            # a marker that anchored identification keeps failing to find (hidden, or
            # its point off the template's ranges) is looked for less often, down to
            # twice a second: each try is an identification
            inst.reid_wait = 1 if found else min(inst.reid_wait * 2, 5 * self.max_wait)
            inst.next_reid = self.frame + inst.reid_wait

    def _anchored(
        self, k: int, assigned: np.ndarray, pts: np.ndarray, have: np.ndarray, missing: np.ndarray
    ) -> bool:
        """Identify instance ``k`` anchored on its labeled markers (``have`` (M,)) among
        the free points near them, for its ``missing`` (M,) markers. Whether any was
        found (``assigned`` gains them, in place)."""
        inst = self.instances[k]
        slots = inst.slots
        free = self._free_mask(assigned, len(pts))
        lab = pts[assigned[slots[have]]]
        margin = self._margins[k]
        lo, hi = lab.min(axis=0) - margin, lab.max(axis=0) + margin
        near = free & ((pts >= lo) & (pts <= hi)).all(axis=1) & ~self._contested(assigned, pts)
        if not near.any():
            return False
        self.flags.add("reid")
        self.stats["reid"] += 1
        anchor = np.where(have, assigned[slots], -1)
        res = _identify(
            pts,
            [self.templates[inst.template]],
            instances=1,
            anchors=[(0, anchor)],
            candidates=near | ~free,
            **self.identify_options,
        )
        match = next((m for m in res.instances if np.shape(m.indices) == slots.shape), None)
        if match is None:
            return False
        idx = np.asarray(match.indices, dtype=np.int64)
        # keep only new labels on free nearby points; anchors stay as tracked
        take = missing & (idx >= 0)
        take[take] = near[idx[take]]
        if not take.any():
            return False
        trial = assigned.copy()
        trial[slots[take]] = idx[take]
        if np.unique(trial[trial >= 0]).size != np.count_nonzero(trial >= 0):
            return False
        self._reject_links(trial, pts, assigned >= 0, np.zeros(self.n_slots))
        found = bool(((trial >= 0) & (assigned < 0)).any())
        assigned[:] = trial
        return found

    def _unstick(self, inst, assigned: np.ndarray, pts: np.ndarray) -> bool:
        """An instance that anchored identification keeps failing to complete may be
        tracked on wrong points: two markers of a board that took each other's points in
        a frame where their links were rejected keep every distance between them, and no
        point completes the board with them; after a jump in the data (or a stated rate
        too low, whose gates are wide) whole boards follow their neighbours' points.
        Identify the instance afresh on the free points and those of instances that are
        not whole; when that finds every marker, and the next try finds the same, the
        tracks give way to it. Whether markers were found."""
        slots = inst.slots
        held = np.zeros(len(pts), dtype=bool)
        for other in self.instances:
            mine = assigned[other.slots]
            if (mine < 0).any():
                held[mine[mine >= 0]] = True
        cand = self._free_mask(assigned, len(pts)) | held
        res = _identify(
            pts,
            [self.templates[inst.template]],
            instances=1,
            candidates=cand,
            **self.identify_options,
        )
        idx = (
            np.asarray(res.instances[0].indices, dtype=np.int64)
            if res.instances
            else np.empty(0, dtype=np.int64)
        )
        if idx.shape != slots.shape or (idx < 0).any():
            inst.unstick = None
            return False  # not the whole instance
        # one frame's identification against tracks: only when two tries agree on which
        # tracked slot's point (or a free one) each marker has
        owner = {int(p): int(j) for j, p in enumerate(assigned) if p >= 0}
        key, inst.unstick = inst.unstick, tuple(owner.get(int(p), -1) for p in idx)
        if key != inst.unstick:
            return False
        inst.unstick = None
        mine = assigned[slots]
        if all(int(p) in idx for p in mine[mine >= 0]) and all(
            owner.get(int(p), s) in slots for p, s in zip(idx, slots, strict=True)
        ):
            # its own points in another order: relabel (carried back to where the tracks
            # began by the batch labeler)
            moves = {
                (owner[int(p)], int(s))
                for p, s in zip(idx, slots, strict=True)
                if owner.get(int(p), s) != s
            }
            if moves:
                self._relabel(inst, idx, moves, assigned)
        else:
            self._release(assigned, idx, slots)
        take = assigned[slots] < 0
        assigned[slots[take]] = idx[take]
        self._start(slots[take], assigned, pts)
        self.flags.add("unstuck")
        self.stats["unstuck"] = self.stats.get("unstuck", 0) + 1
        return True

    def _release(self, assigned: np.ndarray, idx: np.ndarray, slots: np.ndarray) -> None:
        """Drop the tracks of ``slots`` that are not on their point of ``idx`` (M,), and of
        every other slot on one of those points: they start afresh (lost, no last
        position, no link lengths)."""
        wrong = slots[assigned[slots] != idx]
        others = np.flatnonzero(np.isin(assigned, idx))
        group = np.union1d(wrong, others[~np.isin(others, slots[assigned[slots] == idx])])
        # their labels since the tracks started are as doubtful (the batch labeler drops
        # them, and its backward pass labels those frames again from the new tracks)
        self.released.append((self.frame, group, self.track_start[group].copy()))
        assigned[group] = -1
        self.active[group] = False
        self.last[group] = np.nan
        self.miss[group] = self.max_coast + 1
        self.agreements[group] = 0
        self.prev_len[np.isin(self.link, group).any(axis=1)] = np.nan

    def _search(self, assigned: np.ndarray, pts: np.ndarray) -> None:
        """Full identification of instances with no labeled marker left."""
        gone = [
            k for k, inst in enumerate(self.instances) if not (assigned[inst.slots] >= 0).any()
        ]
        if not gone:
            return
        want: dict[int, list[int]] = {}
        for k in gone:
            t = self.instances[k].template
            if self.frame >= self._next_search[t]:
                want.setdefault(t, []).append(k)
        free = self._free_mask(assigned, len(pts))
        if not want or np.count_nonzero(free) < 3:
            return
        order = sorted(want)
        self.flags.add("identify")
        self.stats["identify"] += 1
        res = _identify(
            pts,
            [self.templates[t] for t in order],
            instances=[len(want[t]) for t in order],
            candidates=free,
            **self.identify_options,
        )
        got = {t: 0 for t in order}
        for match in sorted(res.instances, key=lambda m: (-m.n_found, m.residual)):
            t = order[match.template]
            if got[t] >= len(want[t]):
                continue
            inst = self.instances[want[t][got[t]]]
            idx = np.asarray(match.indices, dtype=np.int64)
            if idx.shape != inst.slots.shape or np.count_nonzero(idx >= 0) < min(
                3, inst.slots.size
            ):
                continue
            ok = idx >= 0
            ok[ok] = free[idx[ok]]
            trial = assigned.copy()
            trial[inst.slots[ok]] = idx[ok]
            if np.unique(trial[trial >= 0]).size != np.count_nonzero(trial >= 0):
                continue
            self._reject_links(trial, pts, assigned >= 0, np.zeros(self.n_slots))
            assigned[:] = trial
            free[idx[ok]] = False
            got[t] += 1
            self._check_soon()
        for t in order:
            found = got[t] > 0
            self._search_wait[t] = 1 if found else min(self._search_wait[t] * 2, self.max_wait)
            self._next_search[t] = self.frame + self._search_wait[t]
