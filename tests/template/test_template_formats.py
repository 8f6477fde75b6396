"""Template files: every format reads, .mars and TOML round-trip, real files all load."""

from __future__ import annotations

import numpy as np
import pytest

from mocapkit.errors import MocapkitError
from mocapkit.template import (
    RELATIVE,
    Link,
    Marker,
    Template,
    read_template,
    validate_template,
    write_template,
)

REAL_TEMPLATES = [
    "libmocap/box.mars",
    "pycgm/SampleData/ROM/Sample_SM.vsk",
    "pycgm/SampleData/Sample_2/RoboSM.vsk",
    "pycgm/SampleData/59993_Frame/59993_Frame_SM.vsk",
    "vicon-vsk/example_datasets_foot_drop_subject.vsk",
    "vicon-vsk/example_datasets_shoe_stepping_subject.vsk",
    "vicon-vsk/moca_pop_utils_test_data_test_nushu_wholefoot.vsk",
    "auto-marker-label/data/MarkerSet.xml",
    "graph-matching-cortex/input/Cotex/8Board_marker_templates.txt",
    "graph-matching-cortex/input/Cotex/human46_links.txt",
    "mocaprecovery/data/03_rolling.txt",
]


def small_template() -> Template:
    return Template(
        "tri",
        [Marker("a"), Marker("b", required=False), Marker("c"), Marker("d")],
        [
            Link("a", "b", 10.0, 11.0),
            Link("b", "c", 20.0, 21.5, tolerance=0.5),
            Link("a", "c", 25.0, 26.0),
            Link("c", "d", 5.0, 6.0),
            Link("a", "d", 24.0, 27.0),
        ],
        tolerance=2.0,
        chains=[["a", "b", "c"]],
        rigid_groups=[["a", "b", "c"]],
        reference=np.array([[0, 0, 0], [10.5, 0, 0], [np.nan, np.nan, np.nan], [1, 2, 3.0]]),
        extra={"note": "kept", "nested": {"k": [1, 2]}},
    )


def test_mars_cortex5_reads_stretch_as_relative_tolerance(write, mars_text):
    (t,) = read_template(write("head.mars", mars_text))
    assert t.name == "head" and t.marker_names[0] == "Head_LF"
    assert t.tolerance_mode == RELATIVE and t.tolerance == pytest.approx(0.15)
    assert [m.required for m in t.markers] == [True, True, True, False, True]
    assert t.links[0].a == "Head_LB" and t.links[0].b == "Head_LF"
    assert t.links[4].tolerance == pytest.approx(0.2)  # its own ExtraStretch
    lo, hi = t.link_bounds()
    assert lo[0] == pytest.approx(140.696518 * 0.85) and hi[4] == pytest.approx(110.20105 * 1.2)


def test_mars_round_trip_keeps_unused_sections_and_bytes(write, mars_text, tmp_path):
    src = write("head.mars", mars_text)
    (t,) = read_template(src)
    out = tmp_path / "again.mars"
    write_template(t, out)
    assert read_template(out) == [t]
    assert out.read_bytes() == src.read_bytes()  # 8th field, CRLF, [Personal Info] intact


def test_mars_real_file_rewrites_identically(data, tmp_path):
    src = data("libmocap/box.mars")
    (t,) = read_template(src)
    assert t.n_markers == 4 and len(t.links) == 5 and t.tolerance == pytest.approx(0.15)
    write_template(t, tmp_path / "box.mars")
    assert (tmp_path / "box.mars").read_bytes() == src.read_bytes()
    assert "VirtualMarkers" in [s["name"] for s in t.extra["mars"]["sections"]]


def test_mars_written_from_absolute_template_covers_its_ranges(tmp_path):
    t = small_template()
    write_template(t, tmp_path / "t.mars")
    (back,) = read_template(tmp_path / "t.mars")
    lo, hi = t.link_bounds()
    lo2, hi2 = back.link_bounds()
    assert (lo2 <= lo + 1e-6).all() and (hi2 >= hi - 1e-6).all()
    assert [m.required for m in back.markers] == [m.required for m in t.markers]


def test_toml_round_trips_the_whole_model(tmp_path):
    t = small_template()
    write_template([t, t.with_tolerance(0.1, RELATIVE)], tmp_path / "t.toml")
    back = read_template(tmp_path / "t.toml")
    assert back[0] == t and back[1] == t.with_tolerance(0.1, RELATIVE)
    assert np.isnan(back[0].reference[2]).all()
    assert back[0] != t.with_tolerance(3.0)  # equality does look at the model


def test_toml_round_trip_of_real_templates(data, tmp_path):
    for rel in (
        "libmocap/box.mars",
        "pycgm/SampleData/ROM/Sample_SM.vsk",
        "graph-matching-cortex/input/Cotex/8Board_marker_templates.txt",
    ):
        ts = read_template(data(rel))
        write_template(ts, tmp_path / "x.toml")
        assert read_template(tmp_path / "x.toml") == ts
    # and the .mars survives a trip through TOML with its unused sections
    (box,) = read_template(data("libmocap/box.mars"))
    write_template(box, tmp_path / "box.toml")
    write_template(read_template(tmp_path / "box.toml"), tmp_path / "box.mars")
    assert (tmp_path / "box.mars").read_bytes() == data("libmocap/box.mars").read_bytes()


