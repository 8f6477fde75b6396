"""The batch manifest: a TOML file giving what differs per subject or per trial.

Defaults sit at the top and are overridden per folder, then per trial (deepest last)::

    inputs = ["raw"]                   # files, folders, globs (relative to this file)
    steps = ["label", "fill"]
    template = ["templates/adult.toml"]
    max-gap = 600

    [folder."S07"]                     # every trial under raw/S07/
    template = ["templates/S07.toml"]

    [trial."S07/walk02.c3d"]
    subjects = 2
    fill = { method = "spline" }

A key names an option of ``mocapkit label`` or ``mocapkit fill`` (``max-gap`` or
``max_gap``) and goes to every step that takes it (``rate`` to both); ``template`` is the
labeling templates. A ``label`` or ``fill`` table gives options to that step alone (``fill =
{ template = "T.toml" }`` for the fill's template). Folder and trial keys are paths relative
to the inputs' root, as in the output folder.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from mocapkit.batch._options import STEPS, StepOptions, check_step_options, step_keywords
from mocapkit.errors import InputFileError, MocapkitError

__all__ = ["Manifest", "read_manifest"]

_TOP = {"inputs", "steps", "folder", "trial"}


@dataclass
class Manifest:
    """A parsed manifest.

    Attributes
    ----------
    path : Path
    inputs : list of str
        Resolved against the manifest's folder.
    steps : list of str or None
    defaults : StepOptions
    folders, trials : dict of str to StepOptions
        Keyed by path relative to the inputs' root.
    """

    path: Path
    inputs: list[str] = field(default_factory=list)
    steps: list[str] | None = None
    defaults: StepOptions = field(default_factory=StepOptions)
    folders: dict[str, StepOptions] = field(default_factory=dict)
    trials: dict[str, StepOptions] = field(default_factory=dict)

    def options_for(self, rel: PurePosixPath, over: StepOptions | None = None) -> StepOptions:
        """Options of the trial at ``rel``: defaults, then ``over`` (the command line's),
        then its folders from the shallowest, then the trial's own."""
        opts = self.defaults if over is None else over.over(self.defaults)
        for folder in sorted(self.folders, key=lambda f: len(PurePosixPath(f).parts)):
            if PurePosixPath(folder) in rel.parents:
                opts = self.folders[folder].over(opts)
        if str(rel) in self.trials:
            opts = self.trials[str(rel)].over(opts)
        return opts


def _key(name: str) -> str:
    return name.replace("-", "_")


def _resolve_paths(step: str, opts: dict, base: Path) -> dict:
    """Template paths are relative to the manifest's folder; labeling takes a list."""
    if "template" in opts and opts["template"] is not None:
        value = opts["template"]
        if step == "label":
            value = [value] if isinstance(value, str) else list(value)
            value = [str(base / v) for v in value]
        else:
            value = str(base / value)
        opts = {**opts, "template": value}
    return opts


def _section(table: dict, where: str, path: Path) -> StepOptions:
    """The options of one section: flat keys to every step taking them, step tables."""
    out = StepOptions()
    for name, value in table.items():
        key = _key(name)
        if key in STEPS:
            if not isinstance(value, dict):
                raise MocapkitError(f"{where}: {name} must be a table of options", path)
            out.for_step(key).update({_key(k): v for k, v in value.items()})
            continue
        steps = ["label"] if key == "template" else [s for s in STEPS if key in step_keywords(s)]
        if not steps:
            raise MocapkitError(f"{where}: unknown option {name!r}", path)
        for s in steps:
            out.for_step(s)[key] = value
    for s in STEPS:
        check_step_options(s, out.for_step(s), f"{path} {where}")
        setattr(out, s, _resolve_paths(s, out.for_step(s), path.parent))
    return out


def _subsections(doc: dict, name: str, path: Path) -> dict[str, StepOptions]:
    tables = doc.get(name, {})
    if not isinstance(tables, dict) or not all(isinstance(v, dict) for v in tables.values()):
        raise MocapkitError(f'[{name}."PATH"] sections must be tables of options', path)
    return {str(PurePosixPath(k)): _section(v, f"[{name}.{k!r}]", path) for k, v in tables.items()}


def read_manifest(path: str | os.PathLike) -> Manifest:
    """Read a batch manifest.

    Raises
    ------
    MocapkitError
        Unreadable TOML, an unknown option or a value of the wrong type, naming the file.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except OSError as exc:
        raise InputFileError(f"cannot read ({exc.strerror or exc})", path) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputFileError(f"not valid TOML ({exc})", path) from None
    inputs = doc.get("inputs", [])
    inputs = [inputs] if isinstance(inputs, str) else inputs
    if not isinstance(inputs, list) or not all(isinstance(i, str) for i in inputs):
        raise MocapkitError("inputs must be a list of paths or globs", path)
    steps = doc.get("steps")
    if steps is not None and not (isinstance(steps, list | str)):
        raise MocapkitError('steps must be a list such as ["label", "fill"]', path)
    defaults = _section({k: v for k, v in doc.items() if k not in _TOP}, "top", path)
    return Manifest(
        path=path,
        inputs=[str(path.parent / i) for i in inputs],
        steps=steps,
        defaults=defaults,
        folders=_subsections(doc, "folder", path),
        trials=_subsections(doc, "trial", path),
    )
