"""The one registry of fill methods: name -> function returning a filled copy of a trial.

The methods of :func:`mocapkit.fill.fill` are in it by their names (:data:`DEFAULT_METHODS`),
and each installed LSTM model by its own (``bilstm``, ``lstm``, ``raw-lstm``,
``bilstm-noedge``: :func:`mocapkit.fill.lstm.register_methods`), registered when
:mod:`mocapkit.fill.lstm` is imported and at the latest when the registry is read
(:func:`methods`, :func:`learned_methods`), whatever was imported before. The benchmarks of
:mod:`mocapkit.evaluate.protocols` and ``mocapkit eval fill`` read it from here.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

from mocapkit.fill._fill import METHOD_NAMES, fill
from mocapkit.trial import Trial

# fill()'s methods but its "lstm" (the LSTM models are registered by their own names), in
# the order they are compared, ``auto`` last
DEFAULT_METHODS = tuple(m for m in METHOD_NAMES if m not in ("auto", "lstm")) + ("auto",)


def _fill_with(method: str, trial: Trial, **kwargs) -> Trial:
    return fill(trial, method=method, **kwargs)[0]


METHODS: dict[str, Callable[[Trial], Trial]] = {
    name: partial(_fill_with, name) for name in DEFAULT_METHODS
}


def register_method(name: str, fn: Callable[[Trial], Trial]) -> None:
    """Add (or replace) a method in :data:`METHODS`; ``fn`` returns a filled copy."""
    METHODS[name] = fn


def _register_learned() -> None:
    """Register the installed LSTM models: :mod:`mocapkit.fill.lstm` does on its import
    (once a process, whoever imports it first), into this registry."""
    try:
        import mocapkit.fill.lstm  # noqa: F401
    except ImportError:  # the LSTM package is optional
        pass


def registered_methods() -> dict[str, Callable[[Trial], Trial]]:
    """:data:`METHODS`, the installed LSTM models registered in it."""
    _register_learned()
    return METHODS


def learned_methods(trial: Trial) -> list[str]:
    """The shipped LSTM models whose marker set the trial carries; none without torch.

    They are registered in :data:`METHODS`.
    """
    _register_learned()
    try:
        from mocapkit.fill.lstm import model_matches
        from mocapkit.fill.lstm._evaluate import MODEL_DIRS
    except ImportError:
        return []
    return [
        name for name, path in MODEL_DIRS.items() if name in METHODS and model_matches(trial, path)
    ]
