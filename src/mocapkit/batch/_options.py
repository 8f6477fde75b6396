"""Steps and their options: the batch runs :func:`mocapkit.track.label_file` and
:func:`mocapkit.fill.fill_file`, the functions ``mocapkit label`` and ``mocapkit fill``
call, and passes options to them by name, so that a new option of a command is an option
of the batch too.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from mocapkit.errors import MocapkitError
from mocapkit.fill import fill_file
from mocapkit.track import label_file

__all__ = [
    "STEPS",
    "StepOptions",
    "check_step_options",
    "options_hash",
    "parse_steps",
    "step_keywords",
]

# in the order they run
STEPS: dict[str, Callable[..., dict]] = {"label": label_file, "fill": fill_file}
_NOT_OPTIONS = {"input", "output", "progress"}  # what the batch itself gives


def parse_steps(steps: str | Iterable[str]) -> tuple[str, ...]:
    """``"label,fill"`` or a list: known steps, in the order they run."""
    names = steps.split(",") if isinstance(steps, str) else list(steps)
    names = [n.strip() for n in names if n.strip()]
    unknown = [n for n in names if n not in STEPS]
    if unknown or not names:
        raise MocapkitError(
            f"unknown steps {unknown or names!r}: use {', '.join(STEPS)} (comma-separated)"
        )
    return tuple(s for s in STEPS if s in names)


def step_keywords(step: str) -> dict[str, inspect.Parameter]:
    """The options a step takes, by name."""
    params = inspect.signature(STEPS[step]).parameters
    return {
        n: p
        for n, p in params.items()
        if n not in _NOT_OPTIONS and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
    }


def _type_ok(value, default) -> bool:
    """A value of the default's type (a list, a path or ``None`` default takes anything)."""
    if default is None or default is inspect.Parameter.empty or value is None:
        return True
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, int | float) and not isinstance(value, bool)
    if isinstance(default, str):
        return isinstance(value, str)
    return True


def check_step_options(step: str, options: dict, where: str | os.PathLike | None = None) -> None:
    """Refuse an option the step does not take, or a value not of its default's type."""
    known = step_keywords(step)
    for key, value in options.items():
        if key not in known:
            raise MocapkitError(
                f"unknown {step} option {key!r} (known: {', '.join(sorted(known))})", where
            )
        if not _type_ok(value, known[key].default):
            raise MocapkitError(
                f"{step} option {key!r} must be like {known[key].default!r}, got {value!r}", where
            )


@dataclass
class StepOptions:
    """Options of each step (keyword arguments of its function)."""

    label: dict = field(default_factory=dict)
    fill: dict = field(default_factory=dict)

    def over(self, base: StepOptions) -> StepOptions:
        """These options over ``base``'s."""
        return StepOptions({**base.label, **self.label}, {**base.fill, **self.fill})

    def for_step(self, step: str) -> dict:
        return getattr(self, step)


def _file_hash(path: str | os.PathLike, cache: dict) -> str | None:
    key = os.path.abspath(path)
    if key not in cache:
        try:
            cache[key] = sha256_file(key)
        except OSError:
            cache[key] = None  # the step reports the missing file
    return cache[key]


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file's bytes, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def options_hash(steps: tuple[str, ...], options: StepOptions, cache: dict) -> str:
    """SHA-256 of the steps and their options, template files' contents included."""
    templates = options.label.get("template") or []
    if options.fill.get("template"):
        templates = [*templates, options.fill["template"]]
    doc = {
        "steps": list(steps),
        **{s: options.for_step(s) for s in steps},
        "templates": {str(Path(t)): _file_hash(t, cache) for t in templates},
    }
    text = json.dumps(doc, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()
