"""A corpus of damaged inputs made from the real captures of ``../shared/data``, one or more
cases per failure class of issue 13, and the commands each case is run through.

``build_corpus(folder)`` writes the files and returns the cases; files of ``../shared/data``
(tests/_data.py: registered with their sha256, a changed one fails) that are absent leave
their cases out. Run ``python tests/hardening/table.py`` to count the
outcomes (tried, clean exit 2, traceback, signal, hang, partial output, input modified).
"""

from __future__ import annotations

import json
import os
import stat
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mocapkit.io._c3d_layout import parse_layout

if str(Path(__file__).resolve().parents[1]) not in sys.path:  # run by table.py, not pytest
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _data import data_path  # noqa: E402

PC_REAL = "btkdata/Input/C3DSamples/c3d.org/sample02/pc_real.c3d"
OPTOTRAK = "ezc3d-testFiles/Optotrak.c3d"
WALK_TRC = "opensim-models/Pipelines/Gait2354_Simbody/subject01_walk1.trc"
BALLET_TRC = "btkdata/Input/TRCSamples/MOTEK/ballet_reduced.trc"
SEED_LINKS = "graph-matching-cortex/input/Cotex/8Board_marker_templates.txt"
BOARDS = "graph-matching-cortex/input/Cotex/8Board1.txt"
SHD01 = "btkdata/Input/C3DSamples/others/shd01.c3d"


@dataclass
class Case:
    """One damaged input and the commands it goes through.

    ``expect`` is ``"refuse"`` (exit 2 with one line naming a file) or ``"ok"`` (exit 0);
    ``check`` is Python source run after an ``"ok"`` command, in a child, with ``out`` and
    ``case`` bound; it raises when the result is wrong (data lost, unreadable output).
    ``commands`` hold ``{out}`` for a fresh output folder.
    """

    name: str
    cls: int
    inputs: list[Path]
    commands: list[list[str]]
    expect: str = "refuse"
    check: str = ""
    limits: dict = field(default_factory=dict)
    known: str = ""  # a failure someone else owns; the table counts it, the test skips it


# -- byte patches of a C3D ------------------------------------------------------------------
def _param(buf: bytes, group: str, name: str):
    p = parse_layout(buf).get(group, name)
    if p is None:
        raise KeyError(f"{group}:{name}")
    return p


def patch_type(buf: bytes, group: str, name: str, value: int) -> bytes:
    """Set the type byte of a parameter (0xFF: text)."""
    p = _param(buf, group, name)
    out = bytearray(buf)
    out[p.type_at] = value & 0xFF
    return bytes(out)


def patch_ndims(buf: bytes, group: str, name: str, value: int) -> bytes:
    p = _param(buf, group, name)
    out = bytearray(buf)
    out[p.type_at + 1] = value
    return bytes(out)


def patch_dims(buf: bytes, group: str, name: str, dims: list[int]) -> bytes:
    """Overwrite the dimension count and sizes in place (values after are clobbered)."""
    p = _param(buf, group, name)
    out = bytearray(buf)
    out[p.type_at + 1] = len(dims)
    out[p.type_at + 2 : p.type_at + 2 + len(dims)] = bytes(dims)
    return bytes(out)


def patch_float(buf: bytes, group: str, name: str, value: float) -> bytes:
    p = _param(buf, group, name)
    out = bytearray(buf)
    out[p.data_at : p.data_at + 4] = struct.pack("<f", value)
    return bytes(out)


def patch_header(buf: bytes, at: int, fmt: str, value) -> bytes:
    out = bytearray(buf)
    struct.pack_into(fmt, out, at, value)
    return bytes(out)


def patch_label_bytes(buf: bytes, raw: bytes) -> bytes:
    """Put raw (non-UTF-8) bytes at the start of the first POINT label."""
    p = _param(buf, "POINT", "LABELS")
    out = bytearray(buf)
    out[p.data_at : p.data_at + len(raw)] = raw
    return bytes(out)


# -- builders ---------------------------------------------------------------------------------
def _src(rel: str) -> Path | None:
    """The shared file ``rel``, checked against its sha256; None when absent."""
    return data_path(rel)


def _write(folder: Path, name: str, data: bytes | str) -> Path:
    path = folder / name
    if isinstance(data, str):
        path.write_text(data)
    else:
        path.write_bytes(data)
    return path


