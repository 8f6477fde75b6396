"""The one registry of fill methods (issue 17): owned by :mod:`mocapkit.fill`, read by the
benchmarks and ``mocapkit eval fill``, complete whatever was imported before."""

from __future__ import annotations

import subprocess
import sys

import mocapkit.fill
from mocapkit.evaluate import protocols


def test_evaluate_reads_the_fill_registry():
    assert protocols.METHODS is mocapkit.fill.METHODS
    assert protocols.register_method is mocapkit.fill.register_method
    assert protocols.learned_methods is mocapkit.fill.learned_methods
    assert protocols.DEFAULT_METHODS == (
        "linear",
        "spline",
        "woltring",
        "pattern",
        "rigid",
        "pca",
        "average",
        "auto",
    )
    assert set(protocols.DEFAULT_METHODS) <= set(mocapkit.fill.METHOD_NAMES)
    assert set(protocols.DEFAULT_METHODS) <= set(mocapkit.fill.registered_methods())


def test_the_learned_models_are_registered_without_importing_fill_lstm_first():
    """A fresh process that imports only the registry finds the shipped LSTM models (before,
    they were known only once something had imported mocapkit.fill.lstm)."""
    code = (
        "import sys\n"
        "from mocapkit.fill import registered_methods\n"
        "assert 'mocapkit.fill.lstm' not in sys.modules\n"
        "names = list(registered_methods())\n"
        "from mocapkit.fill.lstm._evaluate import MODEL_DIRS\n"
        "shipped = [n for n, p in MODEL_DIRS.items() if (p / 'model.pt').is_file()]\n"
        "assert shipped and all(n in names for n in shipped), (shipped, names)\n"
        "assert 'torch' not in sys.modules\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
