"""The one Kabsch of mocapkit (``mocapkit._geometry``, issue 17): the copies it replaced
(identify's ``rigid_align``, fill's ``kabsch``, template symmetry's rotation/reflection,
CPD's rigid step in track) kept here verbatim as references, old against new on random,
degenerate (colinear, coplanar, coincident) and reflected sets; the weighted fit against
the NumPy reference of the batched fits and their C++ twin."""

from __future__ import annotations

import numpy as np
import pytest

from _marks import needs_core
from mocapkit._backend import backend
from mocapkit._geometry import (
    kabsch_rotations,
    kabsch_svd,
    rigid_align,
    rigid_fits,
    rigid_fits_numpy,
)

KINDS = ("general", "colinear", "planar", "coincident", "mirrored")


# -- the copies as they were before issue 17 --------------------------------------------


def old_identify_rigid_align(src, dst):
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    H = (src - cs).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cd - R @ cs


def old_fill_kabsch(src, dst):
    src, dst = np.broadcast_arrays(np.asarray(src, float), np.asarray(dst, float))
    cs, cd = src.mean(axis=-2), dst.mean(axis=-2)
    h = np.einsum("...ki,...kj->...ij", src - cs[..., None, :], dst - cd[..., None, :])
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.swapaxes(-1, -2) @ u.swapaxes(-1, -2)))
    d = np.where(d == 0, 1.0, d)
    fix = np.ones(h.shape[:-2] + (3,))
    fix[..., 2] = d
    r = vt.swapaxes(-1, -2) @ (fix[..., :, None] * u.swapaxes(-1, -2))
    t = cd - np.einsum("...ij,...j->...i", r, cs)
    return r, t


def old_symmetry_fits(a, b):
    """Row-vector rotation and reflection of template._symmetry.rigid_motion."""
    u, _, vt = np.linalg.svd(a.T @ b)
    out = {}
    for sign in (1.0, -1.0):
        s = sign * np.sign(np.linalg.det(u @ vt)) or sign
        out[sign] = u @ np.diag([1.0, 1.0, s]) @ vt
    return out


def old_cpd_rotation(a):
    u, _, vt = np.linalg.svd(a)
    c = np.diag([1.0, 1.0, np.linalg.det(u @ vt)])
    return u @ c @ vt


# -- data ---------------------------------------------------------------------------------


def _pair(rng, k, kind):
    s = rng.normal(size=(k, 3)) * 100.0
    if kind == "colinear":
        s = np.outer(rng.normal(size=k), rng.normal(size=3)) * 100.0
    elif kind == "planar":
        s[:, 2] = 0.0
    elif kind == "coincident":
        s[:] = s[0]
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    d = s @ R.T + rng.normal(size=3) * 50.0 + rng.normal(size=(k, 3)) * 0.5
    if kind == "mirrored":
        d = d * [1.0, 1.0, -1.0]
    return s, d


def _rms(R, t, src, dst, w=None):
    e = ((np.einsum("...ij,...kj->...ki", R, src) + t[..., None, :] - dst) ** 2).sum(axis=-1)
    return np.sqrt(e.mean(axis=-1) if w is None else (w * e).sum(axis=-1) / w.sum(axis=-1))


def _assert_proper(R):
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(
        R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )


