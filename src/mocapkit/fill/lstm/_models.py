"""The networks: the seed's LSTM, the raw-coordinate baseline and the bidirectional model.

All three are one module, :class:`GapLSTM`, that maps a corrupted sequence to the clean
one (Eq. 6, ``x ~ C^-1(x_bar)``).  Its input per frame is the normalised features of every
marker (zero where unknown) and a 0/1 flag per marker saying which rows are unknown; its
output is the normalised features of every marker; with ``residual`` it is the input plus a
correction, for inputs whose unknown rows are already interpolated (a residual on zero
inputs was tried and learned the hidden rows more slowly).  The normalisation statistics are
buffers, so they travel in the state_dict.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from mocapkit.fill.lstm._bundle import MODELS  # noqa: F401  (re-exported)


@dataclass
class NetConfig:
    """Shape of a :class:`GapLSTM` (saved in a model's ``config.json``)."""

    n_markers: int
    width: int = 128
    depth: int = 2
    bidirectional: bool = True
    dropout: float = 0.0
    residual: bool = False  # output = input + correction (with interpolated inputs)
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


class GapLSTM(nn.Module):
    """LSTM from corrupted to clean marker features.

    Parameters
    ----------
    config : NetConfig
    """

    def __init__(self, config: NetConfig):
        super().__init__()
        self.config = config
        m = config.n_markers
        self.lstm = nn.LSTM(
            4 * m,
            config.width,
            config.depth,
            batch_first=True,
            bidirectional=config.bidirectional,
            dropout=config.dropout if config.depth > 1 else 0.0,
        )
        self.head = nn.Linear(config.width * (2 if config.bidirectional else 1), 3 * m)
        self.register_buffer("mean", torch.zeros(3 * m, dtype=torch.float32))
        self.register_buffer("std", torch.ones(3 * m, dtype=torch.float32))

    def forward(self, x: torch.Tensor, unknown: torch.Tensor) -> torch.Tensor:
        """Predict clean normalised features.

        Parameters
        ----------
        x : (B, T, 3M) tensor
            Normalised features, zero where unknown.
        unknown : (B, T, M) tensor
            1 where a marker's row is unknown.

        Returns
        -------
        (B, T, 3M) tensor
        """
        h, _ = self.lstm(torch.cat([x, unknown], dim=2))
        y = self.head(h)
        return x + y if self.config.residual else y

    def normalize(self, features: torch.Tensor) -> torch.Tensor:
        return (features - self.mean) / self.std

    def denormalize(self, z: torch.Tensor) -> torch.Tensor:
        return z * self.std + self.mean
