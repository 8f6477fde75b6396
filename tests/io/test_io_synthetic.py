"""I/O on synthetic trials: missing samples, residuals, labels, provenance, atomicity."""

import numpy as np
import pytest

from mocapkit.errors import InputFileError, MocapkitError
from mocapkit.io import _c3d as c3d_module
from mocapkit.io import read, read_pointcloud, write
from mocapkit.trial import PointCloudSequence, Trial


def _trial(n_frames=50, n_markers=5, seed=0):
    rng = np.random.default_rng(seed)
    pos = rng.normal(scale=500, size=(n_frames, n_markers, 3))
    pos[3:9, 1] = np.nan
    pos[0, 4] = np.nan
    return Trial(
        pos,
        [f"Subj:M{k}" for k in range(n_markers - 1)] + ["*7"],
        rate=120.0,
        units="mm",
        first_frame=10,
    )


@pytest.mark.parametrize("suffix", [".c3d", ".trc"])
def test_roundtrip_keeps_everything(tmp_path, suffix):
    a = _trial()
    a.filled[10:12, 2] = True
    a.add_log("test-step", value=3)
    out = tmp_path / f"t{suffix}"
    write(a, out)
    b = read(out)
    assert b.labels == a.labels
    assert np.array_equal(np.isnan(b.positions), np.isnan(a.positions))
    tol = 1e-4 if suffix == ".c3d" else 0
    np.testing.assert_allclose(b.positions, a.positions, rtol=1e-7, atol=tol)
    assert (b.rate, b.units, b.first_frame) == (120.0, "mm", 10)
    assert np.array_equal(b.filled, a.filled)
    assert [e["step"] for e in b.log] == ["test-step"]
    assert b.unlabeled.tolist() == [False] * 4 + [True]


def test_c3d_missing_written_as_missing_not_zero(tmp_path):
    import ezc3d

    a = _trial()
    write(a, tmp_path / "t.c3d")
    c = ezc3d.c3d(str(tmp_path / "t.c3d"))
    res = c["data"]["meta_points"]["residuals"][0]  # (M, F)
    assert (res[1, 3:9] == -1).all()
    assert (res[0] >= 0).all()
    assert c["parameters"]["POINT"]["UNITS"]["value"] == ["mm"]


def test_c3d_many_labels(tmp_path):
    pos = np.zeros((4, 300, 3))
    a = Trial(pos, [f"P{k}" for k in range(300)], rate=50)
    write(a, tmp_path / "big.c3d")
    assert read(tmp_path / "big.c3d").labels == a.labels


def test_trc_blank_nan_and_commas(tmp_path):
    text = (
        "PathFileType,4,(X/Y/Z),x.trc\n"
        "DataRate,CameraRate,NumFrames,NumMarkers,Units,OrigDataRate,"
        "OrigDataStartFrame,OrigNumFrames\n"
        "60,60,3,2,m,60,1,3\n"
        "Frame#,Time,A,,,B,,\n"
        ",,X1,Y1,Z1,X2,Y2,Z2\n"
        "\n"
        "1,0,1,2,3,4,5,6\n"
        "2,0.0167,,,,NaN,NaN,NaN\n"
        "3,0.0333,1.5,2.5,3.5,4,5,6\n"
    )
    p = tmp_path / "x.trc"
    p.write_text(text)
    t = read(p)
    assert t.labels == ["A", "B"] and t.units == "m" and t.rate == 60
    assert t.missing.tolist() == [[False, False], [True, True], [False, False]]


def test_trc_writer_blank_and_nan(tmp_path):
    a = _trial()
    write(a, tmp_path / "b.trc")
    write(a, tmp_path / "n.trc", nan=True)
    row_b = (tmp_path / "b.trc").read_text().splitlines()[6 + 3].split("\t")
    row_n = (tmp_path / "n.trc").read_text().splitlines()[6 + 3].split("\t")
    assert row_b[5:8] == ["", "", ""]
    assert row_n[5:8] == ["NaN", "NaN", "NaN"]


def test_pointcloud_text(tmp_path):
    p = tmp_path / "pc.txt"
    p.write_text("1\t2\t3\t4\t5\t6\t\t\t\n7\t8\t9\tNaN\tNaN\tNaN\n\n")
    seq = read_pointcloud(p)
    assert seq.counts.tolist() == [2, 1, 0]
    write(seq, tmp_path / "pc.csv")
    again = read_pointcloud(tmp_path / "pc.csv")
    assert np.array_equal(again.points, seq.points)
    assert np.array_equal(again.offsets, seq.offsets)