def _c3d_commands(path: Path) -> list[list[str]]:
    return [
        ["info", str(path)],
        ["convert", str(path), "{out}/o.trc"],
        ["convert", str(path), "{out}/o.c3d"],
    ]


def _class1(folder: Path) -> list[Case]:
    cases = []
    pc = _src(PC_REAL)
    if pc:
        b = pc.read_bytes()
        variants = {
            "rate0_ratetext": patch_type(patch_header(b, 20, "<f", 0.0), "POINT", "RATE", 0xFF),
            "labels_ndims0": patch_ndims(b, "POINT", "LABELS", 0),
            "scaletext_cut900": patch_type(b, "POINT", "SCALE", 0xFF)[:-900],
            "used_text": patch_type(b, "POINT", "USED", 0xFF),
            "descriptions_ndims0": patch_ndims(b, "POINT", "DESCRIPTIONS", 0),
            "analog_rate_text": patch_type(b, "ANALOG", "RATE", 0xFF),
            "param_block_200": patch_header(b, 0, "<B", 200),
        }
        for k, v in variants.items():
            cases.append(
                Case(
                    f"c1_pc_real_{k}",
                    1,
                    [_write(folder, f"c1_{k}.c3d", v)],
                    _c3d_commands(folder / f"c1_{k}.c3d"),
                )
            )
    opto = _src(OPTOTRAK)
    if opto:
        b = opto.read_bytes()
        for k, v in {
            "units_ndims0": patch_ndims(b, "POINT", "UNITS", 0),
            "used_ndims255": patch_ndims(b, "POINT", "USED", 255),
        }.items():
            path = _write(folder, f"c1_opto_{k}.c3d", v)
            cases.append(Case(f"c1_optotrak_{k}", 1, [path], _c3d_commands(path)))
    return cases


def _mocapkit_c3d(folder: Path) -> Path | None:
    """pc_real.c3d written by mocapkit (so it has a MOCAPKIT group), with a filled gap."""
    pc = _src(PC_REAL)
    if pc is None:
        return None
    import mocapkit.io

    trial = mocapkit.io.read(pc)
    trial.filled[3:6, 0] = True
    trial.add_log("corpus", note="base")
    out = folder / "mk_base.c3d"
    mocapkit.io.write(trial, out)
    return out


def _chunks255(text: str) -> list[str]:
    return [text[k : k + 255] for k in range(0, len(text), 255)]


def _set_mk(base: Path, dest: Path, name: str, value) -> Path:
    import ezc3d

    c = ezc3d.c3d(str(base), extract_forceplat_data=False)
    entry = c["parameters"]["MOCAPKIT"][name]
    entry["value"] = value
    entry["type"] = -1 if isinstance(value[0], str) else 4
    c.write(str(dest))
    return dest


