"""How :class:`~mocapkit.track.Labeler` finds lost markers and instances again, and checks
its labels: link-based re-acquisition, anchored and full identification, and periodic
verification by identification. A mixin: the state lives in the Labeler."""

from __future__ import annotations

import numpy as np

from mocapkit.template.model import Template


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


def _clear_pairs(slots: np.ndarray, points: np.ndarray, dist: np.ndarray,
                 ratio: float = 0.5) -> list[tuple[int, int]]:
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


def _cycles(nxt: dict[int, int]) -> list[tuple[int, ...]]:
    """Closed cycles of a partial permutation ``k -> nxt[k]``, each starting at its
    smallest member."""
    out, seen = [], set()
    for start in sorted(nxt):
        if start in seen:
            continue
        cycle, k = [start], nxt[start]
        while k != start and k in nxt and k not in cycle and len(cycle) <= len(nxt):
            cycle.append(k)
            k = nxt[k]
        seen.update(cycle)
        if k == start and len(cycle) >= 2:
            out.append(tuple(cycle))
    return out


class Recovery:
    """Re-acquisition, re-identification and verification of a :class:`Labeler`."""

    # -- checking tracked labels by identification -------------------------------------
    def _verify(self, assigned: np.ndarray, pts: np.ndarray) -> None:
        """Identify every tracked instance afresh on its points and the free ones; a pair of
        markers seen exchanged by two checks in a row has its tracks exchanged."""
        doubts = len(self._votes)
        free = self._free_mask(assigned, len(pts))
        for inst in self.instances:
            mine = assigned[inst.slots]
            if np.count_nonzero(mine >= 0) < 3:
                continue
            allowed = free.copy()
            allowed[mine[mine >= 0]] = True
            res = _identify(pts, [self.templates[inst.template]], instances=1,
                            candidates=allowed, **self.identify_options)
            self.stats["verified"] = self.stats.get("verified", 0) + 1
            if not res.instances:
                continue
            idx = np.asarray(res.instances[0].indices, dtype=np.int64)
            if idx.shape != mine.shape:
                continue
            where = {int(p): k for k, p in enumerate(idx) if p >= 0}
            nxt = {}  # slot k's point belongs to slot nxt[k], says the identification
            for k, p in enumerate(mine):
                j = where.get(int(p), -1) if p >= 0 else -1
                if j == k:  # agrees: forget doubts about this marker
                    self._agreed[inst.slots[k]] = self.frame
                    for pair in [q for q in self._votes if inst.slots[k] in q]:
                        del self._votes[pair]
                elif j >= 0:
                    nxt[k] = j
            for cycle in _cycles(nxt):
                # markers exchanged in a closed cycle (two: a left/right exchange; three:
                # wrist and finger markers of a hand) by two checks in a row
                key = tuple(int(inst.slots[k]) for k in cycle)
                self._votes[key] = self._votes.get(key, 0) + 1
                if self._votes[key] >= 2:
                    del self._votes[key]
                    for k in key[1:]:  # the cycle as exchanges with its first slot
                        self._exchange(key[0], k, assigned)
                    doubts += 1
        # checks that keep agreeing are spaced out (up to 4 periods: they cost an
        # identification each); a doubt brings them back to one period
        agreed = doubts == 0 and not self._votes
        self._verify_wait = min(2 * self._verify_wait, 4 * self._verify_period) if agreed \
            else self._verify_period
        self._next_verify = self.frame + self._verify_wait

    def _exchange(self, a: int, b: int, assigned: np.ndarray) -> None:
        """Exchange the labels and filters of two slots from this frame on."""
        assigned[[a, b]] = assigned[[b, a]]
        kf = self.kf
        kf.x[:, [a, b]] = kf.x[:, [b, a]]
        kf.P[:, :, [a, b]] = kf.P[:, :, [b, a]]
        self.last[[a, b]] = self.last[[b, a]]
        self.miss[[a, b]] = self.miss[[b, a]]
        self.active[[a, b]] = self.active[[b, a]]
        touched = (self.link == a).any(axis=1) | (self.link == b).any(axis=1)
        self.prev_len[touched] = np.nan
        self.exchanges.append((self.frame, a, b, int(max(self._agreed[a], self._agreed[b]))))
        self.flags.add("exchanged")
        self.stats["exchanged"] = self.stats.get("exchanged", 0) + 1

    # -- recovering lost markers and instances ------------------------------------------
    def _recover(self, assigned: np.ndarray, pts: np.ndarray) -> None:
        before = assigned.copy()
        self._reacquire(assigned, pts)
        if self.use_identify:
            self._reidentify(assigned, pts)
            self._search(assigned, pts)
        new = np.flatnonzero((assigned >= 0) & (before < 0))
        if new.size:
            self._start(new, assigned, pts)

    def _estimate(self, s: int, assigned: np.ndarray, pts: np.ndarray) -> np.ndarray | None:
        """Where lost slot ``s`` should be: its last position moved as its labeled
        instance-mates moved since it was last seen."""
        if self.snapshot is None or np.isnan(self.last[s]).any() or \
                self.miss[s] > 4 * self.max_coast:
            return None  # moved as its mates only over short losses (no rotation model)
        # its link neighbours first (same body part), else the whole instance
        links = self.link[self._slot_links[s]]
        for mates in (links[links != s], self.instances[self.slot_instance[s]].slots):
            ref = self.snapshot[s, mates]
            ok = (assigned[mates] >= 0) & ~np.isnan(ref).any(axis=1)
            if ok.any():
                shift = pts[assigned[mates[ok]]] - ref[ok]
                return self.last[s] + np.median(shift, axis=0)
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
        self._try_wait[away] = np.minimum(self._try_wait[away] * 2, self.max_coast)
        self._next_try[away] = self.frame + self._try_wait[away]
        taken = np.zeros(len(pts), dtype=bool)
        taken[assigned[assigned >= 0]] = True
        free = np.flatnonzero(~taken)
        if free.size == 0:
            return
        rows, cols, dists = [], [], []
        for s in lost:
            links = self._slot_links[s]
            other = np.where(self.link[links, 0] == s, self.link[links, 1],
                             self.link[links, 0])
            known = assigned[other] >= 0
            if links.size == 0 or np.count_nonzero(known) < min(2, links.size):
                continue
            links, other = links[known], other[known]
            d = np.linalg.norm(pts[free][:, None, :] - pts[assigned[other]][None], axis=2)
            ok = ((d >= self.link_lo[links]) & (d <= self.link_hi[links])).all(axis=1)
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
                dist = np.linalg.norm(pts[cand] - guess, axis=1)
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
        """Anchored identification near instances that lost markers."""
        for inst in self.instances:
            slots = inst.slots
            have = assigned[slots] >= 0
            missing = ~have & ~self.active[slots]
            if have.all() or not have.any() or not missing.any() or self.frame < inst.next_reid:
                continue
            free = self._free_mask(assigned, len(pts))
            if not free.any():
                return
            tpl = self.templates[inst.template]
            lab = pts[assigned[slots[have]]]
            margin = float(self.link_hi[np.isin(self.link[:, 0], slots)].max(initial=0.0))
            lo, hi = lab.min(axis=0) - margin, lab.max(axis=0) + margin
            near = free & ((pts >= lo) & (pts <= hi)).all(axis=1)
            if not near.any():
                continue
            self.flags.add("reid")
            self.stats["reid"] += 1
            anchor = np.where(have, assigned[slots], -1)
            res = _identify(pts, [tpl], instances=1, anchors=[(0, anchor)],
                            candidates=near | ~free, **self.identify_options)
            found = False
            for match in res.instances:
                idx = np.asarray(match.indices, dtype=np.int64)
                if idx.shape != slots.shape:
                    continue
                # keep only new labels on free nearby points; anchors stay as tracked
                take = missing & (idx >= 0)
                take[take] = near[idx[take]]
                if take.any():
                    trial = assigned.copy()
                    trial[slots[take]] = idx[take]
                    if np.unique(trial[trial >= 0]).size == np.count_nonzero(trial >= 0):
                        self._reject_links(trial, pts, assigned >= 0, np.zeros(self.n_slots))
                        found |= bool(((trial >= 0) & (assigned < 0)).any())
                        assigned[:] = trial
                break
            inst.reid_wait = 1 if found else min(inst.reid_wait * 2, self.max_wait)
            inst.next_reid = self.frame + inst.reid_wait

    def _search(self, assigned: np.ndarray, pts: np.ndarray) -> None:
        """Full identification of instances with no labeled marker left."""
        gone = [k for k, inst in enumerate(self.instances)
                if not (assigned[inst.slots] >= 0).any()]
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
        res = _identify(pts, [self.templates[t] for t in order],
                        instances=[len(want[t]) for t in order], candidates=free,
                        **self.identify_options)
        got = {t: 0 for t in order}
        for match in sorted(res.instances, key=lambda m: (-m.n_found, m.residual)):
            t = order[match.template]
            if got[t] >= len(want[t]):
                continue
            inst = self.instances[want[t][got[t]]]
            idx = np.asarray(match.indices, dtype=np.int64)
            if idx.shape != inst.slots.shape or np.count_nonzero(idx >= 0) < min(
                    3, inst.slots.size):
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
        for t in order:
            found = got[t] > 0
            self._search_wait[t] = 1 if found else min(self._search_wait[t] * 2,
                                                       self.max_wait)
            self._next_search[t] = self.frame + self._search_wait[t]
