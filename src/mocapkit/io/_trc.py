"""TRC text files (Motion Analysis, OpenSim): tab- or comma-separated, blank or NaN cells
for missing samples."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from mocapkit.errors import InputFileError, MocapkitError
from mocapkit.io._atomic import atomic_path
from mocapkit.io._sidecar import read_sidecar, write_sidecar
from mocapkit.trial import Trial

_HEADER_KEYS = (
    "DataRate",
    "CameraRate",
    "NumFrames",
    "NumMarkers",
    "Units",
    "OrigDataRate",
    "OrigDataStartFrame",
    "OrigNumFrames",
)
_MAX_CELLS = 100_000  # a row wider than this is not a TRC row but a corrupt file


def _split(line: str, sep: str) -> list[str]:
    return [c.strip() for c in line.rstrip("\r\n").split(sep)]


def _cell(text: str) -> float:
    if text == "" or text.lower() in ("nan", "-nan", "na", "null"):
        return np.nan
    return float(text)


def _is_data_row(cells: list[str]) -> bool:
    """Whether a row holds numbers (a frame) rather than coordinate names."""
    full = [c for c in cells if c]
    if len(full) < 2:
        return False
    try:
        [float(c) for c in full]
    except ValueError:
        return False
    return True


def read_trc(path: str | Path) -> Trial:
    """Read a TRC file; the header fields are kept in ``trial.source["header"]``."""
    path = Path(path)
    if not path.exists():
        raise InputFileError("no such file", path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
        lines = text.splitlines()
    except OSError as exc:
        raise InputFileError(f"cannot read ({exc.strerror})", path) from None
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise InputFileError("not a TRC file (first line must start with PathFileType)", path)
    sep = "\t" if "\t" in lines[1] else ","
    keys = _split(lines[1], sep)
    values = _split(lines[2], sep)
    header = {k: v for k, v in zip(keys, values, strict=False) if k}
    if "DataRate" not in header and "CameraRate" not in header:
        raise InputFileError("broken TRC header: no DataRate on line 2", path)
    try:
        rate = float(header.get("DataRate") or header.get("CameraRate"))
    except ValueError:
        raise InputFileError(
            f"broken TRC header: DataRate {header.get('DataRate')!r} is not a number", path
        ) from None
    if not np.isfinite(rate) or rate <= 0:
        raise InputFileError(f"broken TRC header: DataRate {rate} is not positive", path)
    units = header.get("Units", "")
    if re.fullmatch(r"[-+.\deE]+", units or "x"):  # fields shifted: find the unit elsewhere
        units = next((v for v in values if v in ("mm", "m", "cm")), "mm")
    names_row = _split(lines[3], sep)
    # line 5 names the coordinates (X1 Y1 Z1...); some exporters leave it out, and then it
    # is the first frame
    body = lines[4:] if _is_data_row(_split(lines[4], sep)) else lines[5:]
    if body and not body[0].strip():
        body = body[1:]
    rows = [_split(s, sep) for s in body if s.strip()]
    if not rows:
        raise InputFileError("the file holds no frames", path)
    if len(rows) > 1 and not text.endswith("\n") and len(rows[-1]) < len(rows[-2]):
        raise InputFileError(
            f"truncated TRC: the last row ends after {len(rows[-1])} of {len(rows[-2])} cells",
            path,
        )
    width = max(len(r) for r in rows)
    if width > _MAX_CELLS:
        raise InputFileError(f"absurd row of {width} cells", path)
    n_markers = max((width - 2) // 3, (len(names_row) - 2 + 2) // 3)
    try:
        declared = int(float(header.get("NumMarkers", "0")))
    except ValueError:
        declared = 0
    if (
        declared
        and declared <= n_markers
        and all(len([c for c in r[2 + 3 * declared :] if c]) == 0 for r in rows[:50])
    ):
        n_markers = declared
    table = np.full((len(rows), 2 + 3 * n_markers), np.nan)
    for k, r in enumerate(rows):
        try:
            cells = [_cell(c) for c in r[: table.shape[1]]]
        except ValueError:
            raise InputFileError(
                f"line {k + 6 + (len(lines) - 5 - len(body))}: a cell is not a number", path
            ) from None
        table[k, : len(cells)] = cells
    positions = table[:, 2:].reshape(len(rows), n_markers, 3)
    if np.isinf(positions).any():
        raise InputFileError("infinite coordinates", path)
    labels = [names_row[2 + 3 * m] if 2 + 3 * m < len(names_row) else "" for m in range(n_markers)]
    frames = table[:, 0]
    first = int(frames[0]) if np.isfinite(frames[0]) else 1
    trial = Trial(
        positions,
        labels,
        rate=rate,
        units=units,
        first_frame=first,
        source={"path": str(path.absolute()), "format": "trc", "header": header, "separator": sep},
    )
    read_sidecar(trial, path)
    return trial


def _number(v: float) -> str:
    """Shortest text that reads back as the same float; integers without a point."""
    return str(int(v)) if float(v).is_integer() else repr(float(v))


def _header_values(trial: Trial) -> list[str]:
    """Line 3 of the header; the Orig* fields of a TRC source are kept as they were."""
    rate = _number(trial.rate)
    values = {
        "DataRate": rate,
        "CameraRate": rate,
        "NumFrames": str(trial.n_frames),
        "NumMarkers": str(trial.n_markers),
        "Units": trial.units or "mm",
        "OrigDataRate": rate,
        "OrigDataStartFrame": str(trial.first_frame),
        "OrigNumFrames": str(trial.n_frames),
    }
    old = trial.source.get("header", {}) if trial.source.get("format") == "trc" else {}
    for key in ("CameraRate", "OrigDataRate", "OrigDataStartFrame", "OrigNumFrames"):
        if old.get(key):
            values[key] = old[key]
    return [values[k] for k in _HEADER_KEYS]


def _format(v: float, nan: str) -> str:
    return nan if v != v else repr(float(v))


def _check_writable(trial: Trial, path: Path) -> None:
    """Labels and units a TRC cannot hold are refused before anything is written."""
    for k, label in enumerate(trial.labels, start=1):
        if any(ch in label for ch in "\t\r\n\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"):
            raise MocapkitError(
                f"label {k} ({label[:40]!r}) holds a tab or line break, which a TRC cannot hold",
                path,
            )
    if any(ch in trial.units for ch in "\t\r\n"):
        raise MocapkitError(f"units {trial.units!r} hold a tab or line break", path)


def write_trc(trial: Trial, path: str | Path, *, nan: bool = False) -> None:
    """Write an OpenSim-compatible TRC: tab-separated, blank cells for missing samples
    (``nan=True`` writes ``NaN``). Values are written in shortest round-trip form."""
    path = Path(path)
    _check_writable(trial, path)
    n_f, n_m = trial.n_frames, trial.n_markers
    hdr = [
        "PathFileType\t4\t(X/Y/Z)\t" + path.name,
        "\t".join(_HEADER_KEYS),
        "\t".join(_header_values(trial)),
        "\t".join(["Frame#", "Time"] + [f"{s}\t\t" for s in trial.labels]).rstrip("\t"),
        "\t".join(["", ""] + [f"X{m + 1}\tY{m + 1}\tZ{m + 1}" for m in range(n_m)]),
        "",
    ]
    miss = "NaN" if nan else ""
    flat = trial.positions.reshape(n_f, n_m * 3)
    times = trial.times
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write("\n".join(hdr) + "\n")
            for f in range(n_f):
                cells = [str(trial.first_frame + f), repr(float(times[f]))]
                cells += [_format(v, miss) for v in flat[f].tolist()]
                fh.write("\t".join(cells) + "\n")
    write_sidecar(trial, path)
