"""The seed's bone-length representation (section III.B.1, Algorithm 2, Eqs. 1-5).

A pose is rewritten bone by bone: the bone lengths are standardised along each chain to
reference lengths ``L`` (Algorithm 2), coordinates become local differences along the bones
(``F1 = E F``) and are squared with their signs kept (``F2 = sign(F1) * F1**2``, Eq. 3), so
that ``sum(|F2|)`` over a bone's x, y, z is its squared length (Eq. 4).  The inverse (Eq. 5)
is exact: ``F = E^-1 (sign(F1) * sqrt(|F2|))``, and undoing the standardisation restores the
per-frame lengths.  All functions work on (F, M, 3) arrays; rows follow a :class:`BoneTree`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocapkit.fill.lstm._skeleton import BoneTree


def local_differences(F: np.ndarray, tree: BoneTree) -> np.ndarray:
    """``F1 = E F``: each marker minus its parent; roots keep their coordinates.

    Parameters
    ----------
    F : (N, M, 3) ndarray
    tree : BoneTree

    Returns
    -------
    F1 : (N, M, 3) ndarray
    """
    parent = np.take(F, np.maximum(tree.parent, 0), axis=1)
    parent[:, ~tree.bones] = 0.0  # roots are measured from the origin
    return F - parent


def integrate(F1: np.ndarray, tree: BoneTree) -> np.ndarray:
    """``F = E^-1 F1``: accumulate local differences from the roots outwards."""
    D = np.moveaxis(F1, 1, 0)  # marker-major: each marker's rows are contiguous
    F = np.empty_like(D)
    for k in tree.order:
        p = tree.parent[k]
        F[k] = D[k] if p < 0 else F[p] + D[k]
    return np.moveaxis(F, 0, 1)


def signed_square(F1: np.ndarray) -> np.ndarray:
    """Eq. 3: ``F2 = sign(F1) * F1**2`` (the Hadamard square keeping the sign)."""
    return np.sign(F1) * F1 * F1


def signed_sqrt(F2: np.ndarray, signs: np.ndarray | None = None) -> np.ndarray:
    """Inverse of Eq. 3: ``F1 = sign(F1) * sqrt(sign(F1) * F2)``.

    ``signs`` are the signs of F1 (the sign of F2 when omitted).  A missing marker has no
    sign of its own and takes it from the adjacent frame (:func:`inherit_signs`).
    """
    s = np.sign(F2) if signs is None else signs
    return s * np.sqrt(np.abs(F2))


def inherit_signs(signs: np.ndarray, missing: np.ndarray) -> np.ndarray:
    """Give each missing row the signs of the nearest earlier frame (later at the start).

    Parameters
    ----------
    signs : (N, M, 3) ndarray
    missing : (N, M) ndarray of bool

    Returns
    -------
    (N, M, 3) ndarray, zero where a row never has a sign.
    """
    n = len(signs)
    idx = np.where(~missing, np.arange(n)[:, None], -1)
    prev = np.maximum.accumulate(idx, axis=0)  # last observed frame <= t
    nxt = np.where(~missing, np.arange(n)[:, None], n)
    nxt = np.minimum.accumulate(nxt[::-1], axis=0)[::-1]  # first observed frame >= t
    src = np.where(prev >= 0, prev, nxt)
    found = src < n
    cols = np.broadcast_to(np.arange(signs.shape[1]), src.shape)
    out = np.zeros_like(signs)
    out[found] = signs[src[found], cols[found]]
    return out


def bone_lengths(Y: np.ndarray, tree: BoneTree) -> np.ndarray:
    """(N, M) length of the bone ending at each marker, per frame (NaN for roots)."""
    d = np.linalg.norm(local_differences(Y, tree), axis=2)
    d[:, ~tree.bones] = np.nan
    return d


def standardize_bones(
    Y: np.ndarray, tree: BoneTree, reference: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 2: move every marker so that each bone has its reference length.

    Along each chain, with ``dy_1 = 0`` at the root::

        y^s_k = y^i_{k-1} + dy_{k-1} + (y^i_k - y^i_{k-1}) / |y^i_k - y^i_{k-1}| * L_{k,k-1}   (1)
        dy_k  = y^s_k - y^i_k                                                                (2)

    Parameters
    ----------
    Y : (N, M, 3) ndarray
        Initial coordinates ``y^i``; NaN rows stay NaN.
    tree : BoneTree
    reference : (M,) ndarray
        Reference length ``L`` of the bone ending at each marker (ignored for roots).

    Returns
    -------
    Ys : (N, M, 3) ndarray
        Standardised coordinates ``y^s``.
    dY : (N, M, 3) ndarray
        The shifts ``dy`` of Eq. 2, so that ``Y = Ys - dY``.
    """
    Ys = np.empty_like(Y)
    dY = np.zeros_like(Y)
    for k in tree.order:
        p = tree.parent[k]
        if p < 0:
            Ys[:, k] = Y[:, k]  # y^s_1 = y^i_1, dy_1 = 0
            continue
        bone = Y[:, k] - Y[:, p]
        with np.errstate(invalid="ignore", divide="ignore"):
            u = bone / np.linalg.norm(bone, axis=1, keepdims=True)
        Ys[:, k] = Y[:, p] + dY[:, p] + u * reference[k]  # Eq. 1
        dY[:, k] = Ys[:, k] - Y[:, k]  # Eq. 2
    return Ys, dY


