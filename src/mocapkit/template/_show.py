"""What ``mocapkit template show`` prints: markers, links with ranges, chains, segments (the
rigid groups, named where the file or the marker-set library names them), the tolerance in
force, validation findings and near-symmetries."""

from __future__ import annotations

from mocapkit.template._symmetry import find_symmetries
from mocapkit.template._validate import validate_template
from mocapkit.template.model import ABSOLUTE, MODEL, Template


def tolerance_text(t: Template) -> str:
    if t.tolerance_mode == ABSOLUTE:
        return (
            f"absolute: each link accepts [min - {t.tolerance:g}, max + {t.tolerance:g}] {t.units}"
        )
    return (
        f"relative (Cortex ExtraStretch): each link accepts [min x (1 - {t.tolerance:g}), "
        f"max x (1 + {t.tolerance:g})]"
    )


def segments(t: Template) -> list[dict]:
    """``[{"name", "markers"}]`` of each rigid group: its name from the file or the library
    (``extra["group_names"]``), else ``segment K``."""
    names = t.extra.get("group_names", [])
    names = names if isinstance(names, list) and len(names) == len(t.rigid_groups) else []
    return [
        {"name": str(names[k]) if names else f"segment {k + 1}", "markers": list(g)}
        for k, g in enumerate(t.rigid_groups)
    ]


def template_summary(t: Template, symmetries: list | None = None) -> dict:
    """A JSON-ready description of one template (``symmetries``: those already found)."""
    symmetries = find_symmetries(t) if symmetries is None else symmetries
    lo, hi = t.link_bounds()
    return {
        "name": t.name,
        "units": t.units,
        "n_markers": t.n_markers,
        "n_links": len(t.links),
        "tolerance": t.tolerance,
        "tolerance_mode": t.tolerance_mode,
        "markers": [
            {"name": m.name, "required": m.required, "links": len(t.neighbours(m.name))}
            for m in t.markers
        ],
        "links": [
            {
                "a": l.a,
                "b": l.b,
                "min": l.min,
                "max": l.max,
                "tolerance": t.tolerance if l.tolerance is None else l.tolerance,
                "accepts": [float(a), float(b)],
            }
            for l, a, b in zip(t.links, lo, hi, strict=True)
        ],
        "chains": t.chains,
        "rigid_groups": t.rigid_groups,
        "segments": segments(t),
        "marker_set": t.extra.get("marker_set"),
        "reference_pose": t.reference is not None,
        "reference_kind": None if t.reference is None else t.reference_pose,
        "posture": t.posture is not None,
        "issues": [
            {"severity": i.severity, "where": i.where, "message": i.message, "line": i.line}
            for i in validate_template(t)
        ],
        "symmetries": [s.to_dict() for s in symmetries],
    }


def format_template(t: Template) -> str:
    """A readable description of one template."""
    syms = find_symmetries(t)
    s = template_summary(t, syms)
    out = [
        f"template {t.name!r}: {t.n_markers} markers, {len(t.links)} links, units {t.units}",
        f"  tolerance {tolerance_text(t)}",
    ]
    out.append(
        "  markers: "
        + ", ".join(m["name"] + ("" if m["required"] else " (optional)") for m in s["markers"])
    )
    if t.links:
        out.append(f"  links{'':24s}{'min':>10s} {'max':>10s}  accepts")
        for l in s["links"]:
            pair = f"{l['a']}-{l['b']}"
            out.append(
                f"    {pair:28s}{l['min']:10.3f} {l['max']:10.3f}  "
                f"[{l['accepts'][0]:.3f}, {l['accepts'][1]:.3f}]"
            )
    for k, chain in enumerate(t.chains, start=1):
        out.append(f"  chain {k}: " + " - ".join(chain))
    if t.rigid_groups:
        where = f" (from marker set {t.extra['marker_set']})" if t.extra.get("marker_set") else ""
        out.append(f"  segments ({len(t.rigid_groups)}, rigid groups){where}:")
        out += [f"    {seg['name']}: " + ", ".join(seg["markers"]) for seg in segments(t)]
    if t.reference is not None:
        kind = "a skeleton's default pose" if t.reference_pose == MODEL else "measured"
        out.append(f"  reference pose: yes ({kind})")
    if t.posture is not None:
        out.append("  typical posture: yes (a motion's; labeling by pose may start from it)")
    for issue in validate_template(t):
        out.append(f"  {issue}")
    if syms:
        out.append(f"  near-symmetries ({len(syms)}): labels these links cannot tell apart")
        out += [f"    {sym.describe()}" for sym in syms]
    elif t.links:
        out.append("  near-symmetries: none")
    return "\n".join(out)
