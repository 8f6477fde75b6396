// The ambiguity check of a committed match: markers that an alternative assignment
// explains (nearly) as well are left unlabeled. The reference is
// src/mocapkit/identify/_ambiguity.py; both must give identical results.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "mocapkit/identify.hpp"

namespace mocapkit {

// A group swap relabels at most this many found markers; the search tries at most
// kGroupBudget labels per frame (_ambiguity.MAX_GROUP, GROUP_BUDGET).
constexpr size_t kMaxGroup = 6;
constexpr int64_t kGroupBudget = 2000;

// Markers of idx (point per marker, -1 absent) to unlabel, in increasing order. dist: the
// n x n point distances; fixed: anchored points (never ambiguous); free: points no match
// holds (1) or not (0).
std::vector<int32_t> disambiguate(const TemplateSpec& ct, const std::vector<double>& dist,
                                  int64_t n, const std::vector<int64_t>& idx,
                                  const std::vector<int64_t>& fixed,
                                  const std::vector<uint8_t>& free);

}  // namespace mocapkit
