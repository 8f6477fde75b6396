"""Fixtures of the template tests: small template files written on the fly."""

from __future__ import annotations

import pytest

MARS = """[General Information]\r
Version=5\r
ProjectName=head\r
[Markers]\r
Comment= Marker#, Name, Color, PhysicalColor, Size, Optional\r
NumberOf=5\r
1, Head_LF, 0, 0, 0.000000, 0\r
2, Head_LB, 1, 0, 0.000000, 0\r
3, Head_RF, 2, 0, 0.000000, 0\r
4, Head_RB, 3, 0, 0.000000, 1\r
5, Head_Top, 4, 0, 0.000000, 0\r
[Linkages]\r
Comment= Name, LinkColor, LinkType, Marker1# Marker2#, MinLength, MaxLength, ExtraStretch\r
NumberOf=8\r
Link, 0, 0, 2 1, 140.696518, 143.928329, 0.150000, 0\r
Link, 0, 0, 3 1, 115.642090, 119.331139, 0.150000, 0\r
Link, 0, 0, 4 2, 146.049789, 150.671249, 0.150000, 0\r
Link, 0, 0, 4 3, 165.742493, 170.585114, 0.150000, 0\r
Link, 0, 0, 5 1, 106.658913, 110.201050, 0.200000, 0\r
Link, 0, 0, 5 2, 143.603760, 147.256042, 0.150000, 0\r
Link, 0, 0, 5 3, 110.913986, 114.186765, 0.150000, 0\r
Link, 0, 0, 5 4, 153.373093, 158.127029, 0.150000, 0\r
[Personal Info]\r
Name=Somebody\r
Height=1712.000000\r
"""


@pytest.fixture
def mars_text() -> str:
    """The seed paper's Figs. 3-4 head template as a Cortex 5 file (8-field link rows)."""
    return MARS


@pytest.fixture
def write(tmp_path):
    """``write("name.mars", text)`` puts a file in a temporary folder and returns its path."""

    def _write(name: str, text: str):
        path = tmp_path / name
        path.write_text(text, newline="")
        return path

    return _write
