import numpy as np
import pytest

from mocapkit.errors import MocapkitError
from mocapkit.gaps import find_gaps, missing_runs
from mocapkit.trial import PointCloudSequence, Trial, is_unlabeled, split_subject


def test_trial_validates():
    with pytest.raises(MocapkitError, match="shape"):
        Trial(np.zeros((3, 4)), ["a"] * 4)
    with pytest.raises(MocapkitError, match="labels"):
        Trial(np.zeros((3, 4, 3)), ["a"])
    with pytest.raises(MocapkitError, match="frame rate"):
        Trial(np.zeros((3, 1, 3)), ["a"], rate=0)
    bad = np.zeros((3, 1, 3))
    bad[1, 0, 2] = np.inf
    with pytest.raises(MocapkitError, match="infinite"):
        Trial(bad, ["a"])


def test_trial_layout_and_labels(body_trial):
    t = body_trial
    assert t.positions.flags.c_contiguous and t.positions.dtype == np.float64
    assert t.filled.shape == (t.n_frames, t.n_markers) and not t.filled.any()
    assert t.duration == pytest.approx((t.n_frames - 1) / t.rate)
    sub = t.select(["S1M0", "S0M2"])
    assert sub.labels == ["S1M0", "S0M2"]
    assert np.array_equal(sub.positions[:, 0], t.marker("S1M0"))
    assert sub.log[-1]["step"] == "select"


@pytest.mark.parametrize(
    "name, expected",
    [
        ("*12", True),
        ("", True),
        ("0001", True),
        ("*", True),
        ("LASI", False),
        ("Subj:RASI", False),
        ("C7", False),
        ("Unlabeled 3", True),
    ],
)
def test_is_unlabeled(name, expected):
    assert is_unlabeled(split_subject(name)[1]) is expected


def test_split_subject():
    assert split_subject("Derrick:LASI") == ("Derrick", "LASI")
    assert split_subject("LASI") == ("", "LASI")


def test_ambiguous_index():
    t = Trial(np.zeros((2, 2, 3)), ["A:X", "B:X"])
    with pytest.raises(MocapkitError, match="ambiguous"):
        t.index("X")
    assert t.index("B:X") == 1


def test_gaps():
    miss = np.zeros((10, 2), bool)
    miss[0:2, 0] = True  # leading: not interior
    miss[4:7, 0] = True
    miss[9, 1] = True  # trailing
    assert [tuple(g) for g in find_gaps(miss)] == [(0, 4, 3)]
    assert len(find_gaps(miss, interior=False)) == 3
    s, n = missing_runs(np.array([1, 1, 0, 1], bool))
    assert s.tolist() == [0, 3] and n.tolist() == [2, 1]


def test_pointcloud_sequence_checks():
    with pytest.raises(MocapkitError, match="offsets"):
        PointCloudSequence(np.zeros((3, 3)), [0, 2])
    with pytest.raises(MocapkitError, match="finite"):
        PointCloudSequence(np.full((1, 3), np.nan), [0, 1])
    seq = PointCloudSequence.from_frames([np.zeros((2, 3)), np.ones((1, 3))])
    assert [len(f) for f in seq] == [2, 1]
