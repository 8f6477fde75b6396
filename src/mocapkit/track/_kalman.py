"""A bank of Kalman filters, one per tracked marker, all stepped at once.

Each marker moves independently along x, y and z with the same motion model, so the state
of marker ``i`` is ``x[:, i]`` of shape ``(n, 3)`` (position, velocity[, acceleration] as
rows, one column per axis) and all three axes share one ``(n, n)`` covariance
``P[:, :, i]``. The measurement is the position, ``z = H x + v`` with ``H = [1, 0, ...]``
and ``v ~ N(0, r I)``. Markers are the last axis of ``P`` and the middle one of ``x`` so
that a step of all filters is a few small matrix products.
"""

from __future__ import annotations

from math import factorial

import numpy as np

from mocapkit._backend import core
from mocapkit.errors import MocapkitError
from mocapkit.units import mm_per_unit

# Reachable accelerations of markers on a moving body: sprinting foot strikes, punches and
# serves reach 10-30 g at the feet and hands; 120 m/s^2 as the 1-sigma of the process noise
# keeps them in the gate (40 m/s^2 lost the feet of a 250 Hz sprint).
DEFAULT_ACCELERATION = 120.0  # m/s^2
DEFAULT_SPEED = 4.0  # m/s, 1-sigma of an unknown initial velocity
DEFAULT_NOISE = 1.0  # mm, 1-sigma of the reconstruction noise


def unit_scale(units: str) -> float:
    """How many of ``units`` make one metre (1000 for ``"mm"``)."""
    return 1000.0 / mm_per_unit(units)


def transition(order: int, dt: float) -> np.ndarray:
    """(n, n) state transition of a constant-velocity (``order=1``) or constant-acceleration
    (``order=2``) model over ``dt`` seconds: ``x' = x + v dt + a dt^2 / 2`` and so on."""
    n = order + 1
    F = np.zeros((n, n))
    for k in range(n):
        for j in range(k, n):
            F[k, j] = dt ** (j - k) / factorial(j - k)
    return F


def process_noise(order: int, dt: float, sigma: float) -> np.ndarray:
    """(n, n) discrete white-noise process covariance ``Q = G G' sigma^2``.

    The highest derivative (acceleration for constant velocity, jerk for constant
    acceleration) is piecewise constant over a frame with standard deviation ``sigma``;
    ``G[k] = dt^(n - k) / (n - k)!`` is its effect on each state row (``n = order + 1``).
    """
    n = order + 1
    G = np.array([dt ** (n - k) / factorial(n - k) for k in range(n)])[:, None]
    return G @ G.T * sigma**2


