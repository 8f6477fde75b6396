// The common tracking frame (mocapkit.track.Labeler._push_tracked): every marker tracked
// and nearest to its own point. The references are mocapkit.track._fast.track_step and
// the steady branch of KalmanBank.update; both must give identical results.
#pragma once
#include <cstdint>

namespace mocapkit {

// The links checked while tracking (L of them): their end slots and allowed lengths,
// |d - mid| <= half (lo <= d <= hi) and |d - prev| <= step.
struct TrackLinks {
    const int64_t* a = nullptr;
    const int64_t* b = nullptr;
    const double* mid = nullptr;
    const double* half = nullptr;
    const double* step = nullptr;
    int64_t n = 0;
};

// One frame of T tracks against N points, given the predicted positions pred (T x 3) and
// innovation variances S (T): each track takes its nearest point (squared Euclidean; the
// first on ties) if d^2 < gate S, no two on one point, and every link length d within its
// range and step of prev_len (L; NaN passes). Writes best (T) point of each track,
// labels (N) track of each point (-1: none), z (T x 3) the tracks' points and d (L) the
// link lengths; returns whether all tests passed (else the outputs are partly written,
// to be ignored). Throws std::invalid_argument for a link end out of range.
bool track_step(const double* pred, const double* S, int64_t T, const double* points,
                int64_t N, double gate, const TrackLinks& links, const double* prev_len,
                int64_t* best, int64_t* labels, double* z, double* d);

// Steady-state Kalman correction of all T tracks with gain K (n x T) and measurements
// z (T x 3): x = x + K (z - H x), x of shape (n, T, 3) as in mocapkit.track.KalmanBank.
void steady_update(double* x, const double* K, int64_t n, int64_t T, const double* z);

}  // namespace mocapkit