@dataclass
class BoneEncoding:
    """The representation of a trial and what its exact inverse needs.

    Attributes
    ----------
    f2 : (N, M, 3) ndarray
        ``F2`` of the standardised pose, NaN where a row is unknown.
    signs : (N, M, 3) ndarray
        ``sign(F1)``; unknown rows inherit the adjacent frame's signs.
    lengths : (N, M) ndarray
        Actual length of each bone per frame (NaN for roots and unknown bones), which
        undoes the standardisation.
    known : (N, M) ndarray of bool
        True where a row of F2 is known (the marker and its parent are observed).
    """

    f2: np.ndarray
    signs: np.ndarray
    lengths: np.ndarray
    known: np.ndarray


def standardized_f1(Y: np.ndarray, tree: BoneTree, reference: np.ndarray) -> np.ndarray:
    """``F1 = E Ys`` of the standardised pose, without building ``Ys``.

    Along a chain Eq. 1 gives ``y^s_k - y^s_{k-1} = L_k u_k`` with ``u_k`` the unit vector
    of the original bone, so the local differences of the standardised pose are the bone
    directions scaled to the reference lengths (equal to
    ``local_differences(standardize_bones(Y)[0])``, and much faster).
    """
    F1 = local_differences(Y, tree)
    with np.errstate(invalid="ignore", divide="ignore"):
        norm = np.sqrt(np.einsum("nmi,nmi->nm", F1, F1))
        scale = np.where(tree.bones, reference / norm, 1.0)  # u_k L_k
    return F1 * scale[..., None]


def encode(Y: np.ndarray, tree: BoneTree, reference: np.ndarray) -> BoneEncoding:
    """Positions to ``F2`` (Algorithm 2, then Eqs. 1-3).

    Parameters
    ----------
    Y : (N, M, 3) ndarray
        Coordinates, already relative to the chosen origin; NaN where missing.
    tree : BoneTree
    reference : (M,) ndarray
        Reference bone lengths ``L``.
    """
    F1 = standardized_f1(Y, tree, reference)  # F1 = E F
    known = ~np.isnan(F1).any(axis=2)
    signs = inherit_signs(np.sign(np.nan_to_num(F1)), ~known)
    return BoneEncoding(signed_square(F1), signs, bone_lengths(Y, tree), known)


def unit_bones(
    f2: np.ndarray, tree: BoneTree, signs: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Split ``F1 = sign(F1) sqrt(|F2|)`` into bone directions and root coordinates.

    Returns
    -------
    F1 : (N, M, 3) ndarray
        Local differences; bone rows are scaled to unit length, which restores Eq. 4 for
        a prediction that does not satisfy it exactly.
    norm : (N, M) ndarray
        Length of each F1 row before the scaling.
    """
    F1 = signed_sqrt(f2, signs)
    norm = np.linalg.norm(F1, axis=2)
    bones = tree.bones
    with np.errstate(invalid="ignore", divide="ignore"):
        F1[:, bones] /= norm[:, bones, None]
    return F1, norm


def decode(
    f2: np.ndarray, tree: BoneTree, lengths: np.ndarray, signs: np.ndarray | None = None
) -> np.ndarray:
    """Exact inverse (Eq. 5, then undoing Algorithm 2): ``F2`` back to positions.

    Each bone keeps the direction of ``sign(F1) sqrt(|F2|)`` and gets back its actual length
    ``lengths`` (which is what subtracting the shifts ``dy`` of Eq. 2 amounts to).

    Parameters
    ----------
    f2 : (N, M, 3) ndarray
    tree : BoneTree
    lengths : (N, M) ndarray
        Length to give each bone (roots ignored).
    signs : (N, M, 3) ndarray, optional
        Signs of F1; the signs of ``f2`` when omitted.

    Returns
    -------
    Y : (N, M, 3) ndarray
    """
    F1, _ = unit_bones(f2, tree, signs)
    bones = tree.bones
    F1[:, bones] *= lengths[:, bones, None]
    return integrate(F1, tree)  # F = E^-1 F1
