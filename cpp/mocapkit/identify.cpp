#include "mocapkit/identify.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "mocapkit/ambiguity.hpp"
#include "mocapkit/pairs.hpp"

namespace mocapkit {

namespace {

// Search nodes left in this frame; every point tried and every "missing" is a node.
struct Budget {
    int64_t limit = 0, nodes = 0;
    bool exhausted = false;
    bool take() {
        if (nodes >= limit) {
            exhausted = true;
            return false;
        }
        ++nodes;
        return true;
    }
};

// det[b - a, c - a, d - a], in the reference's order of operations.
double signed_volume(const double* p, int64_t a, int64_t b, int64_t c, int64_t d) {
    const double* A = p + 3 * a;
    const double* B = p + 3 * b;
    const double* C = p + 3 * c;
    const double* D = p + 3 * d;
    const double ux = B[0] - A[0], uy = B[1] - A[1], uz = B[2] - A[2];
    const double vx = C[0] - A[0], vy = C[1] - A[1], vz = C[2] - A[2];
    const double wx = D[0] - A[0], wy = D[1] - A[1], wz = D[2] - A[2];
    return ux * (vy * wz - vz * wy) - uy * (vx * wz - vz * wx) + uz * (vx * wy - vy * wx);
}

// Per template entry and frame: candidate points per marker, in increasing order.
struct EntryData {
    std::vector<int64_t> cand_off, cand;  // marker m: cand[cand_off[m] .. cand_off[m+1]]
    std::vector<int32_t> links;  // marker m, point p: links[m * n + p] with a candidate edge
};

// Per point, the other points by distance (the sorted pairs, each listed at both ends):
// point p's are pt[off[p] .. off[p + 1]] at distances d[...].
struct Rows {
    std::vector<int64_t> off, pt;
    std::vector<double> d;

    Rows(const SortedPairs& pairs, int64_t n) : off(static_cast<size_t>(n) + 1, 0) {
        const size_t P = pairs.dist.size();
        for (size_t e = 0; e < P; ++e) {
            ++off[pairs.i[e] + 1];
            ++off[pairs.j[e] + 1];
        }
        for (int64_t p = 0; p < n; ++p) off[p + 1] += off[p];
        pt.resize(2 * P);
        d.resize(2 * P);
        std::vector<int64_t> fill(off.begin(), off.end() - 1);
        for (size_t e = 0; e < P; ++e) {
            const int64_t a = pairs.i[e], b = pairs.j[e];
            pt[fill[a]] = b;
            d[fill[a]++] = pairs.dist[e];
            pt[fill[b]] = a;
            d[fill[b]++] = pairs.dist[e];
        }
    }
};

// Best assignment of one template instance on the free points (see _reference._Search).
class Search {
public:
    Search(const TemplateSpec& ct, const std::vector<double>& dist, const double* points,
           int64_t n, const EntryData& data, const Rows& rows, const std::vector<int64_t>& fixed,
           const std::vector<uint8_t>& used, Budget& budget, bool mirror_check)
        : ct_(ct), dist_(dist), points_(points), n_(n), data_(data), used_(used), rows_(rows),
          fixed_(fixed), budget_(budget), mirror_check_(mirror_check) {
        const int32_t m = ct.n_markers;
        for (int32_t k = 0; k < m; ++k) n_fixed_ += fixed[k] >= 0;
        for (int32_t k : ct.order)
            if (fixed[k] >= 0) order_.push_back(k);
        for (int32_t k : ct.order)
            if (fixed[k] < 0) order_.push_back(k);
        count_.assign(m, 0);
        linked_.assign(m, 0);
        max_missing_ = n_fixed_ ? m - n_fixed_ : ct.max_missing;
        assign_.assign(m, -1);
        support_.assign(m, 0);
        taken_.assign(static_cast<size_t>(n), 0);
        // Forward checking: a marker is dead when no free candidate is consistent with its
        // placed neighbours; dead markers will be missing, which bounds the search.
        missing_.assign(m, 0);
        dead_.assign(m, 0);
        is_cand_.assign(static_cast<size_t>(m) * static_cast<size_t>(n), 0);
        n_links_ = static_cast<int64_t>(ct.link_a.size());
    }

