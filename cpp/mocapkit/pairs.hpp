// Pairwise distances of one frame's points and their range queries by link length.
#pragma once
#include <cstdint>
#include <vector>

namespace mocapkit {

// All point pairs (i < j) of one frame, sorted by length; ties keep (i, j) order.
struct SortedPairs {
    std::vector<double> dist;
    std::vector<int32_t> i;
    std::vector<int32_t> j;
};

// points: n rows of x, y, z. Points with a non-finite coordinate take part in no pair.
SortedPairs sorted_pairs(const double* points, int64_t n);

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
