"""Segments (rigid groups) and reference poses from every template format, the marker-set
library, and templates built from static trials."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mocapkit._geometry import rigid_align
from mocapkit.cli import main
from mocapkit.errors import MocapkitError
from mocapkit.io import read
from mocapkit.template import (
    apply_marker_set,
    build_template,
    get_marker_set,
    marker_sets,
    match_marker_set,
    read_template,
    write_template,
)
from mocapkit.template._build import is_static
from mocapkit.template._marker_sets import normalize
from mocapkit.template._show import format_template, template_summary
from mocapkit.trial import Trial

PIG_STATIC = "btkdata/Input/C3DSamples/PiG/PiG_Calibration-FlatFoot-Full.c3d"
PIG_WALK = "btkdata/Input/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d"

MARS = """[General Information]
Version=5
ProjectName=legs
[Markers]
Comment= Marker#, Name, Color, PhysicalColor, Size, Optional
NumberOf=6
1, A, 0, 0, 0.000000, 0
2, B, 1, 0, 0.000000, 0
3, C, 2, 0, 0.000000, 0
4, D, 3, 0, 0.000000, 0
5, E, 3, 0, 0.000000, 0
6, F, 3, 0, 0.000000, 0
[Linkages]
Comment= Name, LinkColor, LinkType, Marker1# Marker2#, MinLength, MaxLength, ExtraStretch
NumberOf=8
Link, 4, 0, 1 2, 100.000000, 101.000000, 0.150000
Link, 4, 0, 2 3, 100.000000, 101.000000, 0.150000
Link, 4, 0, 1 3, 141.000000, 142.000000, 0.150000
Link, 4, 0, 3 4, 150.000000, 250.000000, 0.150000
Link, 4, 0, 4 5, 80.000000, 81.000000, 0.200000
Link, 4, 0, 4 6, 50.000000, 51.000000, 0.150000
Link, 4, 0, 5 6, 60.000000, 61.000000, 0.150000
Link, 4, 0, 2 4, 180.000000, 280.000000, 0.150000
[Segments]
Comment= Segment#, Name, Parent, OriginMarker#, LongAxisMarker#
Comment= PlaneAxisMarker#, XRotationOffset, YRotationOffset, ZRotationOffset
Comment= Segment 0 represents the Root segment
NumberOf=2
1, Thigh, 0, 1, 2, 3, 0.000000, 0.000000, 0.000000
2, Shank, 1, 3, 4, 5, 0.000000, 0.000000, 0.000000
[ModelPose]
Comment= Marker#, X, Y, Z
NumberOf=6
1, 0.000000, 0.000000, 0.000000
2, 100.000000, 0.000000, 0.000000
3, 100.000000, 100.000000, 0.000000
4, 100.000000, 300.000000, 0.000000
5, 9999999, 9999999, 9999999
6, 150.000000, 300.000000, 0.000000
"""


# -- Cortex .mars ------------------------------------------------------------------------------
def test_mars_segments_and_model_pose(write):
    (t,) = read_template(write("legs.mars", MARS))
    # C defines both segments; its links to the thigh are the narrow ones. F is named by no
    # segment but has narrow links to two shank markers (D, E) and no wide one.
    assert t.rigid_groups == [["A", "B", "C"], ["D", "E", "F"]]
    assert t.extra["group_names"] == ["Thigh", "Shank"]
    assert t.reference.shape == (6, 3)
    assert t.reference[3].tolist() == [100.0, 300.0, 0.0]
    assert np.isnan(t.reference[4]).all()  # Cortex's 9999999: unknown
    assert t.tolerance == 0.15 and t.links[4].tolerance == 0.2  # ExtraStretch as before


def test_mars_pose_rows_by_name_bare_or_wrapped(write):
    by_name = MARS.split("[ModelPose]")[0] + "[ModelPose]\nNumberOf=2\nB, 1, 2, 3\nF, 4, 5, 6\n"
    (t,) = read_template(write("n.mars", by_name))
    assert t.reference[1].tolist() == [1, 2, 3] and t.reference[5].tolist() == [4, 5, 6]
    assert np.isnan(t.reference[0]).all()
    bare = MARS.split("[ModelPose]")[0] + "[ModelPose]\n1, 2, 3\n4, 5, 6\n"
    (t,) = read_template(write("b.mars", bare))
    assert t.reference[:2].tolist() == [[1, 2, 3], [4, 5, 6]]
    wrapped = MARS.replace(
        "1, Thigh, 0, 1, 2, 3, 0.000000, 0.000000, 0.000000",
        "1, Thigh, 0, 1, 2\n3, 0.000000, 0.000000, 0.000000",
    )
    wrapped = wrapped.replace(
        "2, Shank, 1, 3, 4, 5, 0.000000, 0.000000, 0.000000",
        "2, Shank, 1, 3, 4\n5, 0.000000, 0.000000, 0.000000",
    )
    (w,) = read_template(write("w.mars", wrapped))
    assert w.rigid_groups == [["A", "B", "C"], ["D", "E", "F"]]


def test_mars_bad_pose_row_names_the_line(write):
    bad = MARS.replace("2, 100.000000, 0.000000, 0.000000", "2, 100.0, oops, 0.0")
    with pytest.raises(MocapkitError, match=r"line \d+: a \[ModelPose\] coordinate"):
        read_template(write("bad.mars", bad))


def test_mars_round_trips_pose_and_segments(write, tmp_path):
    src = write("legs.mars", MARS)
    (t,) = read_template(src)
    write_template(t, tmp_path / "same.mars")
    assert (tmp_path / "same.mars").read_text() == MARS  # unchanged pose: the file's lines
    t.reference[0] = [1.5, 2.0, 3.0]
    write_template(t, tmp_path / "moved.mars")
    (back,) = read_template(tmp_path / "moved.mars")
    assert np.array_equal(back.reference, t.reference, equal_nan=True)
    assert back.rigid_groups == t.rigid_groups
    write_template(t, tmp_path / "t.toml")
    assert read_template(tmp_path / "t.toml") == [t]


def test_real_mars_without_segments(data):
    (box,) = read_template(data("libmocap/box.mars"))  # [Segments] NumberOf=0, no pose
    assert box.rigid_groups == [] and box.reference is None


# -- Vicon .vsk ------------------------------------------------------------------------------
VSK = """<?xml version="1.0"?>
<KinematicModel MODEL="two" VERSION="3.2">
  <Parameters><Parameter NAME="B_x" VALUE="10"/></Parameters>
  <Skeleton>
    <Segment NAME="A">
      <JointFree NAME="World_A" PRE-POSITION="100 0 0" PRE-ORIENTATION="0 0 0"/>
      <Segment NAME="B">
        <JointHinge NAME="A_B" PRE-POSITION="0 0 -400" PRE-ORIENTATION="0 0 1.5707963267948966"
                    INVERSE-POST-POSITION="0 0 0" INVERSE-POST-ORIENTATION="0 0 0"/>
      </Segment>
    </Segment>
  </Skeleton>
  <MarkerSet><Markers>
    <Marker NAME="a1" SEGMENT="A" POSITION="0 0 0"/>
    <Marker NAME="a2" SEGMENT="A" POSITION="0 50 0"/>
    <Marker NAME="b1" SEGMENT="B" POSITION="B_x 0 0"/>
    <Marker NAME="b2" SEGMENT="B" POSITION="0 0 -300"/>
  </Markers></MarkerSet>
