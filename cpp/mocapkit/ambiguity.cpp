#include "mocapkit/ambiguity.hpp"

#include <algorithm>
#include <tuple>
#include <utility>

namespace mocapkit {

namespace {

bool contains(const std::vector<int32_t>& v, int32_t x) {
    return std::find(v.begin(), v.end(), x) != v.end();
}

// Links of marker m placed at point p to the found markers of idx other than skip
// (_ambiguity._local).
struct Local {
    bool ok = true;
    int32_t count = 0;
    double sse = 0.0;
};

Local local_links(const TemplateSpec& ct, const std::vector<double>& dist, int64_t n,
                  const std::vector<int64_t>& idx, int32_t m, int64_t p, int32_t skip) {
    Local out;
    const double* row = dist.data() + p * n;
    for (const auto& [l, o] : ct.adj[m]) {
        const int64_t q = idx[o];
        if (q < 0 || o == skip) continue;
        const double d = row[q];
        if (d < ct.lo[l] || d > ct.hi[l]) return Local{false, 0, 0.0};
        const double r = (d - ct.center[l]) * ct.weight[l];
        out.sse += r * r;
        ++out.count;
    }
    return out;
}

// Append the found markers (other than skip) whose link to m placed at p is out of range,
// stopping once out holds 3 (_ambiguity._broken).
void broken(const TemplateSpec& ct, const std::vector<double>& dist, int64_t n,
            const std::vector<int64_t>& idx, int32_t m, int64_t p, int32_t skip,
            std::vector<int32_t>& out) {
    const double* row = dist.data() + p * n;
    for (const auto& [l, o] : ct.adj[m]) {
        const int64_t q = idx[o];
        if (q < 0 || o == skip || std::find(out.begin(), out.end(), o) != out.end()) continue;
        if (row[q] < ct.lo[l] || row[q] > ct.hi[l]) {
            out.push_back(o);
            if (out.size() > 2) return;
        }
    }
}

// Moving markers to new points keeps their links in range and support: the links changed
// and the growth of their weighted squared residual (_ambiguity._moved).
Local moved_links(const TemplateSpec& ct, const std::vector<double>& dist, int64_t n,
                  const std::vector<int64_t>& idx,
                  const std::vector<std::pair<int32_t, int64_t>>& moves) {
    std::vector<int64_t> now(idx);
    for (const auto& [m, p] : moves) now[m] = p;
    auto is_moved = [&](int32_t o) {
        for (const auto& mv : moves)
            if (mv.first == o) return true;
        return false;
    };
    Local out;
    double sse_new = 0.0, sse_old = 0.0;
    for (const auto& mv : moves) {
        const int32_t m = mv.first;
        int32_t count = 0;
        for (const auto& [l, o] : ct.adj[m]) {
            if (now[o] < 0) continue;
            const double d = dist[now[m] * n + now[o]];
            if (d < ct.lo[l] || d > ct.hi[l]) return Local{false, 0, 0.0};
            ++count;
            if (is_moved(o) && o < m) continue;  // a link between moved markers counts once
            const double r = (d - ct.center[l]) * ct.weight[l];
            const double r0 = (dist[idx[m] * n + idx[o]] - ct.center[l]) * ct.weight[l];
            sse_new += r * r;
            sse_old += r0 * r0;
            ++out.count;
        }
        if (count < ct.support[m]) return Local{false, 0, 0.0};
    }
    out.sse = sse_new - sse_old;
    return out;
}

// Two pairs swapped together, each swap alone breaking exactly the links to the other
// pair (_ambiguity._double_swaps). Returns whether any marker was marked.
bool double_swaps(const TemplateSpec& ct, const std::vector<double>& dist, int64_t n,
                  const std::vector<int64_t>& idx, const std::vector<int32_t>& found,
                  std::vector<uint8_t>& amb, double margin) {
    const size_t M = idx.size();
    std::vector<int64_t> fails(M * M, -1);  // (a, b) -> c * M + d
    std::vector<std::pair<int32_t, int32_t>> pairs;
    std::vector<int32_t> f;
    for (size_t ia = 0; ia < found.size(); ++ia) {
        const int32_t a = found[ia];
        for (size_t ib = ia + 1; ib < found.size(); ++ib) {
            const int32_t b = found[ib];
            if (amb[a] || amb[b]) continue;
            f.clear();
            broken(ct, dist, n, idx, a, idx[b], b, f);
            if (f.size() <= 2) broken(ct, dist, n, idx, b, idx[a], a, f);
            if (f.size() == 2) {
                const int64_t c = std::min(f[0], f[1]), d = std::max(f[0], f[1]);
                fails[a * M + b] = c * static_cast<int64_t>(M) + d;
                pairs.emplace_back(a, b);
            }
        }
    }
    bool any = false;
    for (const auto& [a, b] : pairs) {
        const int64_t cd = fails[a * M + b];
        const int32_t c = static_cast<int32_t>(cd / static_cast<int64_t>(M));
        const int32_t d = static_cast<int32_t>(cd % static_cast<int64_t>(M));
        if (a > c || fails[cd] != static_cast<int64_t>(a) * static_cast<int64_t>(M) + b)
            continue;
        const Local x = moved_links(ct, dist, n, idx,
                                    {{a, idx[b]}, {b, idx[a]}, {c, idx[d]}, {d, idx[c]}});
        if (x.ok && x.sse <= margin * x.count) {
            amb[a] = amb[b] = amb[c] = amb[d] = 1;
            any = true;
        }
    }
    return any;
}


// Per found marker a: the labels x its point could take instead (another found marker, or
// a marker neither found nor anchored), with the at most 2 found markers whose link to x
// would then be out of range (_ambiguity._viable).
struct Viable {
    int32_t label;
    int32_t n_broken;
    int32_t broken[2];
};

std::vector<std::vector<Viable>> viable_labels(const TemplateSpec& ct,
                                               const std::vector<double>& dist, int64_t n,
                                               const std::vector<int64_t>& idx,
                                               const std::vector<int64_t>& fixed,
                                               const std::vector<int32_t>& found) {
    const int32_t M = static_cast<int32_t>(idx.size());
    std::vector<std::vector<Viable>> out(static_cast<size_t>(M));
    for (int32_t a : found) {
        const double* row = dist.data() + idx[a] * n;
        for (int32_t x = 0; x < M; ++x) {
            if (fixed[x] >= 0 || x == a) continue;
            Viable v{x, 0, {-1, -1}};
            bool ok = true;
            for (const auto& [l, o] : ct.adj[x]) {
                const int64_t q = idx[o];
                if (q < 0 || o == a || o == x) continue;
                if (row[q] < ct.lo[l] || row[q] > ct.hi[l]) {
                    if (v.n_broken == 2) {
                        ok = false;
                        break;
                    }
                    v.broken[v.n_broken++] = o;
                }
            }
            if (ok) out[a].push_back(v);
        }
    }
    return out;
}

// Current weighted squared residual and count of the links that a relabeling of group
// changes: those of the group's markers (_ambiguity._group_sse).
std::pair<double, int64_t> group_sse(const TemplateSpec& ct, const std::vector<double>& dist,
                                     int64_t n, const std::vector<int64_t>& idx,
                                     const std::vector<int32_t>& group) {
    double sse0 = 0.0;
    int64_t n0 = 0;
    for (int32_t a : group) {
        for (const auto& [l, o] : ct.adj[a]) {
            if (idx[o] < 0 || (contains(group, o) && o < a)) continue;
            const double r = (dist[idx[a] * n + idx[o]] - ct.center[l]) * ct.weight[l];
            sse0 += r * r;
            ++n0;
        }
    }
    return {sse0, n0};
}

// Label x at point p keeps its links to the labels placed so far in range
// (_ambiguity._placeable).
bool placeable(const TemplateSpec& ct, const std::vector<double>& dist, int64_t n,
               const std::vector<int64_t>& now, const std::vector<int32_t>& placed, int32_t x,
               int64_t p) {
    const double* row = dist.data() + p * n;
    for (const auto& [l, o] : ct.adj[x])
        if (contains(placed, o) && (row[now[o]] < ct.lo[l] || row[now[o]] > ct.hi[l]))
            return false;
    return true;
}

// A complete relabeling keeps every relabeled marker's support and raises the mean
// weighted squared residual of the changed links by at most margin
// (_ambiguity._relabel_fits).
bool relabel_fits(const TemplateSpec& ct, const std::vector<double>& dist, int64_t n,
                  const std::vector<int64_t>& now, const std::vector<int32_t>& placed,
                  double sse0, int64_t n0, double margin) {
    double sse1 = 0.0;
    int64_t n1 = 0;
    for (int32_t x : placed) {
        int32_t count = 0;
        for (const auto& [l, o] : ct.adj[x]) {
            const int64_t q = now[o];
            if (q < 0) continue;
            ++count;
            if (contains(placed, o) && o < x) continue;
            const double r = (dist[now[x] * n + q] - ct.center[l]) * ct.weight[l];
            sse1 += r * r;
            ++n1;
        }
        if (count < ct.support[x]) return false;
    }
    return n0 > 0 && n1 > 0 &&
           sse1 / static_cast<double>(n1) - sse0 / static_cast<double>(n0) <= margin;
}

// One relabeling of a group (_ambiguity._relabeled and _relabel_step).
class Relabel {
public:
    Relabel(const TemplateSpec& ct, const std::vector<double>& dist, int64_t n,
            const std::vector<int64_t>& idx, const std::vector<std::vector<Viable>>& viable,
            double margin)
        : ct_(ct), dist_(dist), n_(n), idx_(idx), viable_(viable), margin_(margin),
          new_(idx) {}

