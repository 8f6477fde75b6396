"""Shared pieces of the command line: the bad-input exit code, strict JSON output and
reports, and argument groups several subcommands take."""

from __future__ import annotations

from mocapkit._json import to_json  # noqa: F401  (re-exported: mocapkit.cli.to_json)

EXIT_BAD_INPUT = 2


def _print_json(obj) -> None:
    print(to_json(obj))


def write_report(report: dict, path: str | None) -> None:
    """Write a JSON report atomically (``None`` writes nothing)."""
    if path is None:
        return
    from mocapkit.io import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(to_json(report))


def step_options(func, args, **renamed) -> dict:
    """The arguments in ``args`` that ``func`` takes as keywords, by name (``--max-gap``
    is ``max_gap``); ``renamed`` maps a keyword to another argument's name. How `label`,
    `fill` and `batch` pass their options through to the library."""
    import inspect

    params = inspect.signature(func).parameters
    names = [n for n, p in params.items() if p.kind is p.KEYWORD_ONLY or n == "template"]
    out = {}
    for name in names:
        key = renamed.get(name, name)
        if hasattr(args, key):
            out[name] = getattr(args, key)
    return out


def _pointcloud_options(p) -> None:
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        metavar="HZ",
        help="frame rate of a point-cloud text input (required for one: the text stores none)",
    )
    p.add_argument("--units", default="mm", help="units of a point-cloud text input")