class KalmanBank:
    """Kalman filters of ``n_tracks`` markers.

    Parameters
    ----------
    n_tracks : int
    rate : float
        Frames per second; the filters step one frame at a time.
    model : {"cv", "ca"}
        Constant velocity or constant acceleration.
    acceleration : float
        1-sigma acceleration the body can reach, in data units per s^2. The
        constant-velocity model takes it as its white-noise acceleration; the
        constant-acceleration model lets the acceleration change by this much in 0.1 s.
    noise : float
        1-sigma measurement noise, in data units.
    speed : float
        1-sigma of the unknown velocity of a newly started track, in units per s.
    """

    def __init__(
        self,
        n_tracks: int,
        rate: float,
        *,
        model: str = "cv",
        acceleration: float,
        noise: float,
        speed: float,
    ):
        if model not in ("cv", "ca"):
            raise MocapkitError(f"motion model must be 'cv' or 'ca', got {model!r}")
        order = 1 if model == "cv" else 2
        dt = 1.0 / rate
        self.order, self.dt = order, dt
        self.F = transition(order, dt)
        # constant acceleration: the acceleration may change by about its own size
        # within a tenth of a second
        sigma = acceleration if order == 1 else acceleration * 10.0
        self.Q = process_noise(order, dt, sigma)
        self._FF = np.kron(self.F, self.F)
        self.r = float(noise) ** 2
        n = order + 1
        self.P0 = np.zeros((n, n))
        self.P0[0, 0] = self.r
        self.P0[1, 1] = float(speed) ** 2
        if order == 2:
            self.P0[2, 2] = (float(acceleration) * 3.0) ** 2
        self.x = np.zeros((n, n_tracks, 3))
        self.P = np.repeat(self.P0[:, :, None], n_tracks, axis=2)
        # Tracked together frame after frame, the covariances reach a fixed point within
        # a few dozen frames: from then on P and the gain are reused, not recomputed
        # (the per-frame hot path). Any other change of P ends it.
        # (gain (n, T), predicted P, filtered P, predicted S)
        self._steady: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._last_post: np.ndarray | None = None
        self._updated = False  # every track corrected since the last prediction
        self._ext = core()  # the steady correction in C++ when built (5 NumPy calls)

    @property
    def position(self) -> np.ndarray:
        """(T, 3) predicted or filtered position of every track (a view)."""
        return self.x[0]

    @property
    def velocity(self) -> np.ndarray:
        """(T, 3) velocity estimate of every track (a view)."""
        return self.x[1]

    @property
    def position_var(self) -> np.ndarray:
        """(T,) variance of each track's position per axis."""
        return self.P[0, 0]

    @property
    def velocity_var(self) -> np.ndarray:
        """(T,) variance of each track's velocity per axis."""
        return self.P[1, 1]

    def start(
        self,
        tracks: np.ndarray,
        z: np.ndarray,
        v: np.ndarray | None = None,
        speed_var: np.ndarray | float | None = None,
    ) -> None:
        """Start tracks at measured positions ``z`` (K, 3), with velocity ``v`` (K, 3) if
        known (e.g. from neighbouring markers), else zero with the initial uncertainty."""
        self._unsteady()
        self.x[:, tracks] = 0.0
        self.x[0, tracks] = z
        self.P[:, :, tracks] = self.P0[:, :, None]
        if v is not None:
            self.x[1, tracks] = v
        if speed_var is not None:
            self.P[1, 1, tracks] = speed_var

    def copy_tracks(self, dst: np.ndarray, src: np.ndarray) -> None:
        """Give tracks ``dst`` the states of tracks ``src`` (a marker handing its filter
        over to the marker its point turned out to be)."""
        self._unsteady()
        self.x[:, dst], self.P[:, :, dst] = self.x[:, src], self.P[:, :, src]

    def _unsteady(self) -> None:
        self._steady = self._last_post = None

    def predict(self) -> None:
        """One frame ahead for every track."""
        n, T = self.F.shape[0], self.x.shape[1]
        self.x = (self.F @ self.x.reshape(n, -1)).reshape(n, T, 3)  # x = F x
        if not self._updated:
            self._unsteady()  # a frame without a full update: P grew
        self._updated = False
        if self._steady is not None:
            # shared with the cache, not copied: every in-place change of P (start,
            # copy_tracks, a partial update) drops the cache first
            self.P = self._steady[1]
            return
        # P = F P F' + Q, as one product: vec(F P F') = (F kron F) vec(P)
        self.P = self._propagated(self.P)

    def _propagated(self, P: np.ndarray) -> np.ndarray:
        n, T = self.F.shape[0], P.shape[2]
        return (self._FF @ P.reshape(n * n, T)).reshape(n, n, T) + self.Q[:, :, None]

    def innovation_var(self, tracks: np.ndarray | slice | None = None) -> np.ndarray:
        """(K,) variance of the measurement residual per axis: ``S = H P H' + R``, of
        every track by default."""
        if tracks is None:
            if self._steady is not None and self.P is self._steady[1]:
                return self._steady[3]  # predicted in the steady state: S is known
            tracks = slice(None)
        return self.P[0, 0, tracks] + self.r

    def update(self, z: np.ndarray, tracks: np.ndarray | None = None) -> None:
        """Correct tracks (all by default) with measured positions ``z`` (K, 3)."""
        self._updated = tracks is None
        if tracks is None and self._steady is not None:
            K, _, post, _ = self._steady
            if self._ext is not None:
                self._ext.steady_update(self.x, K, z)  # x = x + K (z - H x), in place
            else:
                y = z - self.x[0]  # y = z - H x
                y = K[:, :, None] * y
                self.x += y  # x = x + K y
            self.P = post  # shared, see predict
            return
        if tracks is None:
            self.x, self.P, K = self._corrected(self.x, self.P, z)
            last, self._last_post = self._last_post, self.P.copy()
            # np.allclose(last, P, rtol=1e-12, atol=0), without its overhead (P is finite)
            if last is not None and (np.abs(last - self.P) <= 1e-12 * np.abs(self.P)).all():
                prior = self._propagated(self.P)
                self._steady = (K, prior, self.P.copy(), prior[0, 0] + self.r)
            return
        self._unsteady()
        if self._ext is not None and self.x.flags.c_contiguous and self.P.flags.c_contiguous:
            # the same correction in C++, without the passes over the other tracks
            self._ext.partial_update(
                self.x,
                self.P,
                self.r,
                np.ascontiguousarray(tracks, dtype=np.int64),
                np.ascontiguousarray(z, dtype=np.float64),
            )
            return
        # all tracks at once with a zero gain for the others (x + 0 y = x, P - 0 P = P
        # exactly): cheaper than gathering and scattering the chosen tracks' states
        P, T = self.P, self.x.shape[1]
        K = P[:, 0] / (P[0, 0] + self.r)  # K = P H' / S, S = H P H' + R; (n, T)
        rest = np.ones(T, dtype=bool)
        rest[tracks] = False
        K[:, rest] = 0.0
        y = np.zeros((T, 3))
        y[tracks] = z - self.x[0, tracks]  # y = z - H x
        self.x += K[:, :, None] * y  # x = x + K y
        P -= K[:, None] * P[0]  # P = (I - K H) P

    def _corrected(
        self, x: np.ndarray, P: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        K = P[:, 0] / (P[0, 0] + self.r)  # K = P H' / S, S = H P H' + R; (n, K)
        y = z - x[0]  # y = z - H x
        x = x + K[:, :, None] * y  # x = x + K y
        P = P - K[:, None] * P[0]  # P = (I - K H) P
        return x, P, K
