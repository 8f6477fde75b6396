"""One direction of dependencies (issue 17): every import statement in ``src/mocapkit``,
at module level or inside a function, goes to its own layer or one below it.

Layers, bottom to top (a module may import its own layer and those below):

0. the shared modules at the package root: ``mocapkit`` itself, ``trial``, ``errors``,
   ``units``, ``gaps``, ``summary``, ``pairs``, ``plot``, ``_backend``, ``_limits`` and the
   compiled ``_core`` (they import only one another: ``summary`` reads ``gaps`` and
   ``trial``, ``plot`` nothing of mocapkit), and ``data``, the sample captures;
1. ``io``;
2. ``template``;
3. ``identify`` (matches templates);
4. ``track`` (tracks identified markers; calibrating a template to a subject lives here:
   it needs identification);
5. ``fill`` (with ``fill.lstm``; it owns the registry of fill methods);
6. ``batch``, ``live``, ``view``: peers above fill that import none of one another;
7. ``evaluate``;
8. ``cli``: nothing imports it, and it is the only importer of ``evaluate``.

Also: no module imports another subpackage's private modules (``mocapkit.x._y`` from
outside ``mocapkit.x``), but for :data:`PRIVATE_ALLOWED`, which may only shrink.
"""

from __future__ import annotations

import ast
from pathlib import Path

import mocapkit

PACKAGE = Path(mocapkit.__file__).resolve().parent

ROOT = {
    "mocapkit",
    "mocapkit.trial",
    "mocapkit.errors",
    "mocapkit.units",
    "mocapkit.gaps",
    "mocapkit.summary",
    "mocapkit.pairs",
    "mocapkit.plot",
    "mocapkit._backend",
    "mocapkit._limits",
    "mocapkit._core",
    "mocapkit._json",
    "mocapkit._geometry",
}
LAYERS = {
    "data": 0,  # the shipped sample captures: files only, readable from any layer
    "io": 1,
    "template": 2,
    "identify": 3,
    "track": 4,
    "fill": 5,
    "batch": 6,
    "live": 6,
    "view": 6,
    "evaluate": 7,
    "cli": 8,
}
PEERS = {"batch", "live", "view"}  # one layer; none imports another

# Imports of another subpackage's private modules left today, (importer, imported): each
# should become a public name of the imported subpackage, and then leave this list.
PRIVATE_ALLOWED = {
    # check_paths (outputs never onto inputs): is_stream and sidecar_path, not exported
    ("mocapkit.cli", "mocapkit.io._atomic"),
    ("mocapkit.cli", "mocapkit.io._sidecar"),
    # `label`: labeler_options (--model, --acceleration, --budget), not exported by track
    ("mocapkit.cli._label", "mocapkit.track._file"),
    # `template show`: image_format, save_figure, format_template, template_summary
    ("mocapkit.cli._template", "mocapkit.template._plot"),
    ("mocapkit.cli._template", "mocapkit.template._show"),
    # `train`: marker_set (the default marker set of a trial) is not exported by fill.lstm
    ("mocapkit.cli._train", "mocapkit.fill.lstm._train"),
    # `view`/`report`: frame_confidence, quality_report, the report page and batch reader
    ("mocapkit.cli._view", "mocapkit.view._meta"),
    ("mocapkit.cli._view", "mocapkit.view._quality"),
    ("mocapkit.cli._view", "mocapkit.view._report"),
}


def _module_name(path: Path) -> tuple[str, bool]:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    is_package = parts[-1] == "__init__"
    if is_package:
        parts.pop()
    return ".".join(parts), is_package


SOURCES = sorted(PACKAGE.rglob("*.py"))
MODULES = {_module_name(p)[0] for p in SOURCES} | {"mocapkit._core"}


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import of mocapkit in ``path``."""
    name, is_package = _module_name(path)
    return _imports_in(path.read_text(encoding="utf-8"), name, is_package)


def _imports_in(source: str, name: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import of mocapkit in the ``source`` of
    module ``name``, wherever it sits (module level, functions, classes, ``if``/``try``):
    relative imports resolved, ``from pkg import mod`` taken as an import of ``pkg.mod``."""
    package = name if is_package else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(source, name)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                assert base, f"{name}:{node.lineno}: relative import beyond the package"
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            for a in node.names:
                sub = f"{module}.{a.name}"
                out.append((node.lineno, sub if sub in MODULES else module))
    return [(line, m) for line, m in out if m == "mocapkit" or m.startswith("mocapkit.")]