    // Candidates at one level of the deepening (_reference._Search._level): with at most
    // `limit` markers missing, a found marker keeps all but `limit` of its neighbours, so
    // its point has a candidate edge for that many of its links; markers left with none
    // are dead from the start.
    void level(int32_t limit) {
        const int32_t m = ct_.n_markers;
        cand_.clear();
        cand_off_.assign(static_cast<size_t>(m) + 1, 0);
        n_dead_ = 0;
        for (int32_t k = 0; k < m; ++k) {
            const int32_t need = std::max(ct_.need[k], ct_.degree[k] - limit * ct_.mult[k]);
            for (int64_t r = data_.cand_off[k]; r < data_.cand_off[k + 1]; ++r) {
                const int64_t p = data_.cand[r];
                const bool ok = !used_[p] && data_.links[k * n_ + p] >= need;
                is_cand_[k * n_ + p] = ok;
                if (ok) cand_.push_back(p);
            }
            cand_off_[k + 1] = static_cast<int64_t>(cand_.size());
            dead_[k] = fixed_[k] < 0 && cand_off_[k] == cand_off_[k + 1];
            n_dead_ += dead_[k];
        }
        // Domains (_reference._Search.dom): marker k's points are dom_[dbeg_[k] .. dend_[k]];
        // narrowed copies are appended and undone in stack order.
        dom_.assign(cand_.begin(), cand_.end());
        dbeg_.assign(cand_off_.begin(), cand_off_.end() - 1);
        dend_.assign(cand_off_.begin() + 1, cand_off_.end());
    }

    // Iterative deepening on the number of missing markers (see the reference).
    void run() {
        // The cap on misses by choice only grows when no assignment exists under it.
        for (cap_ = kMaxChosenMisses; cap_ <= std::max(max_missing_, kMaxChosenMisses);
             ++cap_) {
            for (limit_ = 0; limit_ <= max_missing_; ++limit_) {
                level(limit_);
                visit(0, 0, 0, 0.0, 0);
                if (has_best || budget_.exhausted) break;
            }
            if (has_best || budget_.exhausted) break;
        }
        if (budget_.exhausted) flags_ |= kBudget;
    }

    bool has_best = false;
    std::vector<int64_t> best;
    int32_t best_found = 0, best_misses = 0;
    double best_rms = 0.0;
    int32_t flags() const { return flags_; }

private:
    bool pruned(int32_t misses, double sse) const {
        const int32_t bound = misses + n_dead_;  // markers that will be missing, at least
        if (bound > limit_) return true;
        if (!has_best) return false;
        if (bound > best_misses) return true;
        // Every leaf of this level has as many misses as the best, so only a smaller RMS
        // could win; the leaf keeps at most n_links - lost links.
        const int64_t nl_most = n_links_ - lost_;
        return nl_most > 0 && std::sqrt(sse / static_cast<double>(nl_most)) > best_rms;
    }

    void visit(size_t k, int32_t misses, int32_t chosen, double sse, int64_t nl) {
        if (budget_.exhausted || pruned(misses, sse)) return;
        if (k == order_.size()) {
            leaf(misses, sse, nl);
            return;
        }
        const int32_t m = next(k);
        if (fixed_[m] >= 0) {
            if (budget_.take()) {
                double s = sse;
                int64_t c = nl;
                links(m, fixed_[m], s, c, false);
                place(k, m, fixed_[m], misses, chosen, s, c);
            }
            return;
        }
        int32_t placed_any = 0;
        // a marker that can no longer reach its support is missing, not a choice
        if (!dead_[m] && potential(m) >= ct_.support[m]) {
            // the domain may move while deeper levels append to it: iterate by index
            const int64_t first = dbeg_[m], last = dend_[m];
            for (int64_t it = first; it != last; ++it) {
                const int64_t p = dom_[it];
                if (!budget_.take()) return;
                if (taken_[p]) continue;
                double s = sse;
                int64_t c = nl;
                if (links(m, p, s, c, true)) {
                    placed_any = 1;
                    place(k, m, p, misses, chosen, s, c);
                }
            }
        }
        // A miss although a point fits is a choice; at most cap_ of them.
        if (placed_any && chosen >= cap_) return;
        if (misses < limit_ && (!has_best || misses < best_misses)) {
            if (budget_.take()) skip(k, m, misses, chosen + placed_any, sse, nl);
        }
    }