</KinematicModel>
"""


def test_vsk_composes_the_chain(write):
    (t,) = read_template(write("two.vsk", VSK))
    assert t.rigid_groups == [["a1", "a2"], ["b1", "b2"]]
    # B = A shifted down 400 and turned 90 degrees about z: its x axis is A's y axis
    np.testing.assert_allclose(
        t.reference, [[100, 0, 0], [100, 50, 0], [100, 10, -400], [100, 0, -700]], atol=1e-9
    )


def test_vsk_plug_in_gait_reference_pose(data):
    (t,) = read_template(data("pycgm/SampleData/ROM/Sample_SM.vsk"))
    assert len(t.rigid_groups) == 9 and np.isfinite(t.reference).all()
    assert t.extra["group_names"][:3] == ["Pelvis", "Head", "Thorax"]
    trial = read(data("pycgm/SampleData/ROM/Sample_Static.c3d"))
    x = np.nanmedian(trial.positions[:, [trial.labels.index(n) for n in t.marker_names]], axis=0)
    for group in t.rigid_groups:  # each segment fits the subject (the thorax to 20 mm)
        k = [t.index(n) for n in group]
        if len(k) >= 3:
            r, p = rigid_align(t.reference[k], x[k])
            assert np.linalg.norm(t.reference[k] @ r.T + p - x[k], axis=1).max() < 25
    # the legs hang below the pelvis, the head above it
    z = t.reference[:, 2]
    assert z[t.index("LFHD")] > z[t.index("LASI")] > z[t.index("LKNE")] > z[t.index("LHEE")]
    assert t.reference[t.index("LASI"), 1] > 0 > t.reference[t.index("RASI"), 1]


def test_vsk3_reference_from_parameters_and_rotations(data):
    (t,) = read_template(data("vicon-vsk/example_datasets_foot_drop_subject.vsk"))
    assert len(t.rigid_groups) == 14 and np.isfinite(t.reference).all()
    seg = t.extra["vsk"]["segments"]

    def centre(name):
        return np.mean([t.reference[t.index(m)] for m in seg if seg[m] == name], axis=0)

    axis = centre("rearfoot_left") - centre("torso")
    along = {s: float((centre(s) - centre("torso")) @ axis) for s in set(seg.values())}
    for side in ("left", "right"):  # a T-pose body: torso, pelvis, thigh, shank, foot
        chain = ["torso", "Pelvis", f"Tigh_{side}", f"Shank_{side}", f"rearfoot_{side}"]
        assert [along[s] for s in chain] == sorted(along[s] for s in chain)
    for name in (
        "example_datasets_shoe_stepping_subject",
        "moca_pop_utils_test_data_test_nushu_wholefoot",
    ):
        (v,) = read_template(data(f"vicon-vsk/{name}.vsk"))
        assert len(v.rigid_groups) == 2 and np.isfinite(v.reference).all()


@pytest.mark.parametrize(
    "rel",
    [
        "pycgm/SampleData/ROM/Sample_SM.vsk",
        "pycgm/SampleData/Sample_2/RoboSM.vsk",
        "pycgm/SampleData/59993_Frame/59993_Frame_SM.vsk",
    ],
)
def test_every_pycgm_vsk_has_segments_and_pose(data, rel, tmp_path):
    (t,) = read_template(data(rel))
    assert len(t.rigid_groups) == 9 and t.reference.shape == (35, 3)
    assert np.isfinite(t.reference).all()
    write_template(t, tmp_path / "t.toml")
    assert read_template(tmp_path / "t.toml") == [t]


# -- OpenSim ---------------------------------------------------------------------------------
MARKERSET = """<?xml version="1.0"?>
<OpenSimDocument Version="40000"><MarkerSet name="ms"><objects>
  <Marker name="P1"><socket_parent_frame>/bodyset/pelvis</socket_parent_frame>
    <location>0.1 0 0</location></Marker>
  <Marker name="P2"><socket_parent_frame>/bodyset/pelvis</socket_parent_frame>
    <location>0 0 0.1</location></Marker>
  <Marker name="F1"><socket_parent_frame>/bodyset/femur</socket_parent_frame>
    <location>0 -0.2 0</location></Marker>
  <Marker name="F2"><socket_parent_frame>/bodyset/femur</socket_parent_frame>
    <location>0.05 -0.4 0</location></Marker>
