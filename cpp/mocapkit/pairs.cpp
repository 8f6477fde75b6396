#include "mocapkit/pairs.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace mocapkit {

SortedPairs sorted_pairs(const double* points, int64_t n) {
    std::vector<int32_t> valid;
    valid.reserve(static_cast<size_t>(n));
    for (int64_t k = 0; k < n; ++k) {
        const double* p = points + 3 * k;
        if (std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]))
            valid.push_back(static_cast<int32_t>(k));
    }
    const size_t m = valid.size();
    const size_t n_pairs = m < 2 ? 0 : m * (m - 1) / 2;
    std::vector<double> d(n_pairs);
    std::vector<int32_t> pi(n_pairs), pj(n_pairs);
    size_t e = 0;
    for (size_t a = 0; a < m; ++a) {
        const double* p = points + 3 * valid[a];
        for (size_t b = a + 1; b < m; ++b, ++e) {
            const double* q = points + 3 * valid[b];
            const double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
            d[e] = std::sqrt(dx * dx + dy * dy + dz * dz);
            pi[e] = valid[a];
            pj[e] = valid[b];
        }
    }
    // Pairs are generated in (i, j) order, so a stable sort by length breaks ties by (i, j).
    std::vector<int64_t> order(n_pairs);
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(),
                     [&d](int64_t x, int64_t y) { return d[x] < d[y]; });
    SortedPairs out;
    out.dist.resize(n_pairs);
    out.i.resize(n_pairs);
    out.j.resize(n_pairs);
    for (size_t k = 0; k < n_pairs; ++k) {
        out.dist[k] = d[order[k]];
        out.i[k] = pi[order[k]];
        out.j[k] = pj[order[k]];
    }
    return out;
}

CandidatePairs candidate_pairs(const SortedPairs& pairs, const double* lo, const double* hi,
                               int64_t n_intervals) {
    CandidatePairs out;
    out.offsets.assign(static_cast<size_t>(n_intervals) + 1, 0);
    const auto first = pairs.dist.begin();
    for (int64_t k = 0; k < n_intervals; ++k) {
        const auto a = std::lower_bound(first, pairs.dist.end(), lo[k]);
        const auto b = std::upper_bound(first, pairs.dist.end(), hi[k]);
        for (auto it = a; it < b; ++it) out.index.push_back(it - first);
        out.offsets[k + 1] = static_cast<int64_t>(out.index.size());
    }
    return out;
}

}  // namespace mocapkit
