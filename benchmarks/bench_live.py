"""Live labeling over the QTM real-time protocol on 127.0.0.1: ``mocapkit replay``, in its
own process, streams a real capture with ghosts (cut into fragments, as QTM's unidentified
trajectories are) at 120, 240 and 480 Hz; the live session receives it through Qualisys'
``qtm-rt`` client and labels each frame with the streaming labeler.

Prints JSON: for each rate, frames received and dropped, latency from packet received to
labeled frame ready (p50, p95, p99, max in ms: to the frame's labels out, the labeler's or,
past the 1 ms deadline, interim labels by trajectory id), to the labeler's own labels
(``exact_latency_ms``) and the labeler's part of it (``labeling_ms``), the interim frames
and how their labels compare with the labeler's, the share of points labeled, and, as
the reference run in the same process, the labeler's time per frame on the same frames
without network or threads (``push_ms``).

    python benchmarks/bench_live.py [TRIAL] [--frames N] [--rates 120,240,480] [--ghosts 3]
        [--drop 0] [--interim 1,0] [--protocol qtm|natnet]

``--interim``: the interim deadlines in ms to run at each rate (0: off, every frame waits
for the labeler, as before interim labels).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mocapkit.evaluate.labeling import corrupt
from mocapkit.io import read, write
from mocapkit.live import NatNetSource, QtmSource, ReplayServer, run_live
from mocapkit.template import build_template
from mocapkit.track import Labeler
from mocapkit.trial import PointCloudSequence, Trial

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
TRIAL = "nimblephysics/data/c3d/squat.c3d"  # 53 markers, 120 Hz


def percentiles(seconds: np.ndarray) -> dict:
    ms = np.asarray(seconds) * 1000.0
    p50, p95, p99 = np.percentile(ms, [50, 95, 99])
    return {"p50": float(p50), "p95": float(p95), "p99": float(p99), "max": float(ms.max())}


def push_times(seq: PointCloudSequence, templates, rate: float) -> np.ndarray:
    """Seconds of each ``Labeler.push`` of the frames the server sends (float32, as on
    the wire), no network."""
    pts = seq.points.astype(np.float32).astype(np.float64)
    labeler = Labeler(templates, rate=rate, units="mm")
    labeler.push(pts[seq.offsets[0] : seq.offsets[1]])  # (warm-up, as live does)
    labeler = Labeler(templates, rate=rate, units="mm")
    out = np.empty(seq.n_frames)
    for f in range(seq.n_frames):
        frame = pts[seq.offsets[f] : seq.offsets[f + 1]]
        t = time.perf_counter()
        labeler.push(frame)
        out[f] = time.perf_counter() - t
    return out


def serve(path: Path, rate: float, protocol: str = "qtm") -> tuple[subprocess.Popen, int]:
    """``mocapkit replay PATH --rate RATE --port 0`` in its own process (as QTM runs on
    its own machine), and its port."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mocapkit.cli",
            "replay",
            str(path),
            "--port",
            "0",
            "--rate",
            str(rate),
            "--protocol",
            protocol,
        ],
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    line = proc.stderr.readline()
    match = re.search(protocol + r"://127\.0\.0\.1:(\d+)", line)
    if match is None:
        proc.kill()
        raise SystemExit(f"replay did not start: {line!r}")
    return proc, int(match.group(1))


def run_rate(
    path: Path, templates, rate: float, interim: float = 1.0, protocol: str = "qtm"
) -> dict:
    proc, port = serve(path, rate, protocol)
    source = QtmSource("127.0.0.1", port) if protocol == "qtm" else NatNetSource("127.0.0.1", port)
    try:
        cpu = time.process_time()
        res = run_live(
            source, templates, record=False, interim=interim / 1000.0 if interim > 0 else None
        )
        cpu = time.process_time() - cpu
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    seq = ReplayServer(read(path), rate=rate).seq  # the frames it sent
    if protocol == "natnet":  # (float32 metres on the wire)
        seq = PointCloudSequence(
            (seq.points / 1000.0).astype(np.float32) * 1000.0, seq.offsets, rate=rate, units="mm"
        )
    push = push_times(seq, templates, rate)
    lat = res.latency.summary()
    return {
        "rate": rate,
        "interim_ms": interim,
        "protocol": protocol,
        "frames_sent": seq.n_frames,
        "frames_received": res.frames_received,
        "frames_dropped": res.frames_dropped,
        "frames_labeled": res.frames_labeled,
        "end": res.reason,
        "latency_ms": {k: lat[k] for k in ("p50", "p95", "p99", "max")},
        "exact_latency_ms": {
            k: res.exact_latency.summary()[k] for k in ("p50", "p95", "p99", "max")
        },
        "frames_interim": res.frames_interim,
        "interim": res.report()["interim"],
        "labeling_ms": {k: res.labeling.summary()[k] for k in ("p50", "p95", "p99", "max")},
        "push_ms": percentiles(push),
        "labeled_points": res.labeled_points / max(res.points, 1),
        "seconds": res.seconds,
        "cpu_seconds": cpu,
        "labeler": res.stats,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trial", nargs="?", default=str(DATA / TRIAL))
    ap.add_argument("--frames", type=int, default=1200, help="frames served (1200)")
    ap.add_argument("--rates", default="120,240,480")
    ap.add_argument("--ghosts", type=int, default=3, help="ghost points per frame (3)")
    ap.add_argument("--drop", type=int, default=0, help="markers occluded per frame (0)")
    ap.add_argument("--interim", default="1", help="interim deadlines in ms (1; 0: off)")
    ap.add_argument("--protocol", choices=("qtm", "natnet"), default="qtm")
    args = ap.parse_args()
    full = read(args.trial)
    trial = Trial(
        full.positions[: args.frames],
        full.labels,
        rate=full.rate,
        units=full.units,
        first_frame=full.first_frame,
        source=full.source,
    )
    templates = build_template(trial)
    case = corrupt(trial, templates, ghosts=args.ghosts, drop=args.drop, mode="fragment", seed=0)
    out = {
        "trial": os.path.relpath(args.trial, DATA)
        if args.trial.startswith(str(DATA))
        else args.trial,
        "markers": templates[0].n_markers,
        "ghosts": args.ghosts,
        "occluded": args.drop,
        "frames": trial.n_frames,
        "cpus": os.cpu_count(),
        "load_average_before": os.getloadavg()[0],
        "runs": [],
    }
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "capture.c3d"
        write(case.data, path)
        for rate in (float(r) for r in args.rates.split(",")):
            for interim in (float(m) for m in args.interim.split(",")):
                out["runs"].append(run_rate(path, templates, rate, interim, args.protocol))
    out["load_average_after"] = os.getloadavg()[0]  # other jobs on the machine
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