</objects></MarkerSet></OpenSimDocument>
"""

OSIM4 = """<?xml version="1.0"?>
<OpenSimDocument Version="40000"><Model name="m">
  <BodySet><objects><Body name="pelvis"/><Body name="femur"/></objects></BodySet>
  <JointSet><objects>
    <FreeJoint name="ground_pelvis">
      <socket_parent_frame>ground_offset</socket_parent_frame>
      <socket_child_frame>pelvis_offset</socket_child_frame>
      <frames>
        <PhysicalOffsetFrame name="ground_offset"><socket_parent>/ground</socket_parent>
          <translation>0 1 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>
        <PhysicalOffsetFrame name="pelvis_offset"><socket_parent>/bodyset/pelvis</socket_parent>
          <translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>
      </frames>
    </FreeJoint>
    <CustomJoint name="hip">
      <socket_parent_frame>pelvis_offset</socket_parent_frame>
      <socket_child_frame>femur_offset</socket_child_frame>
      <coordinates><Coordinate name="hip_flexion"><default_value>1.5707963267948966</default_value>
      </Coordinate></coordinates>
      <SpatialTransform>
        <TransformAxis name="rotation1"><coordinates>hip_flexion</coordinates><axis>0 0 1</axis>
          <LinearFunction><coefficients>1 0</coefficients></LinearFunction></TransformAxis>
        <TransformAxis name="translation1"><coordinates></coordinates><axis>1 0 0</axis>
          <Constant><value>0</value></Constant></TransformAxis>
      </SpatialTransform>
      <frames>
        <PhysicalOffsetFrame name="pelvis_offset"><socket_parent>/bodyset/pelvis</socket_parent>
          <translation>0 -0.1 0.08</translation><orientation>0 0 0</orientation>
        </PhysicalOffsetFrame>
        <PhysicalOffsetFrame name="femur_offset"><socket_parent>/bodyset/femur</socket_parent>
          <translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>
      </frames>
    </CustomJoint>
  </objects></JointSet>
