#include "mocapkit/track.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

namespace mocapkit {
namespace {

void check_link_ends(const TrackLinks& links, int64_t T) {
    for (int64_t k = 0; k < links.n; ++k)
        if (links.a[k] < 0 || links.a[k] >= T || links.b[k] < 0 || links.b[k] >= T)
            throw std::invalid_argument("link end out of range");
}

// Link k between points p and q: its length into d[k], and whether it fails its range
// or moved too far since prev_len[k]. Summed in the order of NumPy's einsum over 3
// coordinates (x + z first), which the references use: the lengths are then identical,
// not within a rounding. Written as "out of range" so that a NaN previous length
// compares false: passes.
bool link_fails(const double* p, const double* q, int64_t k, const TrackLinks& links,
                const double* prev_len, double* d) {
    const double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
    d[k] = std::sqrt((dx * dx + dz * dz) + dy * dy);
    return std::abs(d[k] - links.mid[k]) > links.half[k] ||
           std::abs(d[k] - prev_len[k]) > links.step[k];
}

}  // namespace

bool track_step(const double* pred, const double* S, int64_t T, const double* points,
                int64_t N, double gate, const TrackLinks& links, const double* prev_len,
                int64_t* best, int64_t* labels, double* z, double* d) {
    check_link_ends(links, T);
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
    for (int64_t k = 0; k < links.n; ++k)
        if (link_fails(z + 3 * links.a[k], z + 3 * links.b[k], k, links, prev_len, d))
            return false;
    return true;
}

bool nearest_step(const double* pred, const double* S, int64_t T, const int64_t* act,
                  const double* cap2, int64_t K, const double* points, int64_t N,
                  double gate, const TrackLinks& links, const double* prev_len,
                  int64_t* assigned, double* d, int64_t* taken) {
    check_link_ends(links, T);
    for (int64_t i = 0; i < K; ++i)
        if (act[i] < 0 || act[i] >= T) throw std::invalid_argument("track out of range");
    if (N < K) return false;  // (N == 0 then means K == 0: nothing to assign)
    std::fill(assigned, assigned + T, int64_t{-1});
    std::fill(taken, taken + N, int64_t{0});
    for (int64_t i = 0; i < K; ++i) {
        const int64_t t = act[i];
        const double* p = pred + 3 * t;
        const double s = S[t];
        double c_min = INFINITY;
        int64_t j_min = 0;
        for (int64_t j = 0; j < N; ++j) {
            const double* q = points + 3 * j;
            const double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
            // the reference's roundings: cdist's d^2, divided by S, then c S vs reach^2
            double c = (dx * dx + dy * dy + dz * dz) / s;
            if (c * s > cap2[i]) c = INFINITY;
            if (c < c_min) {  // strict: the first of equal costs, as argmin
                c_min = c;
                j_min = j;
            }
        }
        if (!(c_min < gate) || taken[j_min]) return false;  // outside its gate, or taken
        taken[j_min] = 1;
        assigned[t] = j_min;
    }
    for (int64_t k = 0; k < links.n; ++k) {
        const int64_t ia = assigned[links.a[k]], ib = assigned[links.b[k]];
        if (ia < 0 || ib < 0) {
            d[k] = NAN;  // an end unlabeled: no length, and no test
            continue;
        }
        if (link_fails(points + 3 * ia, points + 3 * ib, k, links, prev_len, d)) return false;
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

void partial_update(double* x, double* P, int64_t n, int64_t T, double r,
                    const int64_t* tracks, int64_t K, const double* z) {
    std::vector<char> seen(static_cast<size_t>(T), 0);
    for (int64_t i = 0; i < K; ++i) {
        if (tracks[i] < 0 || tracks[i] >= T) throw std::invalid_argument("track out of range");
        if (seen[tracks[i]]) throw std::invalid_argument("a track listed twice");
        seen[tracks[i]] = 1;
    }
    double gain[3], row0[3];  // n <= 3 (constant velocity or acceleration)
    if (n > 3) throw std::invalid_argument("at most 3 state rows");
    for (int64_t i = 0; i < K; ++i) {
        const int64_t t = tracks[i];
        auto p = [&](int64_t a, int64_t b) -> double& { return P[(a * n + b) * T + t]; };
        const double S = p(0, 0) + r;  // S = H P H' + R
        for (int64_t a = 0; a < n; ++a) {
            gain[a] = p(a, 0) / S;  // K = P H' / S
            row0[a] = p(0, a);      // H P, before P changes
        }
        for (int c = 0; c < 3; ++c) {
            const double y = z[3 * i + c] - x[3 * t + c];  // y = z - H x
            for (int64_t a = 0; a < n; ++a) x[(a * T + t) * 3 + c] += gain[a] * y;
        }
        for (int64_t a = 0; a < n; ++a)
            for (int64_t b = 0; b < n; ++b) p(a, b) -= gain[a] * row0[b];  // P = (I - K H) P
    }
}

bool advance(int64_t T, int64_t N, int64_t L, const int64_t* assigned, const double* points,
             const double* d, int64_t frame, int64_t keep, int64_t max_coast, bool* active,
             int64_t* miss, double* last, double* snapshot, double* prev_len,
             int64_t* len_frame, int64_t* try_wait, int64_t* next_try) {
    for (int64_t s = 0; s < T; ++s)
        if (assigned[s] >= N) throw std::invalid_argument("point out of range");
    if (snapshot != nullptr)  // from the last positions before this frame's
        for (int64_t s = 0; s < T; ++s)
            if (active[s] && miss[s] == 0 && assigned[s] < 0)
                std::copy(last, last + 3 * T, snapshot + 3 * T * s);
    for (int64_t s = 0; s < T; ++s) {
        if (assigned[s] >= 0) {
            std::copy(points + 3 * assigned[s], points + 3 * assigned[s] + 3, last + 3 * s);
            miss[s] = 0;
            try_wait[s] = 1;
            next_try[s] = 0;
        } else {
            ++miss[s];
        }
    }
    for (int64_t k = 0; k < L; ++k) {
        if (!std::isnan(d[k])) {
            prev_len[k] = d[k];
            len_frame[k] = frame;
        }
        if (len_frame[k] < frame - keep) prev_len[k] = NAN;
    }
    bool lost = false;
    for (int64_t s = 0; s < T; ++s)
        if (active[s] && miss[s] > max_coast) {
            active[s] = false;
            lost = true;
        }
    return lost;
}

}  // namespace mocapkit
