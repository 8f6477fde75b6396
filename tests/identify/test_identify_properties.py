"""Property tests: rigid instances under random transforms, noise, dropped markers, ghosts
and a second instance are recovered exactly, by the core and the Python reference alike."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import place, rigid_template, two_hands
from mocapkit._backend import core
from mocapkit.identify import Matcher
from mocapkit.template import Template

ENGINES = [False, True] if core() is not None else [False]
TEMPLATES = {k: rigid_template(6, seed=k) for k in range(3)}


def _scene(seed: int, n_drop: int, n_ghosts: int, second: bool):
    """Shuffled points and the expected point index per marker of each instance."""
    rng = np.random.default_rng(seed)
    tpl = TEMPLATES[seed % 3]
    parts, truth = [], []
    for k in range(2 if second else 1):
        x = place(tpl, rng, offset=(1000.0 * k, 0.0, 0.0))
        keep = np.ones(tpl.n_markers, dtype=bool)
        keep[rng.choice(tpl.n_markers, n_drop if k == 0 else 0, replace=False)] = False
        parts.append((x, keep))
    # ghosts spread well away from the instances
    ghosts = rng.uniform(-600, 600, size=(n_ghosts, 3)) + np.array([500.0, 0.0, 800.0])
    pts = np.concatenate([x[keep] for x, keep in parts] + [ghosts])
    perm = rng.permutation(len(pts))
    inverse = np.argsort(perm)
    start = 0
    for _, keep in parts:
        idx = np.full(tpl.n_markers, -1)
        idx[keep] = inverse[start : start + keep.sum()]
        truth.append(idx)
        start += keep.sum()
    return tpl, pts[perm], truth


def _key(res):
    return (
        [
            (m.template, m.instance, m.indices.tolist(), m.n_found, sorted(m.flags))
            for m in res.instances
        ],
        res.nodes,
        sorted(res.flags),
    )


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    n_drop=st.integers(0, 1),
    n_ghosts=st.integers(0, 10),
    second=st.booleans(),
)
def test_rigid_instances_recovered_exactly(seed, n_drop, n_ghosts, second):
    tpl, pts, truth = _scene(seed, n_drop, n_ghosts, second)
    matcher = Matcher([tpl], instances=2 if second else 1)
    results = [matcher.identify(pts, use_core=c) for c in ENGINES]
    for res in results:
        found = sorted(tuple(m.indices.tolist()) for m in res.instances)
        assert found == sorted(tuple(t.tolist()) for t in truth)
        assert not any("mirrored_rejected" in m.flags for m in res.instances)
    assert all(_key(r) == _key(results[0]) for r in results)
    residuals = [[m.residual for m in r.instances] for r in results]
    assert all(r == residuals[0] for r in residuals)  # bit-identical


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n_ghosts=st.integers(0, 6))
def test_mirror_images_rejected(seed, n_ghosts):
    rng = np.random.default_rng(seed)
    tpl = TEMPLATES[seed % 3]
    pts = np.concatenate(
        [place(tpl, rng, mirror=True), rng.uniform(-400, 400, size=(n_ghosts, 3)) + 900.0]
    )
    for engine in ENGINES:
        res = Matcher([tpl]).identify(pts, use_core=engine)
        assert res.instances == []
        assert "mirrored_rejected" in res.flags
        # distances alone cannot tell: without the check the mirror image matches
        plain = Matcher([tpl]).identify(pts, use_core=engine, mirror_check=False)
        assert len(plain.instances) == 1 and plain.instances[0].n_found == tpl.n_markers


@pytest.mark.parametrize("core", ENGINES)
def test_true_instance_wins_over_its_mirror_image(core):
    rng = np.random.default_rng(3)
    tpl = TEMPLATES[1]
    true = place(tpl, rng)
    pts = np.concatenate([place(tpl, rng, offset=(800, 0, 0), mirror=True), true])
    res = Matcher([tpl], instances=2).identify(pts, use_core=core)
    assert [m.indices.tolist() for m in res.instances] == [list(range(6, 12))]


RINGS = {k: rigid_template(8, seed=k + 3, all_links=False) for k in range(3)}


def _loose_template(seed: int) -> Template:
    """Ring-and-chord links with wide ranges: many ambiguous, partly consistent choices."""
    rng = np.random.default_rng(seed)
    tpl = copy.deepcopy(RINGS[seed % 3])
    for link in tpl.links:
        spread = float(rng.uniform(0, 8))
        link.min, link.max = link.min - spread, link.max + spread
    tpl.reference = None if seed % 2 else tpl.reference
    tpl.rigid_groups = [] if seed % 4 < 2 else tpl.rigid_groups
    return tpl


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    n_drop=st.integers(0, 3),
    n_ghosts=st.integers(0, 25),
    instances=st.integers(1, 3),
    relax=st.sampled_from([None, 2.0]),
)
def test_core_and_reference_agree_on_hard_scenes(seed, n_drop, n_ghosts, instances, relax):
    if len(ENGINES) < 2:
        pytest.skip("C++ core not built")
    rng = np.random.default_rng(seed)
    tpl = _loose_template(seed)
    x = place(RINGS[seed % 3], rng, noise=2.0)
    x = np.delete(x, rng.choice(len(x), n_drop, replace=False), axis=0)
    # ghosts packed around the instance, so that many of them fit some link
    ghosts = x[rng.integers(0, len(x), n_ghosts)] + rng.normal(scale=40.0, size=(n_ghosts, 3))
    pts = np.concatenate([x, ghosts])[rng.permutation(len(x) + n_ghosts)]
    matcher = Matcher(
        [tpl, TEMPLATES[seed % 3]], instances=[instances, 1], max_missing=[2, None], relax=relax
    )
    anchors = None
    if seed % 5 == 0 and len(pts) > 2:
        anchor = np.full(tpl.n_markers, -1)
        anchor[:2] = rng.choice(len(pts), 2, replace=False)
        anchors = [(0, anchor)]
    a = matcher.identify(pts, budget=4000, anchors=anchors, use_core=True)
    b = matcher.identify(pts, budget=4000, anchors=anchors, use_core=False)
    assert _key(a) == _key(b)
    assert [m.residual for m in a.instances] == [m.residual for m in b.instances]
    assert a.unassigned.tolist() == b.unassigned.tolist()


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    n_drop=st.integers(0, 4),
    n_ghosts=st.integers(0, 8),
    spread=st.floats(0.0, 15.0),
)
def test_core_and_reference_agree_on_group_swaps(seed, n_drop, n_ghosts, spread):
    # two hands that trade places when the wrists are hidden (the group-swap check), with
    # loosened links, more markers dropped, ghosts near the hands and sometimes anchors
    if len(ENGINES) < 2:
        pytest.skip("C++ core not built")
    rng = np.random.default_rng(seed)
    tpl, pos = two_hands()
    for link in tpl.links:
        link.min, link.max = link.min - spread, link.max + spread
    x = pos[np.setdiff1d(np.arange(10), rng.choice(10, n_drop, replace=False))]
    if seed % 3 == 0:
        x = np.concatenate([x, pos[10:11]])
    ghosts = pos[4 + rng.integers(0, 6, n_ghosts)] + rng.normal(scale=15.0, size=(n_ghosts, 3))
    pts = np.concatenate([x, ghosts]) + rng.normal(scale=1.0, size=(len(x) + n_ghosts, 3))
    pts = pts[rng.permutation(len(pts))]
    anchors = None
    if seed % 4 == 0:
        anchor = np.full(tpl.n_markers, -1)
        anchor[4] = int(np.argmin(np.linalg.norm(pts - pos[4], axis=1)))
        anchors = [(0, anchor)]
    matcher = Matcher([tpl], max_missing=4)
    a = matcher.identify(pts, anchors=anchors, use_core=True)
    b = matcher.identify(pts, anchors=anchors, use_core=False)
    assert _key(a) == _key(b)
    assert [m.residual for m in a.instances] == [m.residual for m in b.instances]
