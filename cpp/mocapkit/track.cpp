#include "mocapkit/track.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace mocapkit {

bool track_step(const double* pred, const double* S, int64_t T, const double* points,
                int64_t N, double gate, const TrackLinks& links, const double* prev_len,
                int64_t* best, int64_t* labels, double* z, double* d) {
    for (int64_t k = 0; k < links.n; ++k)
        if (links.a[k] < 0 || links.a[k] >= T || links.b[k] < 0 || links.b[k] >= T)
            throw std::invalid_argument("link end out of range");
    if (N == 0) return T == 0;
    std::fill(labels, labels + N, int64_t{-1});
    for (int64_t t = 0; t < T; ++t) {
        const double* p = pred + 3 * t;
        double d2_min = INFINITY;
        int64_t j_min = 0;
        for (int64_t j = 0; j < N; ++j) {
            const double* q = points + 3 * j;
            const double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
            const double d2 = dx * dx + dy * dy + dz * dz;  // in cdist's order
            if (d2 < d2_min) {  // strict: the first of equal distances, as argmin
                d2_min = d2;
                j_min = j;
            }
        }
        // scaling the row by 1/S (Mahalanobis) moves no minimum: gate the nearest only
        if (!(d2_min < gate * S[t]) || labels[j_min] >= 0) return false;  // outside, taken
        labels[j_min] = t;
        best[t] = j_min;
        const double* q = points + 3 * j_min;
        z[3 * t] = q[0];
        z[3 * t + 1] = q[1];
        z[3 * t + 2] = q[2];
    }
    for (int64_t k = 0; k < links.n; ++k) {
        const double* p = z + 3 * links.a[k];
        const double* q = z + 3 * links.b[k];
        const double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
        // summed in the order of NumPy's einsum over 3 coordinates (x + z first), which
        // the reference uses: the lengths are then identical, not within a rounding
        d[k] = std::sqrt((dx * dx + dz * dz) + dy * dy);
        // written as "out of range" so that a NaN previous length compares false: passes
        if (std::abs(d[k] - links.mid[k]) > links.half[k] ||
            std::abs(d[k] - prev_len[k]) > links.step[k])
            return false;
    }
    return true;
}

void steady_update(double* x, const double* K, int64_t n, int64_t T, const double* z) {
    // y of the predicted position for every row (the NumPy reference forms y before adding),
    // and x + K y as a product then a sum: the same roundings as the reference's
    for (int64_t t = 0; t < T; ++t)
        for (int c = 0; c < 3; ++c) {
            const double y = z[3 * t + c] - x[3 * t + c];  // y = z - H x
            for (int64_t r = 0; r < n; ++r) x[(r * T + t) * 3 + c] += K[r * T + t] * y;
        }
}

}  // namespace mocapkit
