// Single-frame identification by template graph matching (seed paper, Algorithm 1, with
// partial matches, best-residual choice, joint assignment of several templates and
// instances, mirror check and a node budget). The reference is
// src/mocapkit/identify/_reference.py; both must give identical results.
#pragma once
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

namespace mocapkit {

// Instance and frame flag bits, shared with the Python side.
enum : int32_t {
    kPartial = 1,
    kMirrored = 2,
    kAnchored = 4,
    kBudget = 8,
    kRelaxed = 16,
    kAmbiguous = 32
};

// Markers an instance may declare missing although a point fits them (forced misses,
// with no consistent point, are not counted) in the first round of the search; the cap
// grows by one only while no assignment is found.
constexpr int32_t kMaxChosenMisses = 1;

// An alternative assignment (a swap of two found markers, a found marker moved onto a free
// point, ...; see ambiguity.hpp) that keeps its links in range and raises their weighted
// squared residual by at most this much per link leaves its markers unlabeled
// (_compile.AMBIGUITY_MARGIN; the default of TemplateSpec::ambiguity).
constexpr double kAmbiguityMargin = 0.5;

// One compiled template (mocapkit.identify._compile.CompiledTemplate).
struct TemplateSpec {
    int32_t n_markers = 0;
    std::vector<int32_t> link_a, link_b;
    std::vector<double> lo, hi, center, weight;  // residual: (d - center) * weight
    std::vector<int32_t> order, need, support;
    int32_t max_missing = 0;
    std::vector<int32_t> quads;  // 4 marker indices per quadruple
    std::vector<int32_t> quad_sign;
    bool mirror_strict = false;  // rigid: no complete quadruple also rejects
    double ambiguity = kAmbiguityMargin;  // negative: no ambiguity check
    // Per marker, (link, other marker) in increasing link order, its number of links and
    // the most links it has to one other marker; filled by the Matcher.
    std::vector<std::vector<std::pair<int32_t, int32_t>>> adj;
    std::vector<int32_t> degree, mult;
};

struct InstanceMatch {
    int32_t tmpl = 0;
    int32_t instance = 0;
    std::vector<int64_t> indices;  // point per marker, -1 when absent
    double residual = 0.0;  // RMS of distance - center over links between found markers
    int32_t n_found = 0;
    int32_t flags = 0;
};

struct FrameResult {
    std::vector<InstanceMatch> instances;  // in the order they were committed
    int32_t flags = 0;
    int64_t nodes = 0;
};

struct Anchor {
    int32_t tmpl = 0;
    std::vector<int64_t> fixed;  // point per marker, -1 unknown
};

// templates holds passes x quotas.size() entries: pass p of template t is entry
// p * T + t. Each pass searches only the points the earlier passes left.
class Matcher {
public:
    Matcher(std::vector<TemplateSpec> templates, std::vector<int32_t> quotas);

    // points: n rows of x, y, z; usable: n flags (points the search may use, all finite).
    FrameResult identify(const double* points, int64_t n, const uint8_t* usable,
                         const std::vector<Anchor>& anchors, int64_t budget,
                         bool mirror_check) const;

    const std::vector<TemplateSpec>& templates() const { return templates_; }
    size_t n_templates() const { return quotas_.size(); }

private:
    std::vector<TemplateSpec> templates_;
    std::vector<int32_t> quotas_;
    std::vector<double> lo_, hi_;  // every link of every template, for candidate_pairs
    std::vector<int64_t> first_link_;
    double max_hi_ = 0.0;  // longest accepted link length: longer pairs are never sorted
};

}  // namespace mocapkit