def _class2(folder: Path) -> list[Case]:
    cases = []
    base = _mocapkit_c3d(folder)
    if base is not None:
        variants = {
            "firstframe_nan": ("FIRST_FRAME", [float("nan")]),
            "firstframe_text": ("FIRST_FRAME", ["abc"]),
            "log_not_list": ("LOG", ['{"step": 1}']),
            "log_number": ("LOG", ["5"]),
            "filled_scalar": ("FILLED", ["5"]),
            "filled_strings": ("FILLED", ['[["a", 1, 2]]']),
            "filled_short": ("FILLED", ["[[1, 2]]"]),
            "filled_huge": ("FILLED", ["[[0, 0, 1e300]]"]),
            "log_deep": ("LOG", _chunks255("[" * 12_000 + "]" * 12_000)),
        }
        for k, (name, value) in variants.items():
            path = _set_mk(base, folder / f"c2_mk_{k}.c3d", name, value)
            cases.append(
                Case(
                    f"c2_mocapkit_{k}",
                    2,
                    [path],
                    [["info", str(path)], ["convert", str(path), "{out}/o.trc"]],
                    expect="ok",
                )
            )
    trc = _src(BALLET_TRC)
    if trc:
        sidecars = {
            "wrong_types": json.dumps({"log": 5, "filled": "x"}),
            "list": "[1, 2, 3]",
            "deep": "[" * 100_000 + "]" * 100_000,
            "filled_bad": json.dumps({"log": [], "filled": [[0, -5, 10**12], [1]]}),
            "log_items": json.dumps({"log": [1, "x", None], "filled": [["a"]]}),
        }
        for k, text in sidecars.items():
            path = _write(folder, f"c2_side_{k}.trc", trc.read_text())
            side = _write(folder, f"c2_side_{k}.trc.mocapkit.json", text)
            cases.append(
                Case(
                    f"c2_sidecar_{k}",
                    2,
                    [path, side],
                    [["info", str(path)], ["convert", str(path), "{out}/o.c3d"]],
                    expect="ok",
                )
            )
    deep = _write(folder, "c2_deep.toml", "a = " + "[" * 5000 + "]" * 5000 + "\n")
    cases.append(Case("c2_toml_deep", 2, [deep], [["template", "show", str(deep)]]))
    deep2 = _write(folder, "c2_deep_table.toml", "x = " + "{a = " * 3000 + "1" + "}" * 3000)
    cases.append(Case("c2_toml_deep_inline", 2, [deep2], [["template", "show", str(deep2)]]))
    pc = _src(PC_REAL)
    if pc:
        path = _write(
            folder, "c2_latin1_label.c3d", patch_label_bytes(pc.read_bytes(), b"\xe9\xff\xfe")
        )
        cases.append(
            Case(
                "c2_non_utf8_label",
                2,
                [path],
                [
                    ["convert", str(path), "{out}/o.trc"],
                    ["fill", str(path), "-o", "{out}/f.trc", "--method", "linear"],
                    ["convert", str(path), "{out}/o.c3d"],
                ],
                expect="ok",
                check=_READBACK,
            )
        )
    return cases


_READBACK = """
import mocapkit.io, ezc3d
for f in sorted(out.glob('*')):
    if f.suffix in ('.c3d', '.trc', '.txt'):
        mocapkit.io.read(f)
    if f.suffix == '.c3d':
        ezc3d.c3d(str(f))
"""


