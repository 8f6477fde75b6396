// The LSTM decode's placement of a missing marker from its neighbourhood
// (mocapkit.fill.lstm._fit): rigid fits, the spread of its distances to other markers and
// the projection onto its bone lengths. The references are rigid_fits_numpy,
// distance_spread_numpy and onto_bones_numpy there; each pair must agree to rounding.
#pragma once
#include <cstdint>

namespace mocapkit {

// R fits of S neighbours each: offsets P (R x S x 3) of the neighbours from the marker,
// their observed positions Y (R x S x 3) and weights w (R x S, summing to 1 per fit).
// Each fit finds the rotation Q maximising trace(Q H), H = sum_s w_s (p_s - cp)(y_s - cy)^T
// (Kabsch), by the scaled Newton iteration for the polar factor (at most `iterations`
// steps, until no entry moves by `tol`), and writes the marker's position Q (-cp) + cy to
// out (R x 3) and the weighted RMS residual to res (R). A fit whose H is near planar or
// reflected (det H <= 1e-6 |H|^3) or that does not converge is flagged in slow (R) and
// left for the caller's SVD.
void rigid_fits(const double* P, const double* Y, const double* w, int64_t R, int64_t S,
                int iterations, double tol, double* out, double* res, bool* slow);

// The s.d. (sd, S) of the distance from marker k to each of the markers near (S) over
// the frames 0, step, 2 step, ... of Y (N x M x 3) where both are observed (N x M);
// infinity where that is under 2 frames. Throws std::invalid_argument for a marker out of
// range.
void distance_spread(const double* Y, const bool* observed, int64_t N, int64_t M,
                     int64_t k, const int64_t* near, int64_t S, int64_t step, double* sd);

// Moves the positions x (N x 3, in place) towards distance L[e] from each end A[e]
// (E x N x 3, NaN where unknown): each round adds to every point that has an end the mean
// over its known ends of v (L / |v| - 1), v = x - A[e]; at most `iterations` rounds,
// fewer once no point moved by `tol`. Points that are NaN or have no end are kept.
void onto_bones(double* x, int64_t N, const double* A, const double* L, int64_t E,
                int iterations, double tol);

}  // namespace mocapkit
