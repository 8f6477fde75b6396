"""Shared XML helpers of the VSK, OpenSim and QTM readers."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from mocapkit.errors import InputFileError

MAX_XML_BYTES = 64 * 2**20  # marker-set files are kilobytes; refuse anything absurd


def parse_xml(path: Path, what: str) -> ET.Element:
    """The root element, or an :class:`InputFileError` naming the line of the fault."""
    if path.stat().st_size > MAX_XML_BYTES:
        raise InputFileError(f"{path.stat().st_size} bytes is too large for a {what}", path)
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        line = exc.position[0] if exc.position else "?"
        raise InputFileError(f"line {line}: malformed XML in a {what} ({exc})", path) from None


def local(tag: str) -> str:
    """A tag without its ``{namespace}``."""
    return tag.rsplit("}", 1)[-1]


def root_tag(path: Path) -> str:
    """The root element's name, reading only the start of the file."""
    try:
        for _, elem in ET.iterparse(path, events=("start",)):
            return local(elem.tag)
    except ET.ParseError:
        return ""
    return ""


def write_xml(root: ET.Element, path: Path) -> None:
    ET.indent(root, space="  ")
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)
