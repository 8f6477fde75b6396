"""Rigid templates: reference poses learned from the data, and the pairwise links they give
the tracker (real identification, synthetic boards)."""

import numpy as np

from mocapkit.template import Link, Marker, Template
from mocapkit.track import Labeler, is_rigid, label, learn_references, tracking_links
from mocapkit.trial import PointCloudSequence

# a 5-marker board with no symmetry (all pairwise distances differ)
BOARD = np.array(
    [[0.0, 0.0, 0.0], [90.0, 5.0, 0.0], [30.0, 70.0, 0.0], [110.0, 85.0, 10.0], [-35.0, 40.0, 5.0]]
)


def board_template(name: str, shape: np.ndarray, single: bool = True) -> Template:
    """Seed-like link table (exact lengths): the last marker has only one link."""
    pairs = [(0, 1), (0, 2), (1, 2), (1, 3), (2, 3)]
    pairs += [(0, 4)] if single else [(0, 4), (2, 4)]
    names = [f"{name}_{k + 1}" for k in range(len(shape))]
    links = []
    for a, b in pairs:
        d = float(np.linalg.norm(shape[a] - shape[b]))
        links.append(Link(names[a], names[b], d, d))
    return Template(name, [Marker(n) for n in names], links, tolerance=3.0)


def moving_boards(n_frames: int, seed: int = 0) -> tuple[PointCloudSequence, list]:
    """Two boards turning and moving, points shuffled per frame, and the marker of every
    point as (board, marker)."""
    rng = np.random.default_rng(seed)
    shapes = [BOARD, BOARD[[1, 0, 3, 2, 4]] * 0.8]
    t = np.arange(n_frames) / 100.0
    frames, truth = [], []
    for f in range(n_frames):
        pts, ids = [], []
        for b, shape in enumerate(shapes):
            a = 1.5 * t[f] + b
            rot = np.array(
                [[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]]
            )
            centre = np.array([400.0 * b + 200.0 * np.sin(t[f]), 100.0 * t[f], 800.0])
            pts.append(shape @ rot.T + centre + rng.normal(0.0, 0.3, shape.shape))
            ids += [(b, m) for m in range(len(shape))]
        pts = np.concatenate(pts)
        perm = rng.permutation(len(pts))
        frames.append(pts[perm])
        truth.append([ids[p] for p in perm])
    return PointCloudSequence.from_frames(frames, rate=100.0), truth


def test_rigidity_and_tracking_links():
    tpl = board_template("B", BOARD)
    assert is_rigid(tpl)
    loose = board_template("L", BOARD)
    loose.links[0].max += 20.0  # a link that stretches: a body part, not a board
    assert not is_rigid(loose)
    # without a reference only the listed links are checked
    index, lo, hi = tracking_links(tpl)
    assert len(index) == len(tpl.links)
    tpl.reference = BOARD - BOARD.mean(axis=0)
    tpl.rigid_groups = [tpl.marker_names]
    index, lo, hi = tracking_links(tpl)
    assert len(index) == 10  # every pair of the 5 markers
    d = np.linalg.norm(BOARD[index[:, 0]] - BOARD[index[:, 1]], axis=1)
    np.testing.assert_allclose(lo, d - 3.0, atol=1e-9)
    np.testing.assert_allclose(hi, d + 3.0, atol=1e-9)


def test_learned_reference_labels_single_link_markers():
    seq, truth = moving_boards(250)
    templates = [board_template("A", BOARD), board_template("B", BOARD[[1, 0, 3, 2, 4]] * 0.8)]
    learned, used = learn_references(seq, templates)
    assert set(used) == {"A", "B"} and min(used.values()) >= 10
    for t in learned:
        assert t.reference is not None and t.rigid_groups == [t.marker_names]
        ref = t.reference
        shape = BOARD if t.name == "A" else BOARD[[1, 0, 3, 2, 4]] * 0.8
        # the learned pose has the board's shape (pairwise distances)
        dl = np.linalg.norm(ref[:, None] - ref[None], axis=2)
        ds = np.linalg.norm(shape[:, None] - shape[None], axis=2)
        np.testing.assert_allclose(dl, ds, atol=1.0)
    res = label(seq, templates)
    assert res.stats["reference_learned"] == used
    a = res.assigned
    correct = wrong = 0
    for f in range(seq.n_frames):
        off = seq.offsets[f]
        for slot, p in enumerate(a[f]):
            if p < 0:
                continue
            board, marker = divmod(slot, 5)
            if truth[f][p - off] == (board, marker):
                correct += 1
            else:
                wrong += 1
    assert wrong == 0
    assert correct >= 0.995 * seq.n_frames * 10
    assert res.rf >= 0.99
    # the streaming Labeler given the learned templates labels as the forward pass
    fwd = label(seq, templates, backward=False, repair=False)
    live = Labeler(fwd.templates, rate=100.0)
    stream = np.concatenate([live.push(seq.frame(f)) for f in range(seq.n_frames)])
    np.testing.assert_array_equal(stream, fwd.labels)


def test_body_templates_learn_nothing(make_trial):
    from track_helpers import segment_template

    trial = make_trial(60, 100.0, seed=1, n_segments=3, markers_per_segment=4)
    tpl = segment_template(trial)
    assert not is_rigid(tpl)
    seq = PointCloudSequence.from_trial(trial)
    out, used = learn_references(seq, [tpl])
    assert used == {} and out[0] is tpl
    # a rigid group for one segment does not make the body rigid: no extra links
    tpl.rigid_groups = [tpl.marker_names[:3]]
    tpl.reference = np.nanmean(trial.positions, axis=0)
    assert not is_rigid(tpl)
    assert len(tracking_links(tpl)[0]) == len(tpl.links)


def test_verification_undoes_a_three_marker_cycle(make_trial, monkeypatch):
    """An identification that starts three markers permuted (wrist and finger markers of
    a hand) is undone by two checks that see the cycle; the batch labels are then right
    from the first frame. Loose links: only the checks can see it."""
    from track_helpers import TruthIdentify, altered_identify, segment_template

    trial = make_trial(300, 100.0, seed=2, n_segments=3, markers_per_segment=4)
    tpl = segment_template(trial, tolerance=400.0)

    def permute(idx, call):
        if call == 1:  # the first identification: markers 0 -> 1 -> 2 -> 0
            idx[[1, 2, 0]] = idx[[0, 1, 2]].copy()

    monkeypatch.setattr(
        "mocapkit.track._recover._identify",
        altered_identify(TruthIdentify([(trial, 0, 0)]), permute),
    )
    seq = PointCloudSequence.from_trial(trial)
    res = label(seq, [tpl], backward=False)
    assert res.stats.get("exchanged", 0) == 1  # one relabeling of the three markers
    np.testing.assert_allclose(res.positions, trial.positions)
