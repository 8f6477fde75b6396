"""Template files, chosen by suffix (and, for ``.txt``/``.xml``, by content).

==========  ==================================================  =====  =====
suffix      format                                              read   write
==========  ==================================================  =====  =====
``.toml``   mocapkit's native format (the whole model)          yes    yes
``.mars``   Motion Analysis Cortex marker set                   yes    yes
``.vsk``    Vicon subject skeleton                              yes    yes
``.xml``    OpenSim ``MarkerSet`` (or a QTM label list)         yes    yes
``.txt``    the seed's link tables (or a QTM label list)        yes    yes
==========  ==================================================  =====  =====
"""

from __future__ import annotations

import os
from pathlib import Path

from mocapkit.errors import InputFileError, MocapkitError
from mocapkit.template._mars import read_mars, write_mars
from mocapkit.template._names import read_opensim, read_qtm_labels, write_opensim
from mocapkit.template._seed import read_seed_links, write_seed_links
from mocapkit.template._toml import read_toml, write_toml
from mocapkit.template._validate import check_template
from mocapkit.template._vsk import read_vsk, write_vsk
from mocapkit.template._xml import root_tag
from mocapkit.template.model import Template

SUFFIXES = (".toml", ".mars", ".vsk", ".xml", ".txt")


def _looks_like_xml(path: Path) -> bool:
    with open(path, "rb") as f:
        return f.read(256).lstrip().startswith(b"<")


def _check_seed_numbering(template: Template, path: Path) -> None:
    """A seed link table makes one marker per number up to the largest; a number far past
    the others (a typo, 1 -> 1000) would make a template of mostly unlinked markers that
    takes seconds per frame to match. Refuse it, naming the line."""
    linked = {name for l in template.links for name in (l.a, l.b)}
    unlinked = template.n_markers - len(linked)
    if unlinked <= max(8, len(linked)):
        return
    last = template.markers[-1].name
    line = next(
        (l.line for l in template.links if last in (l.a, l.b) and getattr(l, "line", None)), None
    )
    where = f"line {line}: " if line else ""
    raise InputFileError(
        f"{where}marker number {template.n_markers} of template "
        f"{template.name!r} leaves {unlinked} of its {template.n_markers} "
        "markers in no link; is it a typo?",
        path,
    )


def read_template(path: str | os.PathLike, *, validate: bool = True) -> list[Template]:
    """Read every template of a file.

    Parameters
    ----------
    path : str or path-like
        ``.toml``, ``.mars``, ``.vsk``, ``.xml`` (OpenSim MarkerSet or QTM label list) or
        ``.txt`` (seed link table or QTM label list).
    validate : bool
        Raise :class:`~mocapkit.MocapkitError` on errors (min > max, unknown or duplicate
        names, non-positive lengths). Warnings are for :func:`validate_template`.

    Returns
    -------
    list of Template
    """
    path = Path(path)
    if not path.exists():
        raise InputFileError("no such file", path)
    if path.is_dir():
        raise InputFileError("is a folder, not a template file", path)
    if path.stat().st_size == 0:
        raise InputFileError("empty file, not a template", path)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        templates = read_toml(path)
    elif suffix == ".mars":
        templates = read_mars(path)
    elif suffix == ".vsk":
        templates = read_vsk(path)
    elif suffix == ".xml" or (suffix == ".txt" and _looks_like_xml(path)):
        tag = root_tag(path)
        templates = (
            read_qtm_labels(path) if tag.startswith("QTM_Label_List") else read_opensim(path)
        )
    elif suffix == ".txt":
        templates = read_seed_links(path)
        for t in templates:
            _check_seed_numbering(t, path)
    else:
        raise InputFileError(
            f"unknown template type {path.suffix!r} (use {', '.join(SUFFIXES)})", path
        )
    if validate:
        for t in templates:
            check_template(t, path)
    return templates


def write_template(templates: Template | list[Template], path: str | os.PathLike) -> None:
    """Write templates to a file chosen by suffix, atomically.

    Only ``.toml`` keeps everything; ``.mars``, ``.vsk`` and ``.xml`` hold one template, and
    ``.txt`` (the seed's table) keeps links and lengths only.
    """
    from mocapkit.io import atomic_path

    path = Path(path)
    templates = [templates] if isinstance(templates, Template) else list(templates)
    if not templates:
        raise MocapkitError("no templates to write", path)
    writer = {
        ".toml": write_toml,
        ".mars": write_mars,
        ".vsk": write_vsk,
        ".xml": write_opensim,
        ".txt": write_seed_links,
    }.get(path.suffix.lower())
    if writer is None:
        raise MocapkitError(
            f"unknown template type {path.suffix!r} (use {', '.join(SUFFIXES)})", path
        )
    for t in templates:
        check_template(t, path)
    if any(
        Path(t.origin).resolve() == path.resolve()
        for t in templates
        if t.origin and Path(t.origin).exists() and path.exists()
    ):
        raise MocapkitError("refusing to overwrite the input file; choose another output", path)
    with atomic_path(path) as tmp:
        writer(templates, tmp)


def link_pairs(template: Template) -> list[tuple[str, str]]:
    """Every marker pair a file asks to link: its links, then pairs it names without a
    length (VSK sticks across a joint)."""
    pairs = [(l.a, l.b) for l in template.links]
    pairs += [tuple(p) for p in template.extra.get("vsk", {}).get("unmeasured", [])]
    return list(dict.fromkeys(pairs))
