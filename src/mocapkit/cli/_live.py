"""`mocapkit live` (label a running capture as it streams) and `mocapkit replay` (serve
a recorded capture over Qualisys' real-time protocol)."""

from __future__ import annotations

import sys
from pathlib import Path

from mocapkit.cli._common import write_report
from mocapkit.cli._label import _label_arguments, _label_options, _label_templates


# -- live: `mocapkit live SOURCE -t TEMPLATE [-o OUT] [--publish ws://...]` ---------------
def _stop_on_ctrl_c() -> None:
    """Make SIGINT raise KeyboardInterrupt even when this process was started with it
    ignored (a background job of a script, ``nohup``, a CI runner): Ctrl-C or ``kill
    -INT`` is how a live session or a replay server is stopped."""
    import signal

    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:  # an int 1, not the enum
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _live(args) -> int:
    from mocapkit.errors import MocapkitError
    from mocapkit.live import FileSource, Publisher, open_source, run_live

    _stop_on_ctrl_c()

    templates = _label_templates(args.template)
    source = open_source(args.source, timeout=args.timeout)
    if (
        args.output
        and isinstance(source, FileSource)
        and Path(args.output).resolve() == Path(source.data).resolve()
    ):
        raise MocapkitError(
            "refusing to overwrite the input file; choose another output", args.output
        )
    publisher = Publisher(args.publish).start() if args.publish else None
    if publisher is not None:
        print(f"mocapkit live: publishing on {publisher.url}", file=sys.stderr)
    print(f"mocapkit live: labeling {source.url}; Ctrl-C stops", file=sys.stderr)
    try:
        res = run_live(
            source,
            templates,
            args.subjects,
            max_frames=args.frames,
            publisher=publisher,
            queue_size=args.queue,
            record=args.output is not None,
            interim=args.interim / 1000.0 if args.interim > 0 else None,
            lsl=args.publish_lsl,
            **_label_options(args),
        )
    finally:
        if publisher is not None:
            publisher.close()
    kept = _write_outputs(res, args)
    _say(res)
    if res.error:
        raise MocapkitError(res.error + kept)
    return 0


def _write_outputs(res, args) -> str:
    """Write -o and --report; returns what the error line should add about -o."""
    from mocapkit.io import write

    kept = ""
    if args.output:
        if res.frames_labeled:
            out = res.to_trial()
            out.add_log("live-command", output=str(args.output))
            write(out, args.output)
            kept = f"; the {res.frames_labeled} frames labeled are in {args.output}"
        else:
            print(f"mocapkit live: no frame came, {args.output} not written", file=sys.stderr)
    report = res.report()
    report.update(output=args.output, templates=[t.name for t in res.templates])
    write_report(report, args.report)
    return kept


def _say(res) -> None:
    lat = res.latency.summary()
    timing = f"; latency p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms" if lat["frames"] else ""
    end = {"interrupted": " (stopped by Ctrl-C)", "frames": " (--frames reached)"}
    print(
        f"mocapkit live: labeled {res.frames_labeled} of {res.frames_received} frames "
        f"({res.frames_dropped} dropped) at {res.info.rate:g} Hz{end.get(res.reason, '')}"
        f"; RF {res.rf:.4f}{timing}",
        file=sys.stderr,
    )


def _positive_int(text: str) -> int:
    import argparse

    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {n}")
    return n


def _add_live_parser(sub) -> None:
    p = sub.add_parser(
        "live",
        help="label a running capture as it streams (QTM real-time "
        "protocol, NatNet, or a file paced at its rate)",
    )
    p.add_argument(
        "source",
        metavar="SOURCE",
        help="qtm://HOST[:PORT][?component=3dnolabels|3dnolabelsres], "
        "natnet://HOST[:PORT][?rate=HZ], lsl://NAME[?rate=HZ&units=mm] or "
        "file://PATH[?rate=HZ&speed=X]",
    )
    p.add_argument(
        "-t",
        "--template",
        action="append",
        required=True,
        help="template file (repeat for several); a labeled C3D/TRC is learned",
    )
    p.add_argument(
        "--subjects",
        type=int,
        default=1,
        help="instances of each template (subjects wearing it), default 1",
    )
    p.add_argument(
        "-o",
        "--output",
        default=None,
        help="write the labeled stream here (C3D/TRC) when it ends or on Ctrl-C",
    )
    p.add_argument(
        "--report", default=None, help="JSON: frames received/dropped, latency, labeler statistics"
    )
    p.add_argument(
        "--frames",
        type=_positive_int,
        default=None,
        metavar="N",
        help="stop after labeling N frames",
    )
    p.add_argument(
        "--publish",
        default=None,
        metavar="ws://HOST:PORT",
        help="send each labeled frame as JSON to websocket clients",
    )
    p.add_argument(
        "--publish-lsl",
        default=None,
        metavar="NAME",
        help="publish each labeled frame as a Lab Streaming Layer stream (x, y, "
        "z of every marker; needs pylsl: pip install 'mocapkit[lsl]')",
    )
    p.add_argument(
        "--queue",
        type=_positive_int,
        default=None,
        metavar="N",
        help="frames waiting for the labeler at most; the oldest are dropped "
        "(and counted) beyond (default: half a second of frames)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="seconds to wait for the connection and each answer (5); for "
        "natnet also the silence after frames that ends in 'lost'",
    )
    p.add_argument(
        "--interim",
        type=float,
        default=1.0,
        metavar="MS",
        help="a frame the labeler has not labeled this many ms after it came "
        "goes out labeled by its trajectory ids (1; 0: always wait)",
    )
    _label_arguments(p)
    p.set_defaults(func=_live)