    bool operator()(const std::vector<int32_t>& group) {
        group_ = &group;
        options_.assign(group.size(), {});
        auto inside = [&](int32_t o) {
            return std::find(group.begin(), group.end(), o) != group.end();
        };
        for (size_t k = 0; k < group.size(); ++k) {
            for (const Viable& v : viable_[group[k]]) {
                bool ok = idx_[v.label] < 0 || inside(v.label);
                for (int32_t b = 0; b < v.n_broken && ok; ++b) ok = inside(v.broken[b]);
                if (ok) options_[k].push_back(v.label);
            }
            if (options_[k].empty()) return false;
        }
        std::tie(sse0_, n0_) = group_sse(ct_, dist_, n_, idx_, group);
        for (int32_t a : group) new_[a] = -1;
        placed_.clear();
        const bool found = step(0);
        for (int32_t x : placed_) new_[x] = idx_[x];  // restore for the next group
        for (int32_t a : group) new_[a] = idx_[a];
        return found;
    }

private:
    bool step(size_t k) {
        const std::vector<int32_t>& group = *group_;
        if (k == group.size())
            return relabel_fits(ct_, dist_, n_, new_, placed_, sse0_, n0_, margin_);
        const int64_t p = idx_[group[k]];
        for (int32_t x : options_[k]) {
            if (new_[x] >= 0 || !placeable(ct_, dist_, n_, new_, placed_, x, p)) continue;
            new_[x] = p;
            placed_.push_back(x);
            if (step(k + 1)) return true;
            placed_.pop_back();
            new_[x] = -1;
        }
        return false;
    }

