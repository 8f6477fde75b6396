"""The LSTM models as methods of the fill registry (:data:`mocapkit.fill.METHODS`), which
:mod:`mocapkit.evaluate.protocols` compares.

``bilstm`` is the shipped default model; ``lstm`` (the seed's network on F2) and
``raw-lstm`` (Kucherenko et al. 2018) are the comparison models shipped beside it, trained on
the same data and split, with the same size and number of steps as each other.
``bilstm-noedge`` is the default model without the gap-edge correction.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

from mocapkit.fill.lstm._bundle import DEFAULT_DIR
from mocapkit.trial import Trial

BASELINES_DIR = Path(__file__).resolve().parent / "baselines"
MODEL_DIRS: dict[str, Path] = {
    "bilstm": DEFAULT_DIR,
    "lstm": BASELINES_DIR / "lstm",
    "raw-lstm": BASELINES_DIR / "raw-lstm",
}
_LOADED: dict[Path, object] = {}


def _fill(path: Path, trial: Trial, match_edges: bool = True) -> Trial:
    from mocapkit.fill.lstm._bundle import load_model
    from mocapkit.fill.lstm._infer import fill_lstm

    if path not in _LOADED:
        _LOADED[path] = load_model(path)
    return fill_lstm(trial, model=_LOADED[path], match_edges=match_edges)


def register_methods() -> list[str]:
    """Add the installed LSTM models to the fill registry; returns their names."""
    from mocapkit.fill._registry import register_method

    names = []
    for name, path in MODEL_DIRS.items():
        if (path / "model.pt").is_file():
            register_method(name, partial(_fill, path))
            names.append(name)
    if (DEFAULT_DIR / "model.pt").is_file():
        register_method("bilstm-noedge", partial(_fill, DEFAULT_DIR, match_edges=False))
        names.append("bilstm-noedge")
    return names