    // The marker to decide at depth k (_reference._Search._next): anchored markers first;
    // then, most constrained first, the undecided marker with the fewest free candidates
    // consistent with its placed neighbours (a dead one has none; ties: more links to placed
    // markers, then lower index); when none has a placed neighbour, the first undecided
    // one in the template order. The count is the domain's size at its last narrowing
    // (narrow(); points taken since by other markers are skipped when tried).
    int32_t next(size_t k) const {
        if (k < static_cast<size_t>(n_fixed_)) return order_[k];
        int32_t pick = -1, most = 0;
        int64_t fewest = 0;
        for (int32_t m = 0; m < ct_.n_markers; ++m) {
            if (assign_[m] >= 0 || missing_[m]) continue;
            if (dead_[m]) return m;  // nothing fits: the lowest index with no candidate
            const int32_t linked = linked_[m];
            if (!linked) continue;
            const int64_t count = count_[m];
            if (pick < 0 || count < fewest || (count == fewest && linked > most)) {
                pick = m;
                fewest = count;
                most = linked;
            }
        }
        if (pick >= 0) return pick;
        for (int32_t m : order_)
            if (assign_[m] < 0 && !missing_[m]) return m;
        return order_.back();  // unreachable: visit stops at depth n_markers
    }

    // Links of m that may still be consistent: to markers neither missing nor dead.
    int32_t potential(int32_t m) const {
        int32_t c = 0;
        for (const auto& e : ct_.adj[m]) c += !missing_[e.second] && !dead_[e.second];
        return c;
    }

    // Whether a placed neighbour of one of the markers can no longer reach its support.
    bool doomed(const int32_t* first, const int32_t* last) const {
        for (const int32_t* it = first; it != last; ++it)
            for (const auto& e : ct_.adj[*it]) {
                const int32_t nb = e.second;
                if (assign_[nb] >= 0 && fixed_[nb] < 0 && potential(nb) < ct_.support[nb])
                    return true;
            }
        return false;
    }

    struct Undo {
        int32_t marker;
        int64_t beg, end, count;
    };

    // Domains after placing m at p (_reference._Search._narrow): each neighbour keeps the
    // free points whose link to p is in range (a first narrowing takes them from p's
    // points by distance); markers left without a candidate are dead. Returns the trail
    // and newly_ marks to undo.
    std::pair<size_t, size_t> narrow(int32_t m, int64_t p) {
        const size_t trail_mark = trail_.size(), dead_mark = newly_.size();
        const double* row = dist_.data() + p * n_;
        for (const auto& [l, nb] : ct_.adj[m]) {
            const bool first = !linked_[nb]++;
            if (assign_[nb] >= 0 || missing_[nb] || dead_[nb] || fixed_[nb] >= 0) continue;
            const double lo = ct_.lo[l], hi = ct_.hi[l];
            trail_.push_back({nb, dbeg_[nb], dend_[nb], count_[nb]});
            const int64_t beg = static_cast<int64_t>(dom_.size());
            if (first) {
                const double* d0 = rows_.d.data() + rows_.off[p];
                const double* d1 = rows_.d.data() + rows_.off[p + 1];
                const int64_t* pt = rows_.pt.data() + rows_.off[p];
                for (const double* it = std::lower_bound(d0, d1, lo); it != d1 && *it <= hi;
                     ++it) {
                    const int64_t q = pt[it - d0];
                    if (is_cand_[nb * n_ + q] && !taken_[q]) dom_.push_back(q);
                }
            } else {
                for (int64_t i = dbeg_[nb]; i < dend_[nb]; ++i) {
                    const int64_t q = dom_[i];
                    if (!taken_[q] && lo <= row[q] && row[q] <= hi) dom_.push_back(q);
                }
            }
            dbeg_[nb] = beg;
            dend_[nb] = static_cast<int64_t>(dom_.size());
            count_[nb] = dend_[nb] - beg;
            if (!count_[nb]) {
                dead_[nb] = 1;
                newly_.push_back(nb);
            }
        }
        n_dead_ += static_cast<int32_t>(newly_.size() - dead_mark);
        return {trail_mark, dead_mark};
    }

