"""PCA reconstruction from all markers (Gløersen & Federolf 2016), distance weighted.

The marker intercorrelations are learned from the frames where the missing marker and its
predictors are all present. Coordinates are centred and weighted by each marker's distance
to the missing one (near markers count more), and the missing coordinates are the
posterior mean of a probabilistic PCA given the observed ones: with the kept components
``V`` (prior score variances ``Lambda``) and the residual variance ``sigma^2``,

    z = (V_o' V_o + sigma^2 Lambda^-1)^-1 V_o' y_o,     y_m = V_m z,

which is the least-squares projection of Gløersen & Federolf, regularised where the
observed markers barely constrain a component.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_MAX_TRAIN = 4000  # training frames, sampled evenly
_MIN_TRAIN = 30
_MAX_PREDICTORS = 24  # nearest markers used: far ones carry little weight anyway
_ENERGY = 0.9999  # weighted variance kept
_MAX_COMPONENTS = 40


@dataclass
class PCAModel:
    """Trained model for one missing marker and one set of predictor markers.

    ``cols`` lists the markers, the missing one first; coordinate arrays are flat
    ``(3 * len(cols),)`` in marker-major order.
    """

    cols: np.ndarray
    mean: np.ndarray
    weight: np.ndarray
    basis: np.ndarray  # (P, k)
    prior: np.ndarray  # (k,) score variances
    noise: float

    def predict(self, obs: np.ndarray) -> np.ndarray:
        """(L, 3) missing marker from ``obs`` (L, len(cols) - 1, 3), its predictors."""
        y_o = (obs.reshape(len(obs), -1) - self.mean[3:]) * self.weight[3:]
        v_o, v_m = self.basis[3:], self.basis[:3]
        a = v_o.T @ v_o + self.noise * np.diag(1.0 / self.prior)
        z = np.linalg.solve(a, v_o.T @ y_o.T)  # (k, L)
        return (v_m @ z).T / self.weight[:3] + self.mean[:3]


def pca_from_moments(
    mean: np.ndarray,
    cov: np.ndarray,
    distance: np.ndarray,
    scale: float | None = None,
    energy: float | None = None,
) -> PCAModel | None:
    """A :class:`PCAModel` from the mean ``(P,)`` and covariance ``(P, P)`` of the flat
    coordinates (missing marker first), with ``distance`` ``(P / 3,)`` to it."""
    energy = _ENERGY if energy is None else energy
    k = len(distance)
    d0 = float(np.median(distance[1:])) if scale is None else float(scale)
    w_marker = 1.0 / (1.0 + (np.asarray(distance, float) / max(d0, 1e-12)) ** 2)
    weight = np.repeat(w_marker, 3)
    # eigenvectors of the weighted covariance W C W: the principal directions
    var, vec = np.linalg.eigh(weight[:, None] * cov * weight[None, :])
    var, vec = np.clip(var[::-1], 0.0, None), vec[:, ::-1]
    total = var.sum()
    if not total > 0:
        return None
    n_keep = int(np.searchsorted(np.cumsum(var) / total, energy) + 1)
    n_keep = min(n_keep, _MAX_COMPONENTS, len(var) - 1, 3 * (k - 1) - 1)
    if n_keep < 1:
        return None
    noise = max(float(var[n_keep:].sum()) / len(var), 1e-12 * total)
    prior = np.maximum(var[:n_keep], noise)
    return PCAModel(np.arange(k), mean, weight, vec[:, :n_keep], prior, noise)


def train_pca(
    frames: np.ndarray,
    distance: np.ndarray,
    scale: float | None = None,
    energy: float | None = None,
) -> PCAModel | None:
    """Fit a :class:`PCAModel` on complete frames.

    Parameters
    ----------
    frames : (T, K, 3) ndarray
        Complete training frames, the missing marker in column 0; ``None`` is returned
        for fewer than 30.
    distance : (K,) ndarray
        Mean distance of each column to the missing marker (0 for itself).
    scale : float, optional
        Distance at which a marker's weight halves; default the median distance.
    energy : float, optional
        Fraction of the weighted variance the kept components explain (default 0.9999,
        at most 40 components).
    """
    t, k = frames.shape[:2]
    if t < _MIN_TRAIN or k < 2:
        return None
    x = frames.reshape(t, -1)
    mean = x.mean(axis=0)
    return pca_from_moments(mean, np.cov(x, rowvar=False, bias=True), distance, scale, energy)


def _sample(rows: np.ndarray) -> np.ndarray:
    if rows.size > _MAX_TRAIN:
        rows = rows[np.linspace(0, rows.size - 1, _MAX_TRAIN).astype(np.int64)]
    return rows


class PCAFiller:
    """PCA fills of the gaps of one trial, with models cached per marker and predictors.

    Models are trained on the trial's complete frames (every marker observed), whose
    moments are computed once: a model is then one eigen-decomposition of a sub-block,
    and hiding a validation stretch only subtracts its rows. A trial with too few complete
    frames trains each model on the frames where its own markers are present.

    Parameters
    ----------
    base : (F, M, 3) ndarray
        Positions used as predictors (observed samples, plus short gaps already
        interpolated so that scattered dropouts leave complete frames).
    observed : (F, M) ndarray of bool
        The samples really observed: a marker's model trains only on those of its own.
    mean_dist : (M, M) ndarray
        Mean pairwise distances (:func:`~mocapkit.fill._segments.distance_spread`).
    scale : float, optional
        Distance weighting scale (see :func:`train_pca`).
    """

    def __init__(
        self,
        base: np.ndarray,
        observed: np.ndarray,
        mean_dist: np.ndarray,
        scale: float | None = None,
    ):
        self.base = base
        self.observed = observed
        self.finite = np.isfinite(base).all(axis=2)
        self.mean_dist = np.where(np.isfinite(mean_dist), mean_dist, np.nanmax(mean_dist))
        self.scale = scale
        self._cache: dict = {}
        rows = _sample(np.flatnonzero(observed.all(axis=1)))
        self._rows = rows if rows.size >= max(_MIN_TRAIN, 200) else None
        if self._rows is not None:
            self._x = base[rows].reshape(rows.size, -1)
            self._s1 = self._x.sum(axis=0)
            self._s2 = self._x.T @ self._x

    def _moments(self, m: int, cols: np.ndarray, hidden: tuple[int, int] | None):
        idx = (3 * cols[:, None] + np.arange(3)).ravel()
        if self._rows is not None:
            n, s1, s2 = self._rows.size, self._s1[idx], self._s2[np.ix_(idx, idx)]
            if hidden is not None:
                drop = (self._rows >= hidden[0]) & (self._rows < hidden[1])
                xh = self._x[drop][:, idx]
                n, s1, s2 = n - len(xh), s1 - xh.sum(axis=0), s2 - xh.T @ xh
            if n < _MIN_TRAIN:
                return None
            mean = s1 / n
            return mean, s2 / n - np.outer(mean, mean)
        ok = self.observed[:, m] & self.finite[:, cols[1:]].all(axis=1)
        if hidden is not None:
            ok[hidden[0] : hidden[1]] = False
        rows = _sample(np.flatnonzero(ok))
        if rows.size < _MIN_TRAIN:
            return None
        x = self.base[rows][:, cols].reshape(rows.size, -1)
        return x.mean(axis=0), np.cov(x, rowvar=False, bias=True)

    def model(
        self, m: int, predictors: np.ndarray, hidden: tuple[int, int] | None = None
    ) -> PCAModel | None:
        """Model of marker ``m`` from ``predictors`` (the nearest 24 are used), trained
        without rows ``hidden``."""
        dist = self.mean_dist[m, predictors]
        predictors = np.sort(predictors[np.argsort(dist, kind="stable")[:_MAX_PREDICTORS]])
        key = (m, predictors.tobytes(), hidden)
        if key not in self._cache:
            cols = np.concatenate([[m], predictors])
            moments = self._moments(m, cols, hidden)
            model = (
                None
                if moments is None
                else pca_from_moments(*moments, self.mean_dist[m, cols], self.scale)
            )
            if model is not None:
                model.cols = cols
            self._cache[key] = model
        return self._cache[key]

    def fill(
        self, x: np.ndarray, offset: int, m: int, s: int, e: int, blend: bool = True
    ) -> np.ndarray | None:
        """Estimate rows ``s .. e - 1`` of marker ``m`` in the window ``x``.

        ``x`` holds rows ``offset ..`` of the predictors, with ``m`` possibly hidden where
        it was observed (a validation stretch): those rows are kept out of training.
        With ``blend`` the reconstruction's errors at the two observed end frames are
        removed linearly across the gap, so the fill meets the trajectory.
        """
        rows = np.arange(s - 1, e + 1)
        if rows[0] < 0 or rows[-1] >= len(x):
            return None
        present = np.isfinite(x[rows]).all(axis=(0, 2))
        present[m] = False
        predictors = np.flatnonzero(present)
        if predictors.size < 2:
            return None
        hid = np.flatnonzero(
            ~np.isfinite(x[:, m]).all(axis=1) & self.observed[offset : offset + len(x), m]
        )
        hidden = None if hid.size == 0 else (offset + int(hid[0]), offset + int(hid[-1]) + 1)
        model = self.model(m, predictors, hidden)
        if model is None:
            return None
        rec = model.predict(x[rows][:, model.cols[1:]])
        if not blend:
            return rec[1:-1]
        a = ((rows[1:-1] - rows[0]) / float(rows[-1] - rows[0]))[:, None]
        r0, r1 = x[rows[0], m] - rec[0], x[rows[-1], m] - rec[-1]
        return rec[1:-1] + (1.0 - a) * r0 + a * r1
