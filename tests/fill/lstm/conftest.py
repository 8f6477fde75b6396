"""Fixtures for the LSTM tests: a tiny model trained in seconds on a synthetic body."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from lstm_testutil import TINY, body_chains, make_body_trial  # noqa: E402

from mocapkit.fill.lstm import TrainOptions, train  # noqa: E402


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory):
    """A one-layer 16-wide bidirectional model trained for 6 steps (about a second)."""
    torch.manual_seed(0)
    trials = [
        make_body_trial(400, rate=100.0, seed=s, n_segments=3, markers_per_segment=3)
        for s in (1, 2)
    ]
    out = tmp_path_factory.mktemp("tiny_lstm")
    return train(
        trials,
        out,
        body_chains(),
        centre_markers=["S0M0", "S0M1", "S0M2"],
        options=TrainOptions(model="bilstm", **TINY),
        progress=False,
    )
