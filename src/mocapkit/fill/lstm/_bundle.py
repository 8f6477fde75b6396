"""A trained model on disk: ``config.json`` (everything but weights) + ``model.pt``
(a state_dict, loaded with ``weights_only=True``: no pickled objects)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.fill.lstm._features import Featurizer
from mocapkit.fill.lstm._skeleton import bone_tree

FORMAT = "mocapkit-lstm"
# model name -> (representation, bidirectional, default bone-loss weight, default inputs)
MODELS: dict[str, tuple[str, bool, float, str]] = {
    "lstm": ("bone", False, 0.0, "zero"),  # the seed: LSTM on F2
    "bilstm": ("bone", True, 0.1, "zero"),  # beyond the seed: both sides, bone loss
    "raw-lstm": ("raw", False, 0.0, "zero"),  # Kucherenko et al. 2018, hips-centred
}
# inputs "interp" (unknown rows pre-filled by linear interpolation, residual output) is an
# option of every model; on the CMU data it helped 0.1 s gaps and hurt 100-600-frame ones.
DEFAULT_DIR = Path(__file__).resolve().parent / "default"
# how bone models place a missing marker (config "decode"): by fitting the predicted
# neighbourhood within 3 bones (up to 6 while fewer than 4 are seen, plus the markers
# rigid with it to 5 mm) and the observed edge poses onto its observed markers, then onto
# its bone lengths, the gap-edge shift fading over 0.3 s, for gaps of 0.05 s or more (see
# Featurizer); models without the key place it from its parent and children
DECODE = {
    "segment_radius": 3,
    "rigid_floor_mm": 10.0,
    "bone_iterations": 20,
    "edge_decay_s": 0.3,
    "fit_min_gap_s": 0.05,
    "edge_poses": True,
    "edge_floor_mm": 3.0,
    "max_radius": 6,
    "min_neighbours": 4,
    "rigid_partner_mm": 5.0,
}


def _torch():
    try:
        import torch
    except ImportError as exc:  # torch is an optional dependency
        raise MocapkitError("the LSTM needs PyTorch: pip install 'mocapkit[lstm]'") from exc
    return torch


@dataclass
class LstmModel:
    """A loaded model: its config, network and feature pipeline.

    Attributes
    ----------
    config : dict
        The content of ``config.json``.
    net : GapLSTM
    featurizer : Featurizer
    path : Path or None
        Directory it was loaded from.
    """

    config: dict
    net: object
    featurizer: Featurizer
    path: Path | None = None

    @property
    def markers(self) -> list[str]:
        return list(self.config["markers"])

    @property
    def name(self) -> str:
        return str(self.config["model"])

    @property
    def rate(self) -> float:
        return float(self.config["rate"])

    @property
    def window(self) -> int:
        return int(self.config["window"])


def make_model(config: dict, state_dict: dict | None = None) -> LstmModel:
    """Build the network and feature pipeline a config describes."""
    from mocapkit.fill.lstm._models import GapLSTM, NetConfig

    markers = [str(m) for m in config["markers"]]
    tree = bone_tree(markers, config.get("chains", []))
    missing = [m for m in config.get("centre_markers", []) if m not in markers]
    if missing:
        raise MocapkitError(f"centre markers {missing} are not in the model's marker set")
    centre = [markers.index(m) for m in config.get("centre_markers", [])] or list(
        range(len(markers))
    )
    reference = np.asarray(config["reference_lengths"], dtype=np.float64)
    if reference.shape != (len(markers),):
        raise MocapkitError(f"{len(reference)} reference lengths for {len(markers)} markers")
    decode = config.get("decode", {})  # older models: parent and children anchors only
    feat = Featurizer(
        config["representation"],
        tree,
        reference,
        centre,
        segment=int(decode.get("segment_radius", 0)),
        rigid_floor=float(decode.get("rigid_floor_mm", 10.0)),
        bone_iterations=int(decode.get("bone_iterations", 0)),
        edge_decay=float(decode.get("edge_decay_s", 0.0)),
        fit_min_gap=float(decode.get("fit_min_gap_s", 0.0)),
        edge_poses=bool(decode.get("edge_poses", False)),
        edge_floor=float(decode.get("edge_floor_mm", 3.0)),
        max_segment=int(decode.get("max_radius", 0)),
        min_neighbours=int(decode.get("min_neighbours", 3)),
        rigid_partner=float(decode.get("rigid_partner_mm", 0.0)),
    )
    net = GapLSTM(NetConfig(**config["net"]))
    if state_dict is not None:
        try:
            net.load_state_dict(state_dict)
        except RuntimeError as exc:
            raise MocapkitError(f"model weights do not fit its config: {exc}") from exc
    net.eval()
    return LstmModel(config, net, feat)


def save_model(model: LstmModel, path: str | Path) -> Path:
    """Write ``config.json`` and ``model.pt`` into directory ``path``."""
    torch = _torch()
    from mocapkit.io import atomic_path

    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    with atomic_path(path / "model.pt") as tmp:
        torch.save(model.net.state_dict(), tmp)
    with atomic_path(path / "config.json") as tmp:
        tmp.write_text(json.dumps(model.config, indent=1, default=float))
    return path


def load_model(path: str | Path | LstmModel | None = None) -> LstmModel:
    """Load a model directory (``None``: the default model shipped with mocapkit)."""
    if isinstance(path, LstmModel):
        return path
    torch = _torch()
    path = DEFAULT_DIR if path is None else Path(path)
    cfg_path, pt_path = path / "config.json", path / "model.pt"
    for p in (cfg_path, pt_path):
        if not p.is_file():
            raise MocapkitError(
                "model file not found (a model directory holds config.json and model.pt)", path=p
            )
    try:
        config = json.loads(cfg_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MocapkitError(f"not a readable model config: {exc}", path=cfg_path) from exc
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise MocapkitError(f"not a {FORMAT} model config", path=cfg_path)
    try:
        state = torch.load(pt_path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        raise MocapkitError(f"cannot read model weights: {exc}", path=pt_path) from exc
    try:
        model = make_model(config, state)
    except (KeyError, TypeError, ValueError) as exc:
        raise MocapkitError(f"incomplete model config: {exc}", path=cfg_path) from exc
    model.path = path
    return model