    const TemplateSpec& ct_;
    const std::vector<double>& dist_;
    int64_t n_;
    const std::vector<int64_t>& idx_;
    const std::vector<std::vector<Viable>>& viable_;
    double margin_;
    std::vector<int64_t> new_;
    const std::vector<int32_t>* group_ = nullptr;
    std::vector<std::vector<int32_t>> options_;
    std::vector<int32_t> placed_;
    double sse0_ = 0.0;
    int64_t n0_ = 0;
};

// Two or three found markers whose points are passed around among them and markers not
// found (_ambiguity._relabels). Returns whether any marker was marked.
bool relabels(const TemplateSpec& ct, const std::vector<double>& dist, int64_t n,
              const std::vector<int64_t>& idx, const std::vector<int32_t>& found,
              const std::vector<std::vector<Viable>>& viable, std::vector<uint8_t>& amb,
              double margin) {
    std::vector<uint8_t> is_found(idx.size(), 0);
    for (int32_t m : found) is_found[m] = 1;
    std::vector<std::vector<int32_t>> sets;
    std::vector<int32_t> base;
    for (int32_t a : found) {
        for (const Viable& v : viable[a]) {
            base.assign(1, a);
            for (int32_t b = 0; b < v.n_broken; ++b) base.push_back(v.broken[b]);
            if (is_found[v.label]) base.push_back(v.label);
            std::sort(base.begin(), base.end());
            base.erase(std::unique(base.begin(), base.end()), base.end());
            if (base.size() > 3) continue;
            if (base.size() >= 2) sets.push_back(base);
            if (base.size() <= 2) {
                const std::vector<int32_t> small(base);
                for (int32_t b : small)
                    for (const auto& e : ct.adj[b]) {
                        const int32_t c = e.second;
                        if (!is_found[c] || std::find(small.begin(), small.end(), c) !=
                                                small.end())
                            continue;
                        std::vector<int32_t> s(small);
                        s.push_back(c);
                        std::sort(s.begin(), s.end());
                        sets.push_back(std::move(s));
                    }
            }
        }
    }
    std::sort(sets.begin(), sets.end());
    sets.erase(std::unique(sets.begin(), sets.end()), sets.end());
    Relabel relabel(ct, dist, n, idx, viable, margin);
    bool any = false;
    for (const auto& group : sets) {
        bool all = true;
        for (int32_t m : group) all = all && amb[m];
        if (all || !relabel(group)) continue;
        for (int32_t m : group) amb[m] = 1;
        any = true;
    }
    return any;
}

// Groups of 4 to kMaxGroup found markers whose points all take new labels together,
// grown from each found marker by a bounded depth-first search (_ambiguity._Groups).
class Groups {
public:
    Groups(const TemplateSpec& ct, const std::vector<double>& dist, int64_t n,
           const std::vector<int64_t>& idx, const std::vector<int64_t>& fixed,
           const std::vector<std::vector<Viable>>& viable, double margin)
        : ct_(ct), dist_(dist), n_(n), idx_(idx), fixed_(fixed), viable_(viable),
          margin_(margin), new_(idx) {}