IMPORTS = [(_module_name(p)[0], p, line, target) for p in SOURCES for line, target in _imports(p)]


def _subpackage(module: str) -> str | None:
    """``"fill"`` for ``mocapkit.fill.lstm._train``; None for the root modules."""
    if module in ROOT:
        return None
    parts = module.split(".")
    if len(parts) < 2 or parts[1] not in LAYERS:
        raise AssertionError(f"{module}: in no layer; add it to tests/test_layers.py")
    return parts[1]


def _layer(module: str) -> int:
    sub = _subpackage(module)
    return 0 if sub is None else LAYERS[sub]


def _where(path: Path, line: int) -> str:
    return f"{path.relative_to(PACKAGE.parent.parent)}:{line}"


def test_every_module_is_in_a_layer():
    for name in MODULES:
        _layer(name)
    assert len(IMPORTS) > 300  # the walk sees function-level imports too


def test_the_walk_resolves_relative_and_function_level_imports():
    source = (
        "import numpy\n"
        "def f():\n"
        "    from . import _kalman\n"
        "    from ..identify import _hierarchy, identify\n"
        "    import mocapkit.fill.lstm\n"
        "    from mocapkit import _core, __version__\n"
        "class C:\n"
        "    def g(self):\n"
        "        from .. import errors\n"
    )
    got = [m for _, m in _imports_in(source, "mocapkit.track._probe", False)]
    assert got == [
        "mocapkit.track._kalman",
        "mocapkit.identify._hierarchy",
        "mocapkit.identify",
        "mocapkit.fill.lstm",
        "mocapkit._core",
        "mocapkit",
        "mocapkit.errors",
    ]
    assert [m for _, m in _imports_in("from . import _search\n", "mocapkit.identify", True)] == [
        "mocapkit.identify._search"
    ]


def test_each_layer_imports_only_the_layers_below():
    bad = []
    for importer, path, line, target in IMPORTS:
        a, b = _subpackage(importer), _subpackage(target)
        if a == b:
            continue
        if _layer(target) > _layer(importer):
            bad.append(
                f"{_where(path, line)}: {importer} ({a or 'root'}) imports {target} "
                f"({b}), a layer above it"
            )
        elif a in PEERS and b in PEERS:
            bad.append(f"{_where(path, line)}: {importer} imports its peer {target}")
    assert not bad, "\n".join(bad)


def test_nothing_imports_cli_and_only_cli_imports_evaluate():
    bad = [
        f"{_where(path, line)}: {importer} imports {target}"
        for importer, path, line, target in IMPORTS
        if (_subpackage(target) == "cli" and _subpackage(importer) != "cli")
        or (_subpackage(target) == "evaluate" and _subpackage(importer) not in ("cli", "evaluate"))
    ]
    assert not bad, "\n".join(bad)


def _private_across(importer: str, target: str) -> bool:
    """Whether ``target`` is a private module of a subpackage other than the importer's
    (the root's ``_backend``, ``_limits`` and ``_core`` are shared by all)."""
    sub = _subpackage(target)
    return (
        sub is not None
        and sub != _subpackage(importer)
        and any(p.startswith("_") for p in target.split(".")[2:])
    )


def test_no_imports_of_another_subpackages_private_modules():
    found = {
        (importer, target): _where(path, line)
        for importer, path, line, target in reversed(IMPORTS)
        if _private_across(importer, target)
    }
    new = sorted(
        f"{where}: {importer} imports {target}"
        for (importer, target), where in found.items()
        if (importer, target) not in PRIVATE_ALLOWED
    )
    assert not new, (
        "imports of private modules of another subpackage (export a public "
        "name instead):\n" + "\n".join(new)
    )
    gone = sorted(PRIVATE_ALLOWED - set(found))
    assert not gone, f"no longer imported: remove from PRIVATE_ALLOWED: {gone}"


def test_the_allow_list_names_modules_that_exist():
    missing = sorted(m for pair in PRIVATE_ALLOWED for m in pair if m not in MODULES)
    assert not missing, missing