# -- replay: `mocapkit replay INPUT --port PORT` -------------------------------------------
def _replay(args) -> int:
    import asyncio
    import signal

    from mocapkit.errors import MocapkitError
    from mocapkit.io import read
    from mocapkit.live import ReplayServer

    _stop_on_ctrl_c()
    path = Path(args.input)
    if path.suffix.lower() in (".txt", ".csv") and args.rate is None:
        raise MocapkitError("a point-cloud text file has no frame rate: give --rate", path)
    trial = read(path, rate=args.rate or 100.0, units=args.units)
    if args.protocol == "natnet":
        return _replay_natnet(trial, path, args)
    server = ReplayServer(
        trial,
        rate=args.rate,
        host=args.host,
        port=22223 if args.port is None else args.port,
        loop=args.loop,
    )

    async def serve() -> None:
        # SIGTERM cancels the serving task inside the loop (raised from a signal handler
        # anywhere else, it can land where the loop's shutdown then waits on a streaming
        # thread)
        asyncio.get_running_loop().add_signal_handler(
            signal.SIGTERM, asyncio.current_task().cancel
        )
        await server.open()
        print(
            f"mocapkit replay: serving {path.name} ({server.n_frames} frames, "
            f"{server.rate:g} Hz, {len(server.labels)} labeled markers) on "
            f"qtm://{server.host}:{server.port}; Ctrl-C stops",
            file=sys.stderr,
            flush=True,
        )
        await server.serve_forever()

    try:
        asyncio.run(serve())
    except KeyboardInterrupt:
        print("mocapkit replay: stopped", file=sys.stderr)
    except asyncio.CancelledError:
        print("mocapkit replay: terminated", file=sys.stderr)
        return 143
    return 0


def _replay_natnet(trial, path: Path, args) -> int:
    """``replay --protocol natnet``: serve until Ctrl-C or SIGTERM (exit 143)."""
    import signal
    import threading

    from mocapkit.live import NatNetReplayServer

    server = NatNetReplayServer(
        trial,
        rate=args.rate,
        host=args.host,
        port=1510 if args.port is None else args.port,
        loop=args.loop,
        multicast=args.multicast,
        data_port=args.data_port,
    )
    stop, why = threading.Event(), []
    signal.signal(signal.SIGTERM, lambda *_: (why.append("term"), stop.set()))
    with server:
        print(
            f"mocapkit replay: serving {path.name} ({server.n_frames} frames, "
            f"{server.rate:g} Hz) on natnet://{server.host}:{server.port}"
            f"{f' (frames to {args.multicast}:{args.data_port})' if args.multicast else ''}"
            "; Ctrl-C stops",
            file=sys.stderr,
            flush=True,
        )
        try:
            while not stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            print("mocapkit replay: stopped", file=sys.stderr)
            return 0
    print("mocapkit replay: terminated", file=sys.stderr)
    return 143


def _add_replay_parser(sub) -> None:
    p = sub.add_parser(
        "replay",
        help="serve a recorded capture over the QTM real-time "
        "protocol or NatNet (to test live labeling without "
        "a system)",
    )
    p.add_argument("input", help="C3D/TRC trajectories or point-cloud text")
    p.add_argument(
        "--protocol",
        choices=("qtm", "natnet"),
        default="qtm",
        help="QTM's real-time protocol (TCP, default) or OptiTrack's NatNet (UDP)",
    )
    p.add_argument(
        "--port",
        type=int,
        default=None,
        help="TCP port for qtm (default 22223, QTM's), UDP command port for "
        "natnet (default 1510, Motive's); 0: any free port",
    )
    p.add_argument(
        "--multicast",
        default=None,
        metavar="GROUP",
        help="natnet: send frames to this multicast group (e.g. 239.255.42.99) "
        "instead of to each client",
    )
    p.add_argument(
        "--data-port", type=int, default=1511, help="natnet: the multicast data port (1511)"
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (127.0.0.1)")
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        metavar="HZ",
        help="frames per second (default the file's; required for point-cloud text)",
    )
    p.add_argument("--loop", action="store_true", help="start over at the end, forever")
    p.add_argument("--units", default="mm", help="units of a point-cloud text input")
    p.set_defaults(func=_replay)


def _add_live(sub) -> None:
    """Add `live` and `replay`."""
    _add_live_parser(sub)
    _add_replay_parser(sub)
