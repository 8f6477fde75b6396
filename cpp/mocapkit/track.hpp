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

// A frame with some tracks lost (mocapkit.track.Labeler._nearest_tracked): each of the K
// tracks act (K) takes its nearest point under the Mahalanobis cost c = d^2 / S, where a
// coasting track's cost is infinite beyond its reach, c S > cap2 (cap2 = reach^2, +inf for
// no cap), if c < gate and no two take one point, and every link with both ends assigned
// has its length within range and step of prev_len (NaN passes). Writes assigned (T) the
// point of every track (-1: none), d (L) the link lengths (NaN for an unassigned end) and
// uses taken (N) as scratch; returns whether all tests passed (else the outputs are partly
// written, to be ignored). The reference is mocapkit.track._fast.nearest_step. Throws
// std::invalid_argument for a track or link end out of range.
bool nearest_step(const double* pred, const double* S, int64_t T, const int64_t* act,
                  const double* cap2, int64_t K, const double* points, int64_t N,
                  double gate, const TrackLinks& links, const double* prev_len,
                  int64_t* assigned, double* d, int64_t* taken);

// Steady-state Kalman correction of all T tracks with gain K (n x T) and measurements
// z (T x 3): x = x + K (z - H x), x of shape (n, T, 3) as in mocapkit.track.KalmanBank.
void steady_update(double* x, const double* K, int64_t n, int64_t T, const double* z);

// Kalman correction of the K tracks `tracks` (K) only, with measurements z (K x 3):
// S = P00 + r, K = P[:, 0] / S, x = x + K (z - H x), P = (I - K H) P, for x (n, T, 3) and
// P (n, n, T) as in mocapkit.track.KalmanBank, in place. The reference is the partial
// branch of KalmanBank.update; the two agree exactly. Throws std::invalid_argument for a
// track out of range, or listed twice.
void partial_update(double* x, double* P, int64_t n, int64_t T, double r,
                    const int64_t* tracks, int64_t K, const double* z);

// The bookkeeping at the end of a frame (mocapkit.track.Labeler._advance, its reference),
// in place, for T slots, N points and L links, given assigned (T) the point of each slot
// (-1: none) and d (L) the frame's link lengths (NaN: not measured):
//   a slot active and seen last frame (miss 0) but not now: snapshot[s] = last (T x 3,
//   before this frame; snapshot may be null for none); last[s] = points[assigned[s]] where
//   seen; prev_len = d and len_frame = frame where measured, prev_len NaN where
//   len_frame < frame - keep; miss + 1, or 0 with try_wait 1 and next_try 0 where seen;
//   active off where miss > max_coast. Returns whether a slot was lost so. Throws
//   std::invalid_argument for a point out of range.
bool advance(int64_t T, int64_t N, int64_t L, const int64_t* assigned, const double* points,
             const double* d, int64_t frame, int64_t keep, int64_t max_coast, bool* active,
             int64_t* miss, double* last, double* snapshot, double* prev_len,
             int64_t* len_frame, int64_t* try_wait, int64_t* next_try);

}  // namespace mocapkit