</Model></OpenSimDocument>
"""

OSIM3 = """<?xml version="1.0"?>
<OpenSimDocument Version="30000"><Model name="m"><BodySet><objects>
  <Body name="ground"/>
  <Body name="pelvis"><Joint><CustomJoint name="ground_pelvis">
    <parent_body>ground</parent_body><location_in_parent>0 1 0</location_in_parent>
    <orientation_in_parent>0 0 0</orientation_in_parent><location>0 0 0</location>
    <orientation>0 0 0</orientation></CustomJoint></Joint></Body>
  <Body name="femur"><Joint><CustomJoint name="hip">
    <parent_body>pelvis</parent_body><location_in_parent>0 -0.1 0.08</location_in_parent>
    <orientation_in_parent>0 0 1.5707963267948966</orientation_in_parent>
    <location>0 0 0</location><orientation>0 0 0</orientation></CustomJoint></Joint></Body>
</objects></BodySet></Model></OpenSimDocument>
"""


@pytest.mark.parametrize("model", [OSIM4, OSIM3], ids=["opensim4", "opensim3"])
def test_opensim_marker_set_with_model_beside_it(write, model):
    path = write("markers.xml", MARKERSET)
    (t,) = read_template(path)
    assert t.rigid_groups == [["P1", "P2"], ["F1", "F2"]] and t.reference is None
    write("model.osim", model)
    (t,) = read_template(path)
    assert t.extra["opensim"]["model"] == "model.osim"
    # femur turned 90 degrees about z at the hip (0, 0.9, 0.08) m: its -y axis is ground +x
    np.testing.assert_allclose(
        t.reference, [[100, 1000, 0], [0, 1000, 100], [200, 900, 80], [400, 950, 80]], atol=1e-6
    )


def test_real_opensim_marker_set(data):
    (t,) = read_template(data("auto-marker-label/data/MarkerSet.xml"))
    assert t.reference is None  # no .osim beside it
    assert len(t.rigid_groups) == 13  # 15 bodies, each hand holds one marker
    assert (
        dict(zip(t.extra["group_names"], map(len, t.rigid_groups), strict=True))["radius_r"] == 6
    )


# -- the seed's link tables ------------------------------------------------------------------
def test_seed_boards_are_rigid_segments(data, tmp_path):
    rel = "graph-matching-cortex/input/Cotex/8Board_marker_templates.txt"
    boards = read_template(data(rel))
    for b in boards:
        assert b.rigid_groups == [b.marker_names] and b.extra["group_names"] == [b.name]
    assert boards[0].marker_names == ["Board4_1_1", "Board4_1_2", "Board4_1_3", "Board4_1_4"]
    (human,) = read_template(data("graph-matching-cortex/input/Cotex/human46_links.txt"))
    assert human.rigid_groups == []  # its ranges vary: not one rigid body
    assert main(["template", "convert", str(data(rel)), str(tmp_path / "b.toml")]) == 0
    assert read_template(tmp_path / "b.toml") == boards  # names and segments kept
    write_template(read_template(tmp_path / "b.toml"), tmp_path / "b.txt")
    assert [b.marker_names for b in read_template(tmp_path / "b.txt")] == [
        b.marker_names for b in boards
    ]


def test_seed_table_synthetic(write):
    rigid = write("r.txt", "box 1 2 10 10\nbox 2 3 10 10.2\nbox 1 3 14 14\n")
    (t,) = read_template(rigid)
    assert t.rigid_groups == [["box_1", "box_2", "box_3"]]
    loose = write("l.txt", "arm 1 2 10 10\narm 2 3 100 180\n")
    assert read_template(loose)[0].rigid_groups == []
    split = write("s.txt", "two 1 2 10 10\ntwo 3 4 10 10\n")  # not connected: not one board
    assert read_template(split)[0].rigid_groups == []


# -- the marker-set library ------------------------------------------------------------------
def test_library_sets_are_well_formed():
    names = {ms.name for ms in marker_sets()}
    assert {
        "plug-in-gait-full",
        "plug-in-gait-lower",
        "cmu-41",
        "helen-hayes",
        "opensim-gait2354",
        "opensim-rajagopal",
        "ior",
        "cast-clusters",
    } <= names
    for ms in marker_sets():
        spellings = [
            n for seg in ms.segments for m in seg.markers for n in {normalize(n) for n in m}
        ]
        assert len(spellings) == len(set(spellings)), ms.name  # one segment per marker
        segs = {s.name for s in ms.segments}
        assert all(s.parent is None or s.parent in segs for s in ms.segments), ms.name
    assert len(get_marker_set("cmu-41").marker_names) == 41
    with pytest.raises(MocapkitError, match="no marker set"):
        get_marker_set("nope")


def test_match_strips_prefixes_and_case():
    cmu = get_marker_set("cmu-41").marker_names
    ms, share = match_marker_set([f"Takeo:{n.lower()}" for n in cmu])
    assert ms.name == "cmu-41" and share == 1.0
    lower = ["LASI", "RASI", "LPSI", "RPSI", "LTHI", "LKNE", "LTIB", "LANK", "LHEE", "LTOE"]
    assert match_marker_set(lower)[0].name == "plug-in-gait-lower"  # the smaller full cover
    assert match_marker_set(lower + ["LFHD", "RFHD", "C7", "CLAV"])[0].name == "plug-in-gait-full"
    assert (
        match_marker_set(["R.ASIS", "L_ASIS", "v.sacral", "R.Thigh", "R.Knee"])[0].name
        == "helen-hayes"
    )
    assert match_marker_set(["S0M0", "S0M1", "S1M0"]) == (None, 0.0)
    assert match_marker_set(["LASI", "RASI", "x1", "x2", "x3"])[0] is None  # 40 % only


def test_apply_marker_set(make_trial):
    names = ["LASI", "RASI", "LPSI", "RPSI", "LTHI", "LKNE", "LTIB", "LHEE"]
    x = make_trial(n_frames=60, n_segments=2).positions[:, :8]
    (t,) = build_template(Trial(x, names, rate=100.0, units="mm"))
    out = apply_marker_set(t)
    assert out.rigid_groups == [["LASI", "RASI", "LPSI", "RPSI"], ["LTHI", "LKNE"]]
    assert out.extra["group_names"] == ["pelvis", "left_thigh"]  # LTIB, LHEE alone: no group
    assert out.extra["marker_set"] == "plug-in-gait-lower"
    assert t.extra.get("marker_set") is None  # a copy
    assert apply_marker_set(t, "cmu-41").rigid_groups == [["LTHI", "LKNE"]]
    (s,) = build_template(make_trial(n_frames=60, n_segments=2))
    assert apply_marker_set(s) == s  # no set matches: unchanged


# -- building from a static trial ------------------------------------------------------------
def _static(names, seed=0, noise=0.3):
    rng = np.random.default_rng(seed)
    base = rng.uniform(-300, 300, (len(names), 3)) + [0, 0, 900]
    x = base + rng.normal(0, noise, (200, len(names), 3))
    return Trial(x, names, rate=100.0, units="mm")


def test_static_detection(make_trial):
    assert is_static(_static([f"m{k}" for k in range(10)]).positions)
    assert not is_static(make_trial(n_frames=50).positions)
    assert is_static(_static([f"m{k}" for k in range(10)]).positions / 1000, "m")
    walk = make_trial(n_frames=300)
    (t,) = build_template(walk)
    assert t.extra["built"]["params"]["static"] is False
    assert t.extra["built"]["params"]["segments"] == "learned" and len(t.rigid_groups) == 5


def test_static_synthetic_takes_library_segments_or_none():
    pig = get_marker_set("plug-in-gait-lower").marker_names
    pig.remove("SACR")
    (t,) = build_template(_static(pig))
    assert t.extra["built"]["params"]["static"] is True
    assert t.extra["marker_set"] == "plug-in-gait-lower"
    assert t.rigid_groups[0] == ["LASI", "RASI", "LPSI", "RPSI"]
    assert max(map(len, t.rigid_groups)) == 4 and t.links  # links still learned
    (u,) = build_template(_static([f"m{k}" for k in range(12)]))
    assert u.rigid_groups == [] and u.extra["built"]["params"]["segments"] == "none"


def test_static_plug_in_gait_calibration(data, tmp_path):
    trial = read(data(PIG_STATIC))
    (t,) = build_template(trial)
    assert t.n_markers == 35 and t.extra["built"]["params"]["static"] is True
    assert t.extra["marker_set"] == "plug-in-gait-full"
    assert max(map(len, t.rigid_groups)) == 5  # no 26-marker "rigid group"
    named = dict(zip(t.extra["group_names"], t.rigid_groups, strict=True))
    assert named == {
        "pelvis": ["LASI", "RASI", "LPSI", "RPSI"],
        "thorax": ["C7", "T10", "CLAV", "STRN", "RBAK"],
        "head": ["LFHD", "RFHD", "LBHD", "RBHD"],
        "left_forearm": ["LWRA", "LWRB"],
        "right_forearm": ["RWRA", "RWRB"],
        "left_thigh": ["LTHI", "LKNE"],
        "right_thigh": ["RTHI", "RKNE"],
        "left_shank": ["LTIB", "LANK"],
        "right_shank": ["RTIB", "RANK"],
        "left_foot": ["LHEE", "LTOE"],
        "right_foot": ["RHEE", "RTOE"],
    }
    write_template(t, tmp_path / "static.toml")
    (back,) = read_template(tmp_path / "static.toml")
    assert back == t and template_summary(back)["segments"][0] == {
        "name": "pelvis",
        "markers": ["LASI", "RASI", "LPSI", "RPSI"],
    }
    (walk,) = build_template(read(data(PIG_WALK)))  # a motion trial still learns them
    assert walk.extra["built"]["params"]["segments"] == "learned"
    assert "marker_set" not in walk.extra


def test_static_trials_of_the_transfer_protocol(data):
    for rel, expect in [
        ("btkdata/Input/C3DSamples/PiG/PiG_Calibration3_FF.c3d", "plug-in-gait-lower"),
        ("opensim-models/Pipelines/Gait2354_Simbody/subject01_static.trc", "opensim-gait2354"),
        ("opensim-models/Pipelines/Rajagopal/ExpData/static_walk_1.trc", "opensim-rajagopal"),
        ("btkdata/Input/C3DSamples/others/FunctionalStatic.c3d", "cast-clusters"),
        ("btkdata/Input/TRCSamples/SprintCalib.trc", None),
    ]:
        (t, *_) = build_template(read(data(rel)))
        assert t.extra["built"]["params"]["static"] is True, rel
        assert t.extra.get("marker_set") == expect, rel
    for rel in (
        PIG_WALK,
        "btkdata/Input/TRCSamples/SprintMotion.trc",
        "btkdata/Input/C3DSamples/others/FunctionalLHip.c3d",
    ):
        assert not is_static(read(data(rel)).positions), rel


def test_cmu_41_match(data):
    trial = read(data("mocaprecovery/data/135_02.c3d"))
    ms, share = match_marker_set(trial.labels)
    assert ms.name == "cmu-41" and share == 1.0
    (t,) = build_template(trial)
    out = apply_marker_set(t)
    named = dict(zip(out.extra["group_names"], out.rigid_groups, strict=True))
    assert named["pelvis"] == ["LFWT", "RFWT", "LBWT", "RBWT"]
    assert named["left_foot"] == ["LHEE", "LTOE", "LMT5"]
    assert sum(map(len, out.rigid_groups)) == 41 - 4  # SHO and FIN alone on their segment


# -- template show ---------------------------------------------------------------------------
def test_show_prints_segments(write, capsys):
    path = write("legs.mars", MARS)
    (t,) = read_template(path)
    text = format_template(t)
    assert "segments (2, rigid groups):" in text and "    Thigh: A, B, C" in text
    assert main(["template", "show", str(path), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)["templates"][0]
    assert shown["segments"] == [
        {"name": "Thigh", "markers": ["A", "B", "C"]},
        {"name": "Shank", "markers": ["D", "E", "F"]},
    ]
    assert shown["reference_pose"] is True


def test_build_cli_reports_library_segments(data, tmp_path, capsys):
    out, report = tmp_path / "static.toml", tmp_path / "r.json"
    assert (
        main(["template", "build", str(data(PIG_STATIC)), "-o", str(out), "--report", str(report)])
        == 0
    )
    assert "11 segments from marker set plug-in-gait-full" in capsys.readouterr().err
    seg = json.loads(report.read_text())["templates"][0]["segments"]
    assert seg == {
        "from": "library",
        "static": True,
        "marker_set": "plug-in-gait-full",
        "count": 11,
    }
    assert main(["template", "show", str(out)]) == 0
    assert "    left_thigh: LTHI, LKNE" in capsys.readouterr().out