@pytest.mark.parametrize("rel", REAL_TEMPLATES)
def test_every_real_template_file_loads(data, rel):
    templates = read_template(data(rel))
    assert templates and all(t.n_markers >= 4 for t in templates)
    for t in templates:  # no errors; warnings are allowed
        assert all(i.severity == "warning" for i in validate_template(t))


def test_seed_tables(data):
    boards = read_template(data("graph-matching-cortex/input/Cotex/8Board_marker_templates.txt"))
    assert [b.name for b in boards][:2] == ["Board4_1", "Board4_2"]
    assert sum(b.n_markers for b in boards) == 36
    (human,) = read_template(data("graph-matching-cortex/input/Cotex/human46_links.txt"))
    assert human.n_markers == 46 and len(human.links) == 92 and human.tolerance == 3.0


def test_vsk_sticks_segments_and_lengths(data):
    (t,) = read_template(data("pycgm/SampleData/ROM/Sample_SM.vsk"))
    assert t.n_markers == 35 and "RBAK" in t.marker_names
    by_pair = {l.pair: l for l in t.links}
    head = by_pair[frozenset(("LFHD", "RFHD"))]  # both on Head: 2 x 70.3721 apart
    assert head.min == head.max == pytest.approx(2 * 70.3721, abs=1e-3)
    assert ["LASI", "LTHI"] in t.extra["vsk"]["unmeasured"]  # across the hip
    assert ["LFHD", "RFHD", "LBHD", "RBHD"] in t.rigid_groups
    assert any(c[:2] == ["LTHI", "LKNE"] or "LKNE" in c for c in t.chains)
    (v3,) = read_template(data("vicon-vsk/example_datasets_shoe_stepping_subject.vsk"))
    assert v3.n_markers == 20 and len(v3.links) == 34  # VSK 3 positions from parameters
    assert not v3.markers[3].required  # STATUS="optional"


def test_opensim_and_qtm_names(data):
    (osim,) = read_template(data("auto-marker-label/data/MarkerSet.xml"))
    assert osim.n_markers == 62 and not osim.links
    assert osim.rigid_groups[0] == ["FHD", "RHD", "BHD", "LHD"]  # the head body
    (qtm,) = read_template(data("mocaprecovery/data/03_rolling.txt"))
    assert qtm.n_markers == 68 and qtm.marker_names[0] == "LRFHD"


def test_vsk_and_opensim_writers_round_trip_names_and_groups(tmp_path):
    t = small_template()
    t.reference[2] = [0.0, 20.0, 0.0]
    write_template(t, tmp_path / "t.vsk")
    (v,) = read_template(tmp_path / "t.vsk")
    assert v.marker_names == t.marker_names and v.rigid_groups == t.rigid_groups
    ab = next(l for l in v.links if l.pair == frozenset("ab"))
    assert ab.min == pytest.approx(10.5)  # from the reference pose, within one segment
    write_template(t, tmp_path / "t.xml")
    (o,) = read_template(tmp_path / "t.xml")
    assert o.marker_names == t.marker_names and o.rigid_groups == t.rigid_groups
    write_template(t, tmp_path / "t.txt")
    (s,) = read_template(tmp_path / "t.txt")
    assert [(l.min, l.max) for l in s.links] == [(l.min, l.max) for l in t.links]


def test_writer_refuses_what_a_format_cannot_hold(tmp_path):
    t = small_template()
    with pytest.raises(MocapkitError, match="one marker set"):
        write_template([t, t], tmp_path / "two.mars")
    with pytest.raises(MocapkitError, match="unknown template type"):
        write_template(t, tmp_path / "t.json")
    with pytest.raises(MocapkitError, match="unknown template type"):
        read_template(tmp_path / "t.json") if (tmp_path / "t.json").write_text("{}") else None
    assert not list(tmp_path.glob(".*.tmp"))  # atomic: nothing left behind


def test_a_vsk_reference_is_a_model_pose_and_toml_keeps_it(data, tmp_path):
    """A .vsk's reference is its skeleton at zero ("model"), not a pose the subject took;
    the native TOML keeps the kind, and an unknown kind is refused."""
    from mocapkit.template import read_template, write_template
    from mocapkit.template.model import MODEL, Template

    t = read_template(data("pycgm/SampleData/ROM/Sample_SM.vsk"))[0]
    assert t.reference_pose == MODEL
    path = tmp_path / "vsk.toml"
    write_template([t], path)
    assert read_template(path)[0].reference_pose == MODEL
    from mocapkit.template._show import format_template, template_summary

    assert "reference pose: yes (a skeleton's default pose)" in format_template(t)
    assert template_summary(t)["reference_kind"] == MODEL
    with pytest.raises(MocapkitError, match="reference_pose"):
        Template("x", t.markers, reference_pose="guessed")
