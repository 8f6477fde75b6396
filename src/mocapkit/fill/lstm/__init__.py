"""Missing-marker reconstruction with the seed's bone-length representation and LSTMs.

The representation (Algorithm 2, Eqs. 1-5 of Li et al. 2021) needs only NumPy; the
networks, training and filling need PyTorch (``pip install 'mocapkit[lstm]'``).  A model
for the CMU 41-marker set ships with the package and is used when no model is given.
"""

from mocapkit.fill.lstm._bundle import DEFAULT_DIR, LstmModel, load_model, save_model
from mocapkit.fill.lstm._infer import fill_lstm, model_matches
from mocapkit.fill.lstm._representation import (
    BoneEncoding,
    bone_lengths,
    decode,
    encode,
    inherit_signs,
    integrate,
    local_differences,
    signed_sqrt,
    signed_square,
    standardize_bones,
)
from mocapkit.fill.lstm._skeleton import (
    CMU41_CENTRE,
    CMU41_CHAINS,
    CMU41_MARKERS,
    BoneTree,
    bone_tree,
)
from mocapkit.fill.lstm._train import TrainOptions, train

__all__ = [
    "CMU41_CENTRE",
    "CMU41_CHAINS",
    "CMU41_MARKERS",
    "DEFAULT_DIR",
    "BoneEncoding",
    "BoneTree",
    "LstmModel",
    "TrainOptions",
    "bone_lengths",
    "bone_tree",
    "decode",
    "encode",
    "fill_lstm",
    "inherit_signs",
    "integrate",
    "load_model",
    "local_differences",
    "model_matches",
    "save_model",
    "signed_sqrt",
    "signed_square",
    "standardize_bones",
    "register_methods",
    "train",
]

from mocapkit.fill.lstm._evaluate import register_methods  # noqa: E402

register_methods()