    int64_t nodes = 0;

    // The group grown from a that passes (empty: none).
    std::vector<int32_t> grow(int32_t a) {
        group_.assign(1, a);
        placed_.clear();
        new_ = idx_;
        new_[a] = -1;
        if (step(0)) return group_;
        return {};
    }

private:
    bool step(size_t k) {
        if (k == group_.size()) {
            if (group_.size() < 4) return false;  // smaller sets are relabels's
            const auto [sse0, n0] = group_sse(ct_, dist_, n_, idx_, group_);
            return relabel_fits(ct_, dist_, n_, new_, placed_, sse0, n0, margin_);
        }
        const int64_t p = idx_[group_[k]];
        const std::vector<Viable>& opts = viable_[group_[k]];
        for (const Viable& v : opts) {
            if (nodes >= kGroupBudget) return false;
            ++nodes;
            const int32_t x = v.label;
            if (contains(placed_, x)) continue;
            int32_t pulled[3];
            int32_t n_pulled = 0;
            if (idx_[x] >= 0) pulled[n_pulled++] = x;
            for (int32_t b = 0; b < v.n_broken; ++b) pulled[n_pulled++] = v.broken[b];
            bool ok = true;
            int32_t extra = 0;
            for (int32_t i = 0; i < n_pulled && ok; ++i) {
                if (fixed_[pulled[i]] >= 0) ok = false;  // anchored points never move
                bool seen = contains(group_, pulled[i]);
                for (int32_t j = 0; j < i && !seen; ++j) seen = pulled[j] == pulled[i];
                extra += !seen;
            }
            if (!ok || group_.size() + static_cast<size_t>(extra) > kMaxGroup) continue;
            const size_t before = group_.size();
            for (int32_t i = 0; i < n_pulled; ++i) {
                if (contains(group_, pulled[i])) continue;
                group_.push_back(pulled[i]);
                new_[pulled[i]] = -1;  // its point moves (the label is free until retaken)
            }
            if (placeable(ct_, dist_, n_, new_, placed_, x, p)) {
                new_[x] = p;
                placed_.push_back(x);
                if (step(k + 1)) return true;
                placed_.pop_back();
                new_[x] = -1;
            }
            while (group_.size() > before) {
                new_[group_.back()] = idx_[group_.back()];
                group_.pop_back();
            }
        }
        return false;
    }