def _big_trial(n_points: int, n_frames: int, seed: int = 0):
    """Unlabeled frames of ``n_points`` points: tiled copies of a real frame, or noise."""
    from mocapkit.trial import Trial

    rng = np.random.default_rng(seed)
    pc = _src(PC_REAL)
    if pc is not None:
        import mocapkit.io

        frame = mocapkit.io.read(pc).positions[0]
        frame = frame[~np.isnan(frame).any(axis=1)]
    else:
        frame = rng.uniform(-1000, 1000, size=(36, 3))
    reps = -(-n_points // len(frame))
    tiles = np.concatenate([frame + rng.uniform(-5000, 5000, size=3) for _ in range(reps)])
    pos = np.repeat(tiles[None, :n_points], n_frames, axis=0)
    pos = pos + rng.normal(0, 0.5, size=pos.shape)
    return Trial(pos, [f"*{k}" for k in range(n_points)], rate=100.0)


def _template_toml(folder: Path) -> Path | None:
    """A template learned from a real labeled trial."""
    pc = _src(PC_REAL)
    if pc is None:
        return None
    import mocapkit.io
    from mocapkit.template import build_template, write_template

    path = folder / "pc_real.toml"
    write_template(build_template(mocapkit.io.read(pc)), path)
    return path


def _class3(folder: Path) -> list[Case]:
    import mocapkit.io

    cases = []
    seed = _src(SEED_LINKS)
    boards = _src(BOARDS)
    if seed and boards:
        frames = _write(
            folder, "c3_boards20.txt", "".join(boards.read_text().splitlines(keepends=True)[:20])
        )
        lines = seed.read_text().splitlines()
        k = next(i for i, s in enumerate(lines) if s and not s.startswith("#"))
        cells = lines[k].split("\t")
        cells[2] = "1000"
        lines[k] = "\t".join(cells)
        typo = _write(folder, "c3_seed_typo.txt", "\n".join(lines) + "\n")
        cases.append(
            Case(
                "c3_seed_link_typo",
                3,
                [typo, frames],
                [["identify", str(frames), "-t", str(typo), "-o", "{out}/o.c3d"]],
            )
        )
    big = _big_trial(20_000, 3)
    path = folder / "c3_unlabeled_20000.c3d"
    mocapkit.io.write(big, path)
    tmpl = _template_toml(folder)
    cmds = [["template", "build", str(path), "-o", "{out}/t.toml"]]
    if tmpl:
        cmds += [
            ["identify", str(path), "-t", str(tmpl), "-o", "{out}/o.c3d"],
            ["label", str(path), "-t", str(tmpl), "-o", "{out}/l.c3d"],
        ]
    cases.append(Case("c3_frames_20000_points", 3, [path], cmds))
    if tmpl:
        pc = _src(PC_REAL)  # there: the template is learned from it
        cases.append(
            Case(
                "c3_subjects_1000",
                3,
                [pc, tmpl],
                [["label", str(pc), "-t", str(tmpl), "--subjects", "1000", "-o", "{out}/l.c3d"]],
            )
        )
        cases.append(
            Case(
                "c3_template_1000",
                3,
                [pc, _huge_template(folder, tmpl, 1000)],
                [["identify", str(pc), "-t", str(folder / "c3_huge.toml"), "-o", "{out}/o.c3d"]],
            )
        )  # past the 500-marker limit: refused
    if _src(PC_REAL):
        b = _src(PC_REAL).read_bytes()
        p = _write(folder, "c3_labels_7dims.c3d", patch_dims(b, "POINT", "LABELS", [255] * 7))
        cases.append(Case("c3_labels_7x255", 3, [p], _c3d_commands(p)))
    return cases


def _huge_template(folder: Path, tmpl: Path, n: int) -> Path:
    """The template's markers copied until it has ``n``, each copy linked like the first."""
    from mocapkit.template import read_template
    from mocapkit.template.model import Link, Marker, Template

    t = read_template(tmpl)[0]
    markers, links, k = [], [], 0
    while len(markers) < n:
        names = {m.name: f"{m.name}_{k}" for m in t.markers}
        markers += [Marker(names[m.name]) for m in t.markers]
        links += [Link(names[l.a], names[l.b], l.min, l.max) for l in t.links]
        k += 1
    keep = {m.name for m in markers[:n]}
    big = Template(
        "huge",
        markers[:n],
        [l for l in links if l.a in keep and l.b in keep],
        tolerance=t.tolerance,
        tolerance_mode=t.tolerance_mode,
        units=t.units,
    )
    out = folder / "c3_huge.toml"
    # written past the writer's checks: the file a reader must refuse
    from mocapkit.template._toml import write_toml

    write_toml([big], out)
    return out


def _class4(folder: Path) -> list[Case]:
    cases = []
    pc = _src(PC_REAL)
    trc = _src(BALLET_TRC)
    if pc:
        nolinks = _write(
            folder,
            "c4_nolinks.toml",
            'format = "mocapkit-template"\n'
            '[[template]]\nname = "box"\nmarkers = ["a", "b", "c"]\n',
        )
        cases.append(
            Case(
                "c4_template_no_links",
                4,
                [nolinks, pc],
                [["label", str(pc), "-t", str(nolinks), "-o", "{out}/l.c3d"]],
            )
        )
        base = _mocapkit_c3d(folder)
        ff = _set_mk(base, folder / "c4_firstframe_1e15.c3d", "FIRST_FRAME", [1e15])
        cases.append(
            Case(
                "c4_firstframe_1e15",
                4,
                [ff],
                [
                    ["info", str(ff)],
                    ["convert", str(ff), "{out}/o.trc"],
                    ["fill", str(ff), "-o", "{out}/f.c3d", "--method", "linear"],
                ],
                expect="ok",
                check=_READBACK,
            )
        )
    if trc:
        lines = trc.read_text().splitlines()
        blank = lines[:5] + ["\t".join(s.split("\t")[:2]) for s in lines[5:] if s.strip()]
        empty = _write(folder, "c4_no_points.trc", "\n".join(blank) + "\n")
        tmpl = _template_toml(folder)
        if tmpl:
            cases.append(
                Case(
                    "c4_label_no_points",
                    4,
                    [empty, tmpl],
                    [["label", str(empty), "-t", str(tmpl), "-o", "{out}/l.c3d"]],
                )
            )
    boards = _src(BOARDS)
    seed = _src(SEED_LINKS)
    if boards and seed:
        rows = boards.read_text().splitlines()[:5]
        cells = rows[3].split("\t")
        cells[0] = "1e13"
        rows[3] = "\t".join(cells)
        p = _write(folder, "c4_absurd.txt", "\n".join(rows) + "\n")
        cases.append(
            Case(
                "c4_absurd_coordinate",
                4,
                [p, seed],
                [["identify", str(p), "-t", str(seed), "-o", "{out}/o.c3d"]],
            )
        )
    if pc:
        cases.append(
            Case(
                "c4_no_space",
                4,
                [pc],
                [["convert", str(pc), "{out}/big.trc"]],
                limits={"fsize": 20_000},
            )
        )
    return cases


def _class5(folder: Path) -> list[Case]:
    cases = []
    trc = _src(BALLET_TRC)
    if trc:
        lines = trc.read_text().splitlines()
        names = lines[3].split("\t")
        names[2] = "M" * 10_000
        lines[3] = "\t".join(names)
        p = _write(folder, "c5_longname.trc", "\n".join(lines) + "\n")
        cases.append(
            Case(
                "c5_trc_long_name",
                5,
                [p],
                [["convert", str(p), "{out}/o.c3d"]],
                expect="either",
                check=_READBACK,
            )
        )
    return cases


def _cut(b: bytes, n: int) -> bytes:
    return b[:-n]


def _class6(folder: Path) -> list[Case]:
    cases = []
    pc = _src(PC_REAL)
    if pc:
        b = pc.read_bytes()
        data_start = parse_layout(b).data_start
        variants = {
            "header_scale_nan": patch_header(b, 12, "<f", float("nan")),
            "header_datastart_0": patch_header(b, 16, "<H", 0),
            "header_datastart_past_end": patch_header(b, 16, "<H", 4000),
            "analog_rate_0": patch_float(b, "ANALOG", "RATE", 0.0),
            "point_scale_nan": patch_float(b, "POINT", "SCALE", float("nan")),
            "point_rate_nan": patch_float(b, "POINT", "RATE", float("nan")),
            "cut_1_byte": _cut(b, 1),
            "cut_1_block": _cut(b, 512),
            "cut_half": b[: 512 * data_start + (len(b) - 512 * data_start) // 2 + 7],
        }
        for k, v in variants.items():
            path = _write(folder, f"c6_{k}.c3d", v)
            cases.append(
                Case(
                    f"c6_pc_real_{k}",
                    6,
                    [path],
                    [["info", str(path)]],
                    expect="refuse_or_same",
                    check=f"SAME = {str(pc)!r}",
                )
            )
    walk = _src(WALK_TRC)
    if walk:
        lines = walk.read_text().splitlines()
        del lines[4]
        p = _write(folder, "c6_no_xyz_line.trc", "\n".join(lines) + "\n")
        cases.append(
            Case(
                "c6_trc_no_xyz_line",
                6,
                [p],
                [["info", str(p)]],
                expect="refuse_or_same",
                check=f"SAME = {str(walk)!r}",
            )
        )
    return cases


def _class7(folder: Path) -> list[Case]:
    cases = []
    pc = _src(PC_REAL)
    trc = _src(BALLET_TRC)
    if pc:
        dev = folder / "c7_null"
        try:
            os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        except (PermissionError, OSError):
            dev = None
        if dev is not None:
            cases.append(
                Case(
                    "c7_report_char_device",
                    7,
                    [pc],
                    [
                        [
                            "fill",
                            str(pc),
                            "-o",
                            "{out}/f.c3d",
                            "--method",
                            "linear",
                            "--report",
                            str(dev),
                        ]
                    ],
                    expect="ok",
                    check=f"import os, stat\nassert stat.S_ISCHR(os.stat({str(dev)!r})"
                    ".st_mode), 'device replaced'",
                )
            )
        target = folder / "c7_target.c3d"
        link = folder / "c7_link_out.c3d"
        target.write_bytes(b"old")
        link.symlink_to(target)
        cases.append(
            Case(
                "c7_output_symlink",
                7,
                [pc],
                [["convert", str(pc), str(link)]],
                expect="ok",
                check=f"import os\nassert os.path.islink({str(link)!r}), "
                f"'symlink replaced'\nimport mocapkit.io\n"
                f"mocapkit.io.read({str(target)!r})",
            )
        )
    if trc:
        p = _write(folder, "c7_side.trc", trc.read_text())
        side = _write(folder, "c7_side.trc.mocapkit.json", json.dumps({"log": [], "filled": []}))
        cases.append(
            Case(
                "c7_report_onto_input_sidecar",
                7,
                [p, side],
                [
                    [
                        "fill",
                        str(p),
                        "-o",
                        "{out}/f.trc",
                        "--method",
                        "linear",
                        "--report",
                        str(side),
                    ]
                ],
            )
        )
    return cases


def _class8(folder: Path) -> list[Case]:
    walk = _src(WALK_TRC)
    if walk is None:
        return []
    lines = walk.read_text().splitlines()
    for k in range(6, 16):  # ten samples of marker 2 at exactly (0, 0, 0)
        cells = lines[k].split("\t")
        cells[5:8] = ["0", "0", "0"]
        lines[k] = "\t".join(cells)
    walk = _write(folder, "c8_zeros.trc", "\n".join(lines) + "\n")
    return [
        Case(
            "c8_trc_zero_sample_to_c3d",
            8,
            [walk],
            [["convert", str(walk), "{out}/o.c3d"]],
            expect="ok",
            check=f"import mocapkit.io, numpy as np\n"
            f"a = mocapkit.io.read({str(walk)!r})\n"
            "b = mocapkit.io.read(out / 'o.c3d')\n"
            "assert (~a.missing).sum() == (~b.missing).sum(), "
            "f'{(~a.missing).sum() - (~b.missing).sum()} samples lost'",
        )
    ]


def build_corpus(folder: str | os.PathLike) -> list[Case]:
    """Write every damaged input into ``folder`` and return the cases."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cases = []
    for make in (_class1, _class2, _class3, _class4, _class5, _class6, _class7, _class8):
        cases += make(folder)
    return cases + api_cases()


# -- class 9 (the Python API) and SIGTERM: Python snippets run in a child --------------------
_API = {
    "strings": "from mocapkit.trial import Trial\nimport numpy as np\n"
    "Trial(np.array([[['a', 'b', 'c']]]), ['m'])",
    "complex": "from mocapkit.trial import Trial\nimport numpy as np\n"
    "Trial(np.ones((2, 1, 3)) * (1 + 1j), ['m'])",
    "label_tab_trc": "from mocapkit.trial import Trial\nimport numpy as np, mocapkit.io\n"
    "mocapkit.io.write(Trial(np.ones((2, 2, 3)), ['a\\tb', 'c\\nd']), "
    "out / 'o.trc')",
    "label_300_c3d": "from mocapkit.trial import Trial\nimport numpy as np, mocapkit.io\n"
    "mocapkit.io.write(Trial(np.ones((2, 1, 3)), ['x' * 300]), out / 'o.c3d')",
    "inf_after": "from mocapkit.trial import Trial\nimport numpy as np, mocapkit.io\n"
    "t = Trial(np.ones((2, 1, 3)), ['m']); t.positions[0, 0, 0] = np.inf\n"
    "mocapkit.io.write(t, out / 'o.c3d')",
    "inf_after_trc": "from mocapkit.trial import Trial\nimport numpy as np, mocapkit.io\n"
    "t = Trial(np.ones((2, 1, 3)), ['m']); t.positions[0, 0, 0] = np.inf\n"
    "mocapkit.io.write(t, out / 'o.trc')",
    "zero_frames_c3d": "from mocapkit.trial import Trial\nimport numpy as np, mocapkit.io\n"
    "mocapkit.io.write(Trial(np.ones((0, 2, 3)), ['a', 'b']), out / 'o.c3d')",
}

_SIGTERM = """
import os, signal
from mocapkit.cli import main
real = os.replace
def replace(*a):
    os.kill(os.getpid(), signal.SIGTERM)
    return real(*a)
os.replace = replace
sys.exit(main(["convert", {src!r}, str(out / "o.trc")]))
"""


def api_cases() -> list[Case]:
    """Python-API misuse (class 9) and a SIGTERM in the middle of a write (class 7)."""
    cases = [Case(f"c9_api_{k}", 9, [], [["python:", code]]) for k, code in _API.items()]
    pc = _src(PC_REAL)
    if pc:
        cases.append(
            Case(
                "c7_sigterm_during_write",
                7,
                [pc],
                [["python:", _SIGTERM.format(src=str(pc))]],
                expect="killed",
            )
        )
    return cases