    // Declares m missing (a dead marker moves from the bound into misses).
    void skip(size_t k, int32_t m, int32_t misses, int32_t chosen, double sse, int64_t nl) {
        const int32_t was_dead = dead_[m];
        n_dead_ -= was_dead;
        int64_t lost = 0;
        for (const auto& e : ct_.adj[m]) lost += !missing_[e.second];
        missing_[m] = 1;
        lost_ += lost;
        if (!doomed(&m, &m + 1)) visit(k + 1, misses + 1, chosen, sse, nl);
        missing_[m] = 0;
        lost_ -= lost;
        n_dead_ += was_dead;
    }

    // Checks the links of m to placed markers and accumulates their squared residuals.
    bool links(int32_t m, int64_t p, double& sse, int64_t& nl, bool check) const {
        const double* row = dist_.data() + p * n_;
        for (const auto& [l, other] : ct_.adj[m]) {
            const int64_t q = assign_[other];
            if (q < 0) continue;
            const double d = row[q];
            if (check && (d < ct_.lo[l] || d > ct_.hi[l])) return false;
            const double r = (d - ct_.center[l]) * ct_.weight[l];
            sse += r * r;
            nl += 1;
        }
        return true;
    }

    void place(size_t k, int32_t m, int64_t p, int32_t misses, int32_t chosen, double sse,
               int64_t nl) {
        assign_[m] = p;
        for (const auto& e : ct_.adj[m])
            if (assign_[e.second] >= 0 && e.second != m) {
                ++support_[m];
                ++support_[e.second];
            }
        taken_[p] = 1;
        const size_t dom_mark = dom_.size();
        const auto [trail_mark, mark] = narrow(m, p);
        if (!doomed(newly_.data() + mark, newly_.data() + newly_.size()))
            visit(k + 1, misses, chosen, sse, nl);
        taken_[p] = 0;
        for (size_t i = mark; i < newly_.size(); ++i) dead_[newly_[i]] = 0;
        n_dead_ -= static_cast<int32_t>(newly_.size() - mark);
        newly_.resize(mark);
        while (trail_.size() > trail_mark) {
            const Undo& u = trail_.back();
            dbeg_[u.marker] = u.beg;
            dend_[u.marker] = u.end;
            count_[u.marker] = u.count;
            trail_.pop_back();
        }
        dom_.resize(dom_mark);
        for (const auto& e : ct_.adj[m]) --linked_[e.second];
        for (const auto& e : ct_.adj[m])
            if (assign_[e.second] >= 0 && e.second != m) {
                --support_[m];
                --support_[e.second];
            }
        assign_[m] = -1;
    }

    void leaf(int32_t misses, double sse, int64_t nl) {
        const int32_t m_total = ct_.n_markers;
        for (int32_t m = 0; m < m_total; ++m)
            if (assign_[m] >= 0 && fixed_[m] < 0 && support_[m] < ct_.support[m]) return;
        const int32_t n_found = m_total - misses;
        if (n_fixed_ == 0 && n_found < std::min(3, m_total)) return;
        const double rms = nl > 0 ? std::sqrt(sse / static_cast<double>(nl)) : 0.0;
        if (has_best && !(n_found > best_found || (n_found == best_found && rms < best_rms)))
            return;
        if (mirror_check_ && mirrored()) {
            flags_ |= kMirrored;
            return;
        }
        best = assign_;
        has_best = true;
        best_found = n_found;
        best_misses = misses;
        best_rms = rms;
    }

    // Most complete quadruples flip sign; with none complete, chirality is undecided and
    // the leaf is rejected too.
    bool mirrored() const {
        if (ct_.quad_sign.empty()) return false;
        int agree = 0, flip = 0;
        for (size_t q = 0; q < ct_.quad_sign.size(); ++q) {
            const int64_t a = assign_[ct_.quads[4 * q]], b = assign_[ct_.quads[4 * q + 1]];
            const int64_t c = assign_[ct_.quads[4 * q + 2]], d = assign_[ct_.quads[4 * q + 3]];
            if (a < 0 || b < 0 || c < 0 || d < 0) continue;
            const double v = signed_volume(points_, a, b, c, d);
            if (v == 0.0) continue;
            if ((v > 0.0) == (ct_.quad_sign[q] > 0))
                ++agree;
            else
                ++flip;
        }
        return ct_.mirror_strict ? flip >= agree : flip > agree;
    }

