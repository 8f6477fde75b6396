"""Validation: each error and warning names the offending line or marker."""

from __future__ import annotations

import pytest

from mocapkit.errors import InputFileError, MocapkitError
from mocapkit.template import Link, Marker, Template, read_template, validate_template


@pytest.mark.parametrize(
    "old, new, match",
    [
        # min greater than max
        (
            "2 1, 140.696518, 143.928329",
            "2 1, 150.0, 143.928329",
            r"line 15: .*link Head_LB-Head_LF: min 150 is greater than max",
        ),
        # an unknown marker in a link
        ("Link, 0, 0, 5 4,", "Link, 0, 0, 9 4,", r"line 22: link names marker number 9"),
        # duplicate names and numbers
        ("2, Head_LB,", "2, Head_LF,", r"line 8: .*marker 'Head_LF': duplicate marker name"),
        ("2, Head_LB,", "1, Head_LB,", r"line 8: marker number 1 is used twice"),
        # zero or negative length
        ("3 1, 115.642090", "3 1, 0.0", r"line 16: .*Head_RF-Head_LF: zero or negative length"),
        ("3 1, 115.642090", "3 1, -5.0", r"line 16: .*Head_RF-Head_LF: zero or negative length"),
    ],
)
def test_mars_errors_name_the_line(write, mars_text, old, new, match):
    assert old in mars_text
    with pytest.raises(MocapkitError, match=match):
        read_template(write("bad.mars", mars_text.replace(old, new, 1)))


def test_unknown_marker_in_a_toml_link(write):
    toml = """[[template]]
name = "t"
markers = ["a", "b"]
links = [{a = "a", b = "zz", min = 1.0, max = 2.0}]
"""
    with pytest.raises(MocapkitError, match=r"link a-zz: unknown marker 'zz'"):
        read_template(write("bad.toml", toml))


def test_disconnected_link_graph_is_a_warning():
    t = Template(
        "two",
        [Marker(n) for n in "abcdef"],
        [
            Link("a", "b", 1, 2),
            Link("b", "c", 1, 2),
            Link("a", "c", 1, 2),
            Link("d", "e", 1, 2),
            Link("e", "f", 1, 2),
            Link("d", "f", 1, 2),
        ],
    )
    (issue,) = validate_template(t)
    assert issue.severity == "warning" and "disconnected: 2 parts" in issue.message
    assert "a, b, c" in issue.message and "d, e, f" in issue.message


def test_marker_with_fewer_than_two_links_is_a_warning(data, write):
    text = "T 1 2 10 11\nT 2 3 10 11\nT 1 3 14 15\nT 3 4 9 9.5\n"
    (t,) = read_template(write("seed.txt", text))
    issues = validate_template(t)
    assert [i.where for i in issues] == ["marker 'T_4'"]
    assert "only 1 link(s)" in str(issues[0])


def test_self_link_and_duplicate_link():
    t = Template(
        "t",
        [Marker("a"), Marker("b")],
        [Link("a", "b", 1, 2), Link("b", "a", 1, 2), Link("a", "a", 1, 2)],
    )
    messages = [i.message for i in validate_template(t)]
    assert "duplicate link" in messages and "links a marker to itself" in messages


@pytest.mark.parametrize(
    "name, text, match",
    [
        ("m.mars", "garbage before\n[Markers]\n", r"line 1: text before the first \[Section\]"),
        (
            "m.mars",
            "[Markers]\nNumberOf=2\n1, a, 0, 0, 0.0, 0\n",
            r"line 2: .*NumberOf=2 but has 1",
        ),
        ("m.mars", "[Markers]\nNumberOf=x\n", r"line 2: .*NumberOf must be an integer"),
        ("m.mars", "[Linkages]\n", r"no \[Markers\] section"),
        (
            "m.mars",
            "[Markers]\n1, a, 0, 0, 0, 0\n2, b, 0, 0, 0, 0\n[Linkages]\nLink, 0, 0, 2 1, 5\n",
            r"line 5: a link row has 7 fields .* got 5",
        ),
        (
            "m.mars",
            "[Markers]\n1, a, 0, 0, 0, 0\n2, b, 0, 0, 0, 0\n[Linkages]\n"
            "Link, 0, 0, 2 1, five, 6, 0.15\n",
            r"line 5: MinLength must be a number",
        ),
        ("s.txt", "A 1 2 10 11\nA 1 x 10 11\n", r"line 2: marker numbers and lengths"),
        ("s.txt", "A 1 2\n", r"line 1: expected 'name i j min max'"),
        ("s.txt", "# only comments\n", r"no links"),
        ("t.toml", "[[template]\nname=", r"malformed TOML"),
        ("t.toml", "[[template]]\nmarkers = []\n", r"template 1: missing 'name'"),
        ("t.toml", 'format = "other"\n', r"not a mocapkit template"),
        ("x.vsk", "<KinematicModel><MarkerSet>", r"line 1: malformed XML"),
        ("x.vsk", "<Other/>", r"not a Vicon VSK"),
        (
            "x.vsk",
            '<KinematicModel><MarkerSet><Markers><Marker NAME="a"/></Markers><Sticks>'
            '<Stick MARKER1="a" MARKER2="q"/></Sticks></MarkerSet></KinematicModel>',
            r"names unknown marker 'q'",
        ),
        ("m.xml", "<OpenSimDocument><MarkerSet/></OpenSimDocument>", r"no <Marker> elements"),
    ],
)
def test_malformed_files_name_the_problem(write, name, text, match):
    with pytest.raises(InputFileError, match=match) as exc:
        read_template(write(name, text))
    assert name in str(exc.value)  # the message leads with the file


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(InputFileError, match="no such file"):
        read_template(tmp_path / "none.toml")
    with pytest.raises(InputFileError, match="is a folder"):
        read_template(tmp_path)


def test_absurd_sizes_and_tolerances_are_errors(tmp_path):
    from mocapkit.template.model import MAX_MARKERS

    big = Template("big", [Marker(f"m{k}") for k in range(MAX_MARKERS + 1)])
    assert [i.where for i in validate_template(big)] == ["markers"]
    box = Template(
        "box", [Marker("a"), Marker("b")], [Link("a", "b", 10.0, 11.0)], tolerance=float("inf")
    )
    assert any(i.where == "tolerance" for i in validate_template(box))
    path = tmp_path / "huge.txt"
    path.write_text("b 1 2 10 20\nb 2 5000 10 20\n")
    with pytest.raises(MocapkitError, match="line 2: marker number 5000"):
        read_template(path)