def _assert_same_fit(new, old, src, dst, kind):
    """Same rotation and translation; for a colinear set (the turn about its line is not
    determined) the same residual instead, both proper rotations."""
    if kind == "colinear":
        _assert_proper(new[0])
        np.testing.assert_allclose(
            _rms(*new, src, dst), _rms(*old, src, dst), rtol=1e-9, atol=1e-9
        )
        return
    np.testing.assert_allclose(new[0], old[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(new[1], old[1], rtol=0, atol=1e-9)


# -- old against new ----------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("k", [3, 4, 7, 20])
def test_rigid_align_is_identify_s_old_copy(k, kind):
    rng = np.random.default_rng([k, KINDS.index(kind)])
    for _ in range(10):
        src, dst = _pair(rng, k, kind)
        new, old = rigid_align(src, dst), old_identify_rigid_align(src, dst)
        # the same operations in the same order: equal to the last bit
        np.testing.assert_array_equal(new[0], old[0])
        np.testing.assert_array_equal(new[1], old[1])


@pytest.mark.parametrize("kind", KINDS)
def test_rigid_align_is_fill_s_old_batched_copy(kind):
    rng = np.random.default_rng(KINDS.index(kind))
    pairs = [_pair(rng, 6, kind) for _ in range(40)]
    src, dst = np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
    new, old = rigid_align(src, dst), old_fill_kabsch(src, dst)
    for i in range(len(src)):
        _assert_same_fit((new[0][i], new[1][i]), (old[0][i], old[1][i]), src[i], dst[i], kind)
    # one shape broadcast against many frames (as the rigid fill calls it)
    new, old = rigid_align(src[0], dst), old_fill_kabsch(src[0], dst)
    assert new[0].shape == (40, 3, 3) and new[1].shape == (40, 3)
    for i in range(len(dst)):
        _assert_same_fit((new[0][i], new[1][i]), (old[0][i], old[1][i]), src[0], dst[i], kind)


@pytest.mark.parametrize("kind", KINDS)
def test_kabsch_svd_is_template_symmetry_s_old_rotation_and_reflection(kind):
    rng = np.random.default_rng(10 + KINDS.index(kind))
    for _ in range(20):
        a, b = _pair(rng, 5, kind)
        a, b = a - a.mean(axis=0), b - b.mean(axis=0)
        old = old_symmetry_fits(a, b)
        for sign in (1.0, -1.0):
            r = kabsch_svd(a.T @ b, sign)
            np.testing.assert_allclose(np.linalg.det(r), sign, atol=1e-12)
            rms_new = np.sqrt(((a @ r.T - b) ** 2).sum(axis=1).mean())
            rms_old = np.sqrt(((a @ old[sign] - b) ** 2).sum(axis=1).mean())
            np.testing.assert_allclose(rms_new, rms_old, rtol=1e-12, atol=1e-9)
            if kind != "colinear":
                np.testing.assert_allclose(r.T, old[sign], rtol=0, atol=1e-12)


def test_kabsch_svd_is_cpd_s_old_rigid_step():
    """CPD's M-step: the weighted Kabsch rotation of the template ``y`` onto the frame
    ``x`` under the posterior ``p``: A = X^T P^T Y (centred), R = U diag(1, 1, det(U V^T))
    V^T; the only difference, det against its sign, is of rounding size."""
    rng = np.random.default_rng(4)
    for trial in range(50):
        x, y = rng.normal(size=(30, 3)), rng.normal(size=(20, 3))
        if trial % 5 == 0:
            y[:, 2] = 0.0  # a flat template
        p = rng.uniform(size=(20, 30)) ** 4
        n_p = p.sum()
        xh, yh = x - p.sum(axis=0) @ x / n_p, y - p.sum(axis=1) @ y / n_p
        a = xh.T @ p.T @ yh
        np.testing.assert_allclose(kabsch_svd(a.T), old_cpd_rotation(a), rtol=0, atol=1e-12)


# -- the fit itself -----------------------------------------------------------------------


def test_rigid_align_recovers_a_transform_and_never_reflects():
    rng = np.random.default_rng(2)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    src = rng.normal(size=(3, 3)) * 100.0  # three points: the fewest that fix it
    R_hat, t_hat = rigid_align(src, src @ R.T + [1.0, -2.0, 3.0])
    np.testing.assert_allclose(R_hat, R, atol=1e-12)
    np.testing.assert_allclose(t_hat, [1.0, -2.0, 3.0], atol=1e-10)
    mirror = src * [1.0, 1.0, -1.0]
    _assert_proper(rigid_align(src, mirror)[0])  # the best rotation, not the mirror
    pts = rng.normal(size=(8, 3))
    R_hat, t_hat = rigid_align(pts, pts)  # the identity, also for one coincident point
    np.testing.assert_allclose(R_hat, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rigid_align(pts[:1], pts[:1] + 5.0)[1], [5.0] * 3)


def test_kabsch_svd_is_the_best_rotation_and_the_best_reflection():
    rng = np.random.default_rng(6)
    H = rng.normal(size=(200, 3, 3))
    Q = np.linalg.qr(rng.normal(size=(200, 3, 3)))[0]
    Q *= np.sign(np.linalg.det(Q))[:, None, None]  # random rotations
    for sign, others in ((1.0, Q), (-1.0, -Q)):
        R = kabsch_svd(H, sign)
        np.testing.assert_allclose(np.linalg.det(R), sign, atol=1e-12)
        best = np.einsum("nij,nji->n", R, H)  # trace(R H)
        assert (best >= np.einsum("nij,nji->n", others, H) - 1e-12).all()
    both = kabsch_svd(np.stack([H[0], H[0]]), np.array([1.0, -1.0]))
    np.testing.assert_allclose(both, [kabsch_svd(H[0]), kabsch_svd(H[0], -1.0)], atol=1e-15)


def test_uniform_weights_are_the_unweighted_fit():
    rng = np.random.default_rng(7)
    src = rng.normal(size=(10, 5, 3))
    dst = src @ np.linalg.qr(rng.normal(size=(3, 3)))[0] + rng.normal(size=(10, 5, 3))
    for w in (np.ones(5), np.full((10, 5), 3.0)):
        for a, b in zip(rigid_align(src, dst, w), rigid_align(src, dst), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-12)


def _weighted_case(n=300, S=7, seed=5):
    """The fits of rigid_fits' parity test: planar, reflected and degenerate rows, zero
    weights; weights sum to 1 per fit."""
    rng = np.random.default_rng(seed)
    R_true = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    P = rng.normal(size=(n, S, 3)) * [100.0, 80.0, 30.0]
    P[:20, :, 2] = 0.0  # planar
    P[60:70] = np.outer(rng.normal(size=S), [3.0, 1.0, 2.0])  # colinear
    Y = P @ np.swapaxes(R_true, 1, 2) + rng.normal(size=(n, S, 3)) + [500.0, 0.0, 900.0]
    Y[20:40] = -Y[20:40]  # reflected
    P[40], Y[40] = 0.0, 1.0  # degenerate
    w = rng.uniform(0.0, 1.0, size=(n, S))
    w[50:60, :3] = 0.0  # neighbours not seen
    return P, Y, w / w.sum(axis=1, keepdims=True)


def test_weighted_rigid_align_is_the_numpy_reference_of_the_batched_fits():
    """``rigid_fits_numpy`` returns where the fit takes the origin of ``P``: ``t``."""
    P, Y, w = _weighted_case()
    R, t = rigid_align(P, Y, w)
    _assert_proper(R)
    out, res = rigid_fits_numpy(P, Y, w)
    np.testing.assert_allclose(t, out, atol=1e-8)
    np.testing.assert_allclose(_rms(R, t, P, Y, w), res, atol=1e-8)
    H = np.swapaxes(w[..., None] * (P - (w[:, None] @ P)), 1, 2) @ Y
    fixed = np.r_[0:60, 70 : len(P)]  # colinear rows: the turn about the line is free
    np.testing.assert_allclose(R[fixed], kabsch_rotations(H)[fixed], atol=1e-9)


@needs_core
def test_weighted_rigid_align_is_the_cpp_twin(monkeypatch):
    P, Y, w = _weighted_case(seed=8)
    out, res = rigid_fits(P, Y, w)  # the C++ Newton fits (the SVD for the rows it leaves)
    R, t = rigid_align(P, Y, w)
    np.testing.assert_allclose(out, t, atol=1e-8)
    np.testing.assert_allclose(res, _rms(R, t, P, Y, w), atol=1e-8)
    with backend("python"):
        np.testing.assert_allclose(rigid_fits(P, Y, w)[0], t, atol=1e-8)
