"""mocapkit's native template format: TOML that round-trips the whole model.

::

    format = "mocapkit-template"
    version = 1

    [[template]]
    name = "box"
    units = "mm"
    tolerance = 1.0
    tolerance_mode = "absolute"
    markers = [{name = "box1", required = true}, ...]
    links = [{a = "box1", b = "box2", min = 197.2, max = 197.7}, ...]
    chains = [["box1", "box2"]]
    rigid_groups = [["box1", "box2", "box3", "box4"]]
    reference = [[x, y, z], ...]      # nan where unknown
    reference_pose = "measured"       # or "model": a skeleton's default pose (.vsk)
    posture = [[x, y, z], ...]        # a motion's typical posture (optional)
    [template.extra]                  # format-specific content kept verbatim
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from mocapkit.errors import InputFileError, MocapkitError
from mocapkit.template.model import ABSOLUTE, MEASURED, Link, Marker, Template

FORMAT = "mocapkit-template"
VERSION = 1
MAX_DEPTH = 64  # a template nests a few levels; deeper is no template (and recurses later)


def _depth(value, limit: int = MAX_DEPTH + 1) -> int:
    """Nesting depth of TOML values, counted up to ``limit`` without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        v, d = stack.pop()
        deepest = max(deepest, d)
        if d >= limit:
            return d
        if isinstance(v, dict):
            stack += [(x, d + 1) for x in v.values()]
        elif isinstance(v, list):
            stack += [(x, d + 1) for x in v]
    return deepest


def _plain(value):
    """``extra`` content as TOML values (TOML has no null and no tuples)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def template_to_dict(t: Template) -> dict:
    """One template as plain TOML-ready values."""
    out = {
        "name": t.name,
        "units": t.units,
        "tolerance": float(t.tolerance),
        "tolerance_mode": t.tolerance_mode,
        "markers": [{"name": m.name, "required": m.required} for m in t.markers],
        "links": [],
        "chains": [list(c) for c in t.chains],
        "rigid_groups": [list(g) for g in t.rigid_groups],
    }
    for l in t.links:
        row = {"a": l.a, "b": l.b, "min": float(l.min), "max": float(l.max)}
        if l.tolerance is not None:
            row["tolerance"] = float(l.tolerance)
        out["links"].append(row)
    if t.reference is not None:
        out["reference"] = t.reference.tolist()
        out["reference_pose"] = t.reference_pose
    if t.posture is not None:
        out["posture"] = t.posture.tolist()
    if t.extra:
        out["extra"] = _plain(t.extra)
    return out


def templates_toml(templates: list[Template]) -> str:
    """The native TOML text of ``templates`` (what :func:`write_toml` writes)."""
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "template": [template_to_dict(t) for t in templates],
    }
    return tomli_w.dumps(doc)


def write_toml(templates: list[Template], path: Path) -> None:
    path.write_text(templates_toml(templates))


def _get(table: dict, key: str, kind, where: str, path: Path, default=None):
    value = table.get(key, default)
    if value is None:
        raise InputFileError(f"{where}: missing {key!r}", path)
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        what = {bool: "true or false", str: "text", list: "a list"}.get(kind, "a number")
        raise InputFileError(f"{where}: {key!r} must be {what}, got {value!r}", path)
    return value


def _template(table: dict, k: int, path: Path) -> Template:
    where = f"template {k + 1}"
    if not isinstance(table, dict):
        raise InputFileError(f"{where} is not a table", path)
    name = _get(table, "name", str, where, path)
    where = f"template {name!r}"
    markers = []
    for j, m in enumerate(_get(table, "markers", list, where, path)):
        if isinstance(m, str):  # a bare name is a required marker
            m = {"name": m}
        if not isinstance(m, dict):
            raise InputFileError(f"{where}, marker {j + 1}: expected a table or a name", path)
        at = f"{where}, marker {j + 1}"
        markers.append(
            Marker(_get(m, "name", str, at, path), _get(m, "required", bool, at, path, True))
        )
    links = []
    for j, l in enumerate(_get(table, "links", list, where, path, [])):
        at = f"{where}, link {j + 1}"
        if not isinstance(l, dict):
            raise InputFileError(f"{at}: expected a table", path)
        tol = l.get("tolerance")
        if tol is not None:
            tol = _get(l, "tolerance", int | float, at, path)
        links.append(
            Link(
                _get(l, "a", str, at, path),
                _get(l, "b", str, at, path),
                float(_get(l, "min", int | float, at, path)),
                float(_get(l, "max", int | float, at, path)),
                None if tol is None else float(tol),
            )
        )
    ref = table.get("reference")
    try:
        return Template(
            name,
            markers,
            links,
            tolerance=float(_get(table, "tolerance", int | float, where, path, 0.0)),
            tolerance_mode=table.get("tolerance_mode", ABSOLUTE),
            chains=[list(c) for c in table.get("chains", [])],
            rigid_groups=[list(g) for g in table.get("rigid_groups", [])],
            reference=_pose(ref),
            reference_pose=str(table.get("reference_pose", MEASURED)),
            posture=_pose(table.get("posture")),
            units=str(table.get("units", "mm")),
            extra=table.get("extra", {}),
            origin=str(path),
        )
    except MocapkitError as exc:  # the model's own message already names the template
        raise InputFileError(exc.reason, path) from None
    except (TypeError, ValueError) as exc:
        raise InputFileError(f"{where}: {exc}", path) from None


def read_toml(path: Path) -> list[Template]:
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(f"malformed TOML: {exc}", path) from None
    except UnicodeDecodeError:
        raise InputFileError("not a text file", path) from None
    except RecursionError:
        raise InputFileError("malformed TOML: arrays or tables nested too deeply", path) from None
    if _depth(doc) > MAX_DEPTH:
        raise InputFileError(f"malformed TOML: values nested more than {MAX_DEPTH} deep", path)
    if doc.get("format", FORMAT) != FORMAT:
        raise InputFileError(f"not a mocapkit template (format = {doc.get('format')!r})", path)
    version = doc.get("version", VERSION)
    if not isinstance(version, int) or isinstance(version, bool):
        raise InputFileError(f"'version' must be an integer, got {version!r}", path)
    if version > VERSION:
        raise InputFileError(
            f"template format version {doc['version']} is newer than this "
            f"mocapkit reads ({VERSION})",
            path,
        )
    tables = doc.get("template")
    if not isinstance(tables, list) or not tables:
        raise InputFileError("no [[template]] tables", path)
    return [_template(t, k, path) for k, t in enumerate(tables)]


def _pose(rows) -> np.ndarray | None:
    """An (M, 3) pose from TOML rows ("nan" where unknown), None for none."""
    return None if rows is None else np.array(rows, dtype=np.float64)
