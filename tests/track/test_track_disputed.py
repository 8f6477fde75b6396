"""Labels the pose labeler's two starts dispute go to the run whose point fits the
reference pose (track/_disputed.py)."""

from __future__ import annotations

import numpy as np

from mocapkit.track._disputed import settled
from mocapkit.trial import PointCloudSequence

# a shank and a foot: knee, ankle, heel (80 mm behind the ankle), toe (130 mm ahead)
REFERENCE = np.array([[0.0, 0, 450], [0, 0, 80], [-60, 0, 25], [120, 0, 30]])
KNEE, ANKLE, HEEL, TOE = range(4)


def _walk(n_frames: int = 40) -> PointCloudSequence:
    """The reference moving forward, its points stored in marker order in every frame."""
    frames = [REFERENCE + [8.0 * f, 0, 0] for f in range(n_frames)]
    return PointCloudSequence.from_frames(frames, rate=100.0, units="mm")


def _runs(n_frames: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two runs: ``first`` right everywhere, ``second`` with heel and toe exchanged;
    ``agreed`` what both give (the knee and the ankle)."""
    first = np.tile(np.arange(4), (n_frames, 1))
    second = first.copy()
    second[:, [HEEL, TOE]] = [TOE, HEEL]
    agreed = np.where(first == second, first, -1)
    return agreed, first, second


def test_an_exchanged_heel_and_toe_lose_to_the_run_that_fits_the_reference():
    agreed, first, second = _runs()
    out = settled(agreed, first, second, _walk(), REFERENCE, mm=1.0)
    assert np.array_equal(out, first)
    # the argument order does not decide
    assert np.array_equal(settled(agreed, second, first, _walk(), REFERENCE, 1.0), first)


def test_a_dispute_neither_run_fits_stays_unlabeled():
    agreed, first, second = _runs()
    seq = _walk()
    seq.points[seq.offsets[:-1] + HEEL] += [0, 80.0, 0]  # the heel's point far off: no fit
    out = settled(agreed, first, second, seq, REFERENCE, mm=1.0)
    assert (out[:, HEEL] == -1).all()  # neither heel label fits the ankle's distance
    assert np.array_equal(out[:, TOE], first[:, TOE])


def test_two_fits_alike_are_no_evidence():
    """A pair of markers at the same distance from their neighbours (a wrist bar from the
    hand): both runs fit, so neither wins."""
    ref = np.array([[0.0, 0, 0], [30, 0, 0], [-30, 0, 0], [0, 0, 200]])
    frames = [ref + [5.0 * f, 0, 0] for f in range(30)]
    seq = PointCloudSequence.from_frames(frames, rate=100.0, units="mm")
    first = np.tile(np.arange(4), (30, 1))
    second = first.copy()
    second[:, [1, 2]] = [2, 1]
    agreed = np.where(first == second, first, -1)
    out = settled(agreed, first, second, seq, ref, mm=1.0)
    assert (out[:, [1, 2]] == -1).all() and np.array_equal(out[:, [0, 3]], first[:, [0, 3]])


def test_a_point_is_not_given_to_two_markers():
    agreed, first, second = _runs()
    agreed[:, KNEE] = TOE  # the agreed knee already holds the toe's point
    agreed[:, TOE] = -1
    first[:, KNEE] = TOE
    second[:, KNEE] = TOE
    out = settled(agreed, first, second, _walk(), REFERENCE, mm=1.0)
    for f in range(len(out)):
        held = out[f][out[f] >= 0]
        assert held.size == np.unique(held).size


def test_the_samples_right_foot_is_labeled_from_the_static_trial():
    """mocapkit.data's walk, shuffled with ghosts, labeled from its static trial: the
    start at frame 37 picked the right heel and toe up exchanged and kept them so, which
    took both markers out of the consensus (0 of 264 heel points labeled before)."""
    import mocapkit.data
    from mocapkit.evaluate.labeling import corrupt, truth_names
    from mocapkit.io import read
    from mocapkit.template import build_template
    from mocapkit.track._transfer import label_by_reference

    s = mocapkit.data.sample()
    template = build_template(read(s["static"]))[0]
    case = corrupt(read(s["motion"]), [template], ghosts=3, drop=5, seed=0)
    res = label_by_reference(case.data, template)
    assert res.stats["calibrated"]["disputes_settled"] > 0
    truth = truth_names(case, template)
    names = np.array(res.names + [None], dtype=object)
    got = names[np.where(res.labels >= 0, res.labels, len(names) - 1)]
    for marker in ("RHEE", "RTOE"):
        mine = truth == marker
        assert (got[mine] == marker).mean() > 0.6, marker  # the relabeling finds more
        assert ((got == marker) & ~mine).sum() <= 2, marker