    const TemplateSpec& ct_;
    const std::vector<double>& dist_;
    const double* points_;
    int64_t n_;
    const EntryData& data_;
    const std::vector<uint8_t>& used_;
    const Rows& rows_;
    const std::vector<int64_t>& fixed_;
    Budget& budget_;
    bool mirror_check_;
    int32_t n_fixed_ = 0, max_missing_ = 0, limit_ = 0, cap_ = kMaxChosenMisses, flags_ = 0;
    std::vector<int32_t> order_;
    std::vector<int64_t> cand_off_, cand_;
    std::vector<int64_t> assign_;
    std::vector<int32_t> support_;
    std::vector<uint8_t> taken_;
    std::vector<uint8_t> missing_, dead_, is_cand_;
    std::vector<int32_t> newly_;  // stack of markers made dead, undone on backtrack
    std::vector<int64_t> dom_, dbeg_, dend_, count_;
    std::vector<int32_t> linked_;
    std::vector<Undo> trail_;
    int32_t n_dead_ = 0;
    int64_t n_links_ = 0, lost_ = 0;  // lost: links with a missing end
};

// RMS of distance - expected length over the links between found markers
// (_reference.length_rms).
double length_rms(const TemplateSpec& ct, const std::vector<double>& dist, int64_t n,
                  const std::vector<int64_t>& idx) {
    double sse = 0.0;
    int64_t count = 0;
    for (size_t l = 0; l < ct.link_a.size(); ++l) {
        const int64_t a = idx[ct.link_a[l]], b = idx[ct.link_b[l]];
        if (a < 0 || b < 0) continue;
        const double r = dist[a * n + b] - ct.center[l];
        sse += r * r;
        ++count;
    }
    return count ? std::sqrt(sse / static_cast<double>(count)) : 0.0;
}

// Only pairs up to the longest link matter; dist gets every pair's length (n x n).
SortedPairs short_pairs(const double* points, int64_t n, double max_len,
                        std::vector<double>& dist) {
    return sorted_pairs(points, n, max_len, &dist);
}

}  // namespace

Matcher::Matcher(std::vector<TemplateSpec> templates, std::vector<int32_t> quotas)
    : templates_(std::move(templates)), quotas_(std::move(quotas)) {
    if (quotas_.empty() || templates_.size() % quotas_.size() != 0)
        throw std::invalid_argument("templates must be passes x quotas entries");
    first_link_.push_back(0);
    for (auto& t : templates_) {
        const size_t L = t.link_a.size();
        const size_t M = static_cast<size_t>(t.n_markers);
        if (t.link_b.size() != L || t.lo.size() != L || t.hi.size() != L ||
            t.center.size() != L || t.weight.size() != L || t.order.size() != M ||
            t.need.size() != M || t.support.size() != M ||
            t.quads.size() != 4 * t.quad_sign.size())
            throw std::invalid_argument("inconsistent template arrays");
        t.adj.assign(M, {});
        for (size_t l = 0; l < L; ++l) {
            const int32_t a = t.link_a[l], b = t.link_b[l];
            if (a < 0 || b < 0 || a >= t.n_markers || b >= t.n_markers)
                throw std::invalid_argument("link names a marker out of range");
            t.adj[a].emplace_back(static_cast<int32_t>(l), b);
            t.adj[b].emplace_back(static_cast<int32_t>(l), a);
        }
        t.degree.assign(M, 0);
        t.mult.assign(M, 1);
        for (size_t m = 0; m < M; ++m) {
            t.degree[m] = static_cast<int32_t>(t.adj[m].size());
            for (const auto& e : t.adj[m]) {
                int32_t same = 0;
                for (const auto& f : t.adj[m]) same += f.second == e.second;
                t.mult[m] = std::max(t.mult[m], same);
            }
        }
        for (int32_t q : t.quads)
            if (q < 0 || q >= t.n_markers) throw std::invalid_argument("bad quadruple");
        for (int32_t k : t.order)
            if (k < 0 || k >= t.n_markers) throw std::invalid_argument("bad marker order");
        lo_.insert(lo_.end(), t.lo.begin(), t.lo.end());
        hi_.insert(hi_.end(), t.hi.begin(), t.hi.end());
        first_link_.push_back(first_link_.back() + static_cast<int64_t>(L));
    }
    for (double h : hi_) max_hi_ = std::max(max_hi_, h);
}

FrameResult Matcher::identify(const double* points, int64_t n, const uint8_t* usable,
                              const std::vector<Anchor>& anchors, int64_t budget,
                              bool mirror_check) const {
    const size_t T = quotas_.size();
    const size_t E = templates_.size();
    std::vector<double> dist;
    const SortedPairs pairs = short_pairs(points, n, max_hi_, dist);
    const Rows rows(pairs, n);
    // Candidate edges of link g: rows edge_lo[g] .. edge_hi[g] - 1 of the sorted pairs,
    // the range candidate_pairs would list, without copying it.
    const size_t K = lo_.size();
    std::vector<int64_t> edge_lo(K), edge_hi(K);
    for (size_t g = 0; g < K; ++g) {
        const auto begin = pairs.dist.begin(), end = pairs.dist.end();
        edge_lo[g] = std::lower_bound(begin, end, lo_[g]) - begin;
        edge_hi[g] = std::max<int64_t>(edge_lo[g], std::upper_bound(begin, end, hi_[g]) - begin);
    }
    // Candidate points per marker: a candidate edge for at least need[m] of its links.
    // Computed when an entry is first searched (later passes are rarely needed).
    std::vector<EntryData> data(E);
    std::vector<uint8_t> have_data(E, 0);
    std::vector<int64_t> stamp(static_cast<size_t>(n), -1);
    auto candidates = [&](size_t t) -> const EntryData& {
        if (have_data[t]) return data[t];
        have_data[t] = 1;
        const TemplateSpec& ct = templates_[t];
        const size_t M = static_cast<size_t>(ct.n_markers);
        const size_t L = ct.link_a.size();
        EntryData& d = data[t];
        std::vector<int32_t> count(M * static_cast<size_t>(n), 0);
        for (size_t l = 0; l < L; ++l) {
            const int64_t g = first_link_[t] + static_cast<int64_t>(l);
            const int32_t a = ct.link_a[l], b = ct.link_b[l];
            if (edge_hi[g] - edge_lo[g] > 4 * n) {
                // many edges (a long, loose link): ask each point's row instead, one binary
                // search per point; the same points either way
                for (int64_t p = 0; p < n; ++p) {
                    const double* d1 = rows.d.data() + rows.off[p + 1];
                    const double* it = std::lower_bound(rows.d.data() + rows.off[p], d1, lo_[g]);
                    if (it != d1 && *it <= hi_[g]) {
                        ++count[a * n + p];
                        ++count[b * n + p];
                    }
                }
                continue;
            }
            for (int64_t e = edge_lo[g]; e < edge_hi[g]; ++e) {
                for (int64_t p : {static_cast<int64_t>(pairs.i[e]),
                                  static_cast<int64_t>(pairs.j[e])}) {
                    if (stamp[p] == g) continue;
                    stamp[p] = g;
                    ++count[a * n + p];
                    ++count[b * n + p];
                }
            }
        }
        d.cand_off.assign(M + 1, 0);
        for (size_t m = 0; m < M; ++m) {
            for (int64_t p = 0; p < n; ++p)
                if (count[m * n + p] >= ct.need[m]) d.cand.push_back(p);
            d.cand_off[m + 1] = static_cast<int64_t>(d.cand.size());
        }
        d.links = std::move(count);
        return d;
    };

    std::vector<uint8_t> used(static_cast<size_t>(n));
    for (int64_t p = 0; p < n; ++p) used[p] = !usable[p];
    Budget state;
    state.limit = budget;
    FrameResult out;
    std::vector<int32_t> count(T, 0);

    // Entry e's match becomes instance e % T: its ambiguous markers are unlabeled (their
    // points stay taken), then its points are marked used.
    std::vector<uint8_t> free(static_cast<size_t>(n));
    auto push = [&](size_t e, const std::vector<int64_t>& best, int32_t found, double rms,
                    int32_t flags, const std::vector<int64_t>& fixed) {
        const size_t t = e % T;
        for (int64_t q = 0; q < n; ++q) free[q] = !used[q];
        for (int64_t p : best)
            if (p >= 0) free[p] = 0;
        InstanceMatch im;
        im.tmpl = static_cast<int32_t>(t);
        im.instance = count[t]++;
        im.indices = best;
        im.flags = flags;
        const std::vector<int32_t> amb =
            disambiguate(templates_[e], dist, n, best, fixed, free);
        for (int32_t m : amb) im.indices[m] = -1;
        im.residual = length_rms(templates_[e], dist, n, im.indices);
        im.n_found = found - static_cast<int32_t>(amb.size());
        if (!amb.empty()) im.flags |= kAmbiguous;
        if (im.n_found < templates_[t].n_markers) im.flags |= kPartial;
        for (int64_t p : best)
            if (p >= 0) used[p] = 1;
        out.instances.push_back(std::move(im));
    };
    auto commit = [&](size_t t, const std::vector<int64_t>& best, const Search& s,
                      int32_t best_found, double best_rms, int32_t extra,
                      const std::vector<int64_t>& fixed) {
        out.flags |= s.flags() & (kMirrored | kBudget);
        push(t, best, best_found, best_rms, s.flags() | extra, fixed);
    };

    for (const Anchor& a : anchors)
        for (int64_t p : a.fixed)
            if (p >= 0) used[p] = 1;
    for (const Anchor& a : anchors) {
        const size_t t = static_cast<size_t>(a.tmpl);
        for (int64_t p : a.fixed)
            if (p >= 0) used[p] = 0;
        Search s(templates_[t], dist, points, n, candidates(t), rows, a.fixed, used, state,
                 mirror_check);
        s.run();
        for (int64_t p : a.fixed)
            if (p >= 0) used[p] = 1;
        if (s.has_best) {
            commit(t, s.best, s, s.best_found, s.best_rms, kAnchored, a.fixed);
        } else {  // budget ran out before any leaf: keep the anchors alone
            int32_t found = 0;
            for (int64_t p : a.fixed) found += p >= 0;
            commit(t, a.fixed, s, found, s.best_rms, kAnchored, a.fixed);
        }
    }

    // Best-first joint assignment; only matches that lost a point are searched again.
    struct Cached {
        bool valid = false;
        std::vector<int64_t> best;
        int32_t found = 0;
        double rms = 0.0;
        int32_t flags = 0;
    };
    for (size_t first = 0; first < E; first += T) {
        const int32_t extra = first ? kRelaxed : 0;
        std::vector<Cached> cache(T);
        std::vector<uint8_t> dirty(T, 1), dead(T, 0);
        while (true) {
            for (size_t t = 0; t < T; ++t) {
                if (count[t] < quotas_[t] && !dead[t] && dirty[t]) {
                    const TemplateSpec& ct = templates_[first + t];
                    const std::vector<int64_t> none(ct.n_markers, -1);
                    Search s(ct, dist, points, n, candidates(first + t), rows, none, used, state,
                             mirror_check);
                    s.run();
                    out.flags |= s.flags() & (kMirrored | kBudget);
                    cache[t] = Cached{s.has_best, s.best, s.best_found, s.best_rms, s.flags()};
                    dirty[t] = 0;
                    dead[t] = !s.has_best;
                }
            }
            int64_t pick = -1;
            for (size_t t = 0; t < T; ++t) {
                if (count[t] >= quotas_[t] || dead[t]) continue;
                if (pick < 0) {
                    pick = static_cast<int64_t>(t);
                    continue;
                }
                const Cached& a = cache[t];
                const Cached& b = cache[pick];
                const int32_t ma = templates_[t].n_markers - a.found;
                const int32_t mb = templates_[pick].n_markers - b.found;
                if (ma < mb || (ma == mb && a.rms < b.rms)) pick = static_cast<int64_t>(t);
            }
            if (pick < 0) break;
            const size_t t = static_cast<size_t>(pick);
            const Cached c = cache[t];
            push(first + t, c.best, c.found, c.rms, c.flags | extra,
                 std::vector<int64_t>(c.best.size(), -1));
            dirty[t] = 1;
            for (size_t u = 0; u < T; ++u) {
                if (u == t || count[u] >= quotas_[u] || dead[u] || dirty[u]) continue;
                for (int64_t p : cache[u].best)
                    if (p >= 0 && used[p]) {
                        dirty[u] = 1;
                        break;
                    }
            }
        }
    }
    out.nodes = state.nodes;
    return out;
}

}  // namespace mocapkit
