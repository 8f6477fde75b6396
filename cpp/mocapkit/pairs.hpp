// Pairwise distances of one frame's points and their range queries by link length.
#pragma once
#include <cstdint>
#include <limits>
#include <vector>

namespace mocapkit {

// All point pairs (i < j) of one frame, sorted by length; ties keep (i, j) order.
struct SortedPairs {
    std::vector<double> dist;
    std::vector<int32_t> i;
    std::vector<int32_t> j;
};

// points: n rows of x, y, z. Points with a non-finite coordinate take part in no pair.
// Only pairs no longer than max_len are kept (a matcher needs none longer than its longest
// link); when dist is given it receives every pair's length as an n x n matrix, NaN where
// a point is not finite.
SortedPairs sorted_pairs(const double* points, int64_t n,
                         double max_len = std::numeric_limits<double>::infinity(),
                         std::vector<double>* dist = nullptr);

// Candidate pairs of each interval [lo[k], hi[k]] (bounds inclusive), found by two
// binary searches on the sorted list. Interval k owns rows offsets[k] .. offsets[k+1]-1
// of index, which point into the sorted list.
struct CandidatePairs {
    std::vector<int64_t> offsets;
    std::vector<int64_t> index;
};

CandidatePairs candidate_pairs(const SortedPairs& pairs, const double* lo, const double* hi,
                               int64_t n_intervals);

}  // namespace mocapkit