@pytest.mark.parametrize(
    "content, reason",
    [
        (b"", "shorter than one 512-byte block"),
        (b"hello world\n" * 100, "cannot read C3D"),
    ],
)
def test_bad_c3d(tmp_path, content, reason):
    p = tmp_path / "bad.c3d"
    p.write_bytes(content)
    with pytest.raises(InputFileError, match=reason):
        read(p)


def test_truncated_c3d(tmp_path):
    a = _trial(n_frames=400)
    write(a, tmp_path / "full.c3d")
    raw = (tmp_path / "full.c3d").read_bytes()
    (tmp_path / "cut.c3d").write_bytes(raw[: len(raw) // 2 + 37])
    with pytest.raises(InputFileError):
        read(tmp_path / "cut.c3d")


@pytest.mark.parametrize(
    "body, reason",
    [
        ("nonsense\n", "not a TRC file"),
        ("PathFileType\t4\nfoo\tbar\n1\t2\nx\ny\n1\t0\t1\t2\t3\n", "no DataRate"),
        (
            "PathFileType\t4\nDataRate\tUnits\nabc\tmm\nFrame#\tTime\tA\n\n1\t0\t1\t2\t3\n",
            "not a number",
        ),
        (
            "PathFileType\t4\nDataRate\tUnits\n100\tmm\nFrame#\tTime\tA\n\t\tX1\n1\t0\t1\tx\t3\n",
            "not a number",
        ),
        (
            "PathFileType\t4\nDataRate\tUnits\n100\tmm\nFrame#\tTime\tA\n\t\tX1\n1\t0\t1\tinf\t3\n",
            "infinite",
        ),
    ],
)
def test_bad_trc(tmp_path, body, reason):
    p = tmp_path / "bad.trc"
    p.write_text(body)
    with pytest.raises(InputFileError, match=reason):
        read(p)


def test_absurd_pointcloud_frame(tmp_path):
    p = tmp_path / "huge.txt"
    p.write_text("\t".join(["1.0"] * 3 * 20_000) + "\n")
    with pytest.raises(InputFileError, match="absurd frame"):
        read_pointcloud(p)


def test_unknown_suffix_and_missing_file(tmp_path):
    with pytest.raises(InputFileError, match="unknown file type"):
        read(tmp_path / "x.xyz")
    with pytest.raises(InputFileError, match="no such file"):
        read(tmp_path / "absent.c3d")


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    a = _trial()

    def boom(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(c3d_module.ezc3d.c3d, "write", boom)
    with pytest.raises(MocapkitError, match="cannot write C3D"):
        write(a, tmp_path / "out.c3d")
    assert list(tmp_path.iterdir()) == []


def test_never_overwrites_input(tmp_path):
    a = _trial()
    write(a, tmp_path / "in.trc")
    b = read(tmp_path / "in.trc")
    with pytest.raises(MocapkitError, match="overwrite the input"):
        write(b, tmp_path / "in.trc")


def test_pointcloud_sequence_trial_roundtrip():
    a = _trial()
    seq = PointCloudSequence.from_trial(a)
    assert len(seq.points) == int((~a.missing).sum())
    t = seq.to_trial()
    assert t.unlabeled.all()
    assert PointCloudSequence.from_trial(t).counts.tolist() == seq.counts.tolist()


def test_c3d_exact_zeros_are_missing_and_logged(tmp_path):
    import ezc3d

    a = _trial()
    write(a, tmp_path / "z.c3d")
    c = ezc3d.c3d(str(tmp_path / "z.c3d"))
    c["data"]["points"][:3, 2, 20:25] = 0.0  # an exporter's "missing" with a valid residual
    c.write(str(tmp_path / "zeros.c3d"))
    t = read(tmp_path / "zeros.c3d")
    assert t.missing[20:25, 2].all()
    assert t.log[-1]["params"]["zeros_as_missing"] == 5
    from mocapkit.io import read_c3d

    assert not read_c3d(tmp_path / "zeros.c3d", zeros_as_missing=False).missing[20:25, 2].any()
