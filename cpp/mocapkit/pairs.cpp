#include "mocapkit/pairs.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace mocapkit {

SortedPairs sorted_pairs(const double* points, int64_t n, double max_len,
                         std::vector<double>* dist) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    if (dist) dist->assign(static_cast<size_t>(n * n), nan);
    std::vector<int32_t> valid;
    valid.reserve(static_cast<size_t>(n));
    for (int64_t k = 0; k < n; ++k) {
        const double* p = points + 3 * k;
        if (std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]))
            valid.push_back(static_cast<int32_t>(k));
    }
    const size_t m = valid.size();
    struct Pair {
        double d;
        int32_t i, j;
    };
    std::vector<Pair> pairs;
    pairs.reserve(m < 2 ? 0 : m * (m - 1) / 2);
    for (size_t a = 0; a < m; ++a) {
        const double* p = points + 3 * valid[a];
        for (size_t b = a + 1; b < m; ++b) {
            const double* q = points + 3 * valid[b];
            const double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
            const double d = std::sqrt(dx * dx + dy * dy + dz * dz);
            if (dist) {
                (*dist)[valid[a] * n + valid[b]] = d;
                (*dist)[valid[b] * n + valid[a]] = d;
            }
            if (d <= max_len) pairs.push_back({d, valid[a], valid[b]});
        }
    }
    // Ties are broken by (i, j) so the order is total and matches the NumPy reference: the
    // pairs come in (i, j) order, and a stable LSD radix sort on the bits of d (lengths are
    // >= 0, so their bit patterns sort as the numbers do) keeps it among equal lengths.
    // Bytes that all keys share are skipped.
    std::vector<Pair> tmp(pairs.size());
    std::vector<uint64_t> key(pairs.size()), key_tmp(pairs.size());
    for (size_t k = 0; k < pairs.size(); ++k) std::memcpy(&key[k], &pairs[k].d, sizeof(double));
    for (int shift = 0; shift < 64; shift += 8) {
        size_t count[257] = {0};
        for (uint64_t x : key) ++count[((x >> shift) & 0xff) + 1];
        if (std::find(count + 1, count + 257, pairs.size()) != count + 257) continue;
        for (int b = 0; b < 256; ++b) count[b + 1] += count[b];
        for (size_t k = 0; k < pairs.size(); ++k) {
            const size_t to = count[(key[k] >> shift) & 0xff]++;
            tmp[to] = pairs[k];
            key_tmp[to] = key[k];
        }
        pairs.swap(tmp);
        key.swap(key_tmp);
    }
    SortedPairs out;
    out.dist.resize(pairs.size());
    out.i.resize(pairs.size());
    out.j.resize(pairs.size());
    for (size_t k = 0; k < pairs.size(); ++k) {
        out.dist[k] = pairs[k].d;
        out.i[k] = pairs[k].i;
        out.j[k] = pairs[k].j;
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