    const TemplateSpec& ct_;
    const std::vector<double>& dist_;
    int64_t n_;
    const std::vector<int64_t>& idx_;
    const std::vector<int64_t>& fixed_;
    const std::vector<std::vector<Viable>>& viable_;
    double margin_;
    std::vector<int64_t> new_;
    std::vector<int32_t> group_, placed_;
};

// A hand's markers traded with the other hand's, the wrists hidden
// (_ambiguity._group_swaps). Returns whether any marker was marked.
bool group_swaps(const TemplateSpec& ct, const std::vector<double>& dist, int64_t n,
                 const std::vector<int64_t>& idx, const std::vector<int64_t>& fixed,
                 const std::vector<int32_t>& found,
                 const std::vector<std::vector<Viable>>& viable, std::vector<uint8_t>& amb,
                 double margin) {
    Groups groups(ct, dist, n, idx, fixed, viable, margin);
    bool any = false;
    for (int32_t a : found) {
        if (amb[a] || groups.nodes >= kGroupBudget) continue;
        for (int32_t m : groups.grow(a)) {
            amb[m] = 1;
            any = true;
        }
    }
    return any;
}

}  // namespace

// Markers of idx that an alternative explains (nearly) as well (_ambiguity.disambiguate).
std::vector<int32_t> disambiguate(const TemplateSpec& ct, const std::vector<double>& dist,
                                  int64_t n, const std::vector<int64_t>& idx,
                                  const std::vector<int64_t>& fixed,
                                  const std::vector<uint8_t>& free) {
    const int32_t M = static_cast<int32_t>(idx.size());
    std::vector<int32_t> out;
    if (ct.ambiguity < 0.0) return out;
    const double margin = ct.ambiguity;
    std::vector<int32_t> found;
    for (int32_t m = 0; m < M; ++m)
        if (idx[m] >= 0 && fixed[m] < 0) found.push_back(m);
    std::vector<uint8_t> amb(static_cast<size_t>(M), 0);
    bool any = false;
    for (size_t ia = 0; ia < found.size(); ++ia) {
        const int32_t a = found[ia];
        const int64_t pa = idx[a];
        for (size_t ib = ia + 1; ib < found.size(); ++ib) {
            const int32_t b = found[ib];
            if (amb[a] && amb[b]) continue;
            const int64_t pb = idx[b];
            const Local x = local_links(ct, dist, n, idx, a, pb, b);
            if (!x.ok || x.count < ct.support[a]) continue;
            const Local y = local_links(ct, dist, n, idx, b, pa, a);
            if (!y.ok || y.count < ct.support[b]) continue;
            const double s0 = local_links(ct, dist, n, idx, a, pa, b).sse +
                              local_links(ct, dist, n, idx, b, pb, a).sse;
            if ((x.sse + y.sse) - s0 <= margin * (x.count + y.count)) {
                amb[a] = amb[b] = 1;
                any = true;
            }
        }
        if (amb[a]) continue;
        const Local own = local_links(ct, dist, n, idx, a, pa, -1);
        const double s0 = own.sse;
        for (int64_t q = 0; q < n; ++q) {
            if (!free[q]) continue;
            const Local x = local_links(ct, dist, n, idx, a, q, -1);
            if (x.ok && x.count >= ct.support[a] && x.sse - s0 <= margin * x.count) {
                amb[a] = 1;
                any = true;
                break;
            }
        }
        if (amb[a] || own.count == 0) continue;
        for (int32_t b = 0; b < M; ++b) {  // the point of a read as a marker not found
            if (idx[b] >= 0) continue;
            const Local x = local_links(ct, dist, n, idx, b, pa, a);
            if (x.ok && x.count >= ct.support[b] &&
                x.sse / x.count - s0 / own.count <= margin) {
                amb[a] = 1;
                any = true;
                break;
            }
        }
    }
    // rigid: all pairs are links, and (ab)(cd) of a flat board is a rotation that the
    // residual judges
    if (!ct.mirror_strict) {
        if (double_swaps(ct, dist, n, idx, found, amb, margin)) any = true;
        const auto viable = viable_labels(ct, dist, n, idx, fixed, found);
        if (relabels(ct, dist, n, idx, found, viable, amb, margin)) any = true;
        if (group_swaps(ct, dist, n, idx, fixed, found, viable, amb, margin)) any = true;
    }
    if (!any) return out;
    std::vector<int64_t> keep(idx);
    for (int32_t m = 0; m < M; ++m)
        if (amb[m]) keep[m] = -1;
    for (bool changed = true; changed;) {  // a marker that lost its support goes too
        changed = false;
        for (int32_t m = 0; m < M; ++m) {
            if (keep[m] < 0 || fixed[m] >= 0) continue;
            int32_t n_ok = 0;
            for (const auto& lo : ct.adj[m]) n_ok += keep[lo.second] >= 0;
            if (n_ok < ct.support[m]) {
                keep[m] = -1;
                changed = true;
            }
        }
    }
    for (int32_t m = 0; m < M; ++m)
        if (keep[m] < 0 && idx[m] >= 0) out.push_back(m);
    return out;
}

}  // namespace mocapkit
