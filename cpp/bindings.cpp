// Python bindings of the core: arrays go in zero-copy and come out owned by NumPy.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <vector>

#include "mocapkit/pairs.hpp"

namespace nb = nanobind;
using namespace nb::literals;

using Points = nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
using Vector = nb::ndarray<const double, nb::shape<-1>, nb::c_contig, nb::device::cpu>;

// Hands a std::vector to NumPy without a copy; the capsule frees it with the array.
template <typename T>
nb::ndarray<nb::numpy, T, nb::ndim<1>> to_numpy(std::vector<T>&& v) {
    auto* heap = new std::vector<T>(std::move(v));
    nb::capsule owner(heap, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
    return nb::ndarray<nb::numpy, T, nb::ndim<1>>(heap->data(), {heap->size()}, owner);
}

void bind_identify(nb::module_& m);  // defined in the identify section below
void bind_track(nb::module_& m);     // defined in the track section below
void bind_fit(nb::module_& m);       // defined in the fit section below

NB_MODULE(_core, m) {
    m.doc() = "mocapkit C++ core";
    bind_identify(m);
    bind_track(m);
    bind_fit(m);

    m.def(
        "sorted_pairs",
        [](Points points) {
            mocapkit::SortedPairs s;
            {
                nb::gil_scoped_release release;
                s = mocapkit::sorted_pairs(points.data(), static_cast<int64_t>(points.shape(0)));
            }
            return nb::make_tuple(to_numpy(std::move(s.dist)), to_numpy(std::move(s.i)),
                                  to_numpy(std::move(s.j)));
        },
        "points"_a);

    m.def(
        "candidate_pairs",
        [](Points points, Vector lo, Vector hi) {
            if (lo.shape(0) != hi.shape(0))
                throw nb::value_error("lo and hi must have the same length");
            mocapkit::SortedPairs s;
            mocapkit::CandidatePairs c;
            {
                nb::gil_scoped_release release;
                s = mocapkit::sorted_pairs(points.data(), static_cast<int64_t>(points.shape(0)));
                c = mocapkit::candidate_pairs(s, lo.data(), hi.data(),
                                              static_cast<int64_t>(lo.shape(0)));
            }
            return nb::make_tuple(to_numpy(std::move(s.dist)), to_numpy(std::move(s.i)),
                                  to_numpy(std::move(s.j)), to_numpy(std::move(c.offsets)),
                                  to_numpy(std::move(c.index)));
        },
        "points"_a, "lo"_a, "hi"_a);
}

// -- identify: template graph matching (mocapkit.identify) ---------------------------------
#include <nanobind/stl/vector.h>

#include <time.h>

#include <chrono>
#include <cmath>
#include <stdexcept>

#include "mocapkit/identify.hpp"

namespace {

using Flags = nb::ndarray<const uint8_t, nb::shape<-1>, nb::c_contig, nb::device::cpu>;
using Offsets = nb::ndarray<const int64_t, nb::shape<-1>, nb::c_contig, nb::device::cpu>;

// Flat per-template arrays (concatenated, with offsets) -> TemplateSpecs.
mocapkit::Matcher make_matcher(const std::vector<int32_t>& n_markers,
                               const std::vector<int64_t>& link_off,
                               const std::vector<int32_t>& link_a,
                               const std::vector<int32_t>& link_b, const std::vector<double>& lo,
                               const std::vector<double>& hi, const std::vector<double>& center,
                               const std::vector<double>& weight,
                               const std::vector<int32_t>& order,
                               const std::vector<int32_t>& need,
                               const std::vector<int32_t>& support,
                               const std::vector<int32_t>& max_missing,
                               const std::vector<int64_t>& quad_off,
                               const std::vector<int32_t>& quads,
                               const std::vector<int32_t>& quad_sign,
                               const std::vector<int32_t>& mirror_strict,
                               const std::vector<double>& ambiguity,
                               const std::vector<int32_t>& quotas) {
    const size_t T = n_markers.size();
    if (link_off.size() != T + 1 || quad_off.size() != T + 1 || max_missing.size() != T ||
        mirror_strict.size() != T || ambiguity.size() != T || link_b.size() != link_a.size() ||
        lo.size() != link_a.size() || hi.size() != link_a.size() ||
        center.size() != link_a.size() || weight.size() != link_a.size() ||
        quads.size() != 4 * quad_sign.size() || link_off.front() != 0 || quad_off.front() != 0 ||
        link_off.back() != static_cast<int64_t>(link_a.size()) ||
        quad_off.back() != static_cast<int64_t>(quad_sign.size()))
        throw nb::value_error("inconsistent template offsets");
    std::vector<mocapkit::TemplateSpec> specs(T);
    size_t m0 = 0;
    for (size_t t = 0; t < T; ++t) {
        auto& s = specs[t];
        s.n_markers = n_markers[t];
        const size_t M = static_cast<size_t>(n_markers[t]);
        if (m0 + M > order.size() || m0 + M > need.size() || m0 + M > support.size())
            throw nb::value_error("inconsistent marker arrays");
        const auto l0 = link_off[t], l1 = link_off[t + 1];
        s.link_a.assign(link_a.begin() + l0, link_a.begin() + l1);
        s.link_b.assign(link_b.begin() + l0, link_b.begin() + l1);
        s.lo.assign(lo.begin() + l0, lo.begin() + l1);
        s.hi.assign(hi.begin() + l0, hi.begin() + l1);
        s.center.assign(center.begin() + l0, center.begin() + l1);
        s.weight.assign(weight.begin() + l0, weight.begin() + l1);
        s.order.assign(order.begin() + m0, order.begin() + m0 + M);
        s.need.assign(need.begin() + m0, need.begin() + m0 + M);
        s.support.assign(support.begin() + m0, support.begin() + m0 + M);
        s.max_missing = max_missing[t];
        s.mirror_strict = mirror_strict[t] != 0;
        s.ambiguity = ambiguity[t];
        const auto q0 = quad_off[t], q1 = quad_off[t + 1];
        s.quad_sign.assign(quad_sign.begin() + q0, quad_sign.begin() + q1);
        s.quads.assign(quads.begin() + 4 * q0, quads.begin() + 4 * q1);
        m0 += M;
    }
    return mocapkit::Matcher(std::move(specs), quotas);
}

// Instances of consecutive frames, flattened; row r of `indices` starts at index_off[r].
struct Flat {
    std::vector<int32_t> tmpl, instance, n_found, flags;
    std::vector<int64_t> indices;
    std::vector<double> residual;
    void add(const mocapkit::FrameResult& r) {
        for (const auto& im : r.instances) {
            tmpl.push_back(im.tmpl);
            instance.push_back(im.instance);
            n_found.push_back(im.n_found);
            flags.push_back(im.flags);
            residual.push_back(im.residual);
            indices.insert(indices.end(), im.indices.begin(), im.indices.end());
        }
    }
    nb::tuple take() {
        return nb::make_tuple(to_numpy(std::move(tmpl)), to_numpy(std::move(instance)),
                              to_numpy(std::move(indices)), to_numpy(std::move(residual)),
                              to_numpy(std::move(n_found)), to_numpy(std::move(flags)));
    }
};

// CPU time of this thread: on a shared machine, the time the frame took on one core.
int64_t thread_cpu_ns() {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return static_cast<int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

}  // namespace

void bind_identify(nb::module_& m) {
    nb::class_<mocapkit::Matcher>(m, "Matcher")
        .def("__init__",
             [](mocapkit::Matcher* self, const std::vector<int32_t>& n_markers,
                const std::vector<int64_t>& link_off, const std::vector<int32_t>& link_a,
                const std::vector<int32_t>& link_b, const std::vector<double>& lo,
                const std::vector<double>& hi, const std::vector<double>& center,
                const std::vector<double>& weight, const std::vector<int32_t>& order,
                const std::vector<int32_t>& need,
                const std::vector<int32_t>& support, const std::vector<int32_t>& max_missing,
                const std::vector<int64_t>& quad_off, const std::vector<int32_t>& quads,
                const std::vector<int32_t>& quad_sign, const std::vector<int32_t>& mirror_strict,
                const std::vector<double>& ambiguity, const std::vector<int32_t>& quotas) {
                 try {
                     new (self) mocapkit::Matcher(make_matcher(
                         n_markers, link_off, link_a, link_b, lo, hi, center, weight, order, need,
                         support, max_missing, quad_off, quads, quad_sign, mirror_strict,
                         ambiguity, quotas));
                 } catch (const std::invalid_argument& e) {
                     throw nb::value_error(e.what());
                 }
             })
        .def(
            "identify",
            [](const mocapkit::Matcher& self, Points points, Flags usable,
               const std::vector<int32_t>& anchor_tmpl, const std::vector<int64_t>& anchor_idx,
               int64_t budget, bool mirror_check) {
                const int64_t n = static_cast<int64_t>(points.shape(0));
                if (static_cast<int64_t>(usable.shape(0)) != n)
                    throw nb::value_error("usable must have one flag per point");
                std::vector<mocapkit::Anchor> anchors;
                size_t off = 0;
                for (int32_t t : anchor_tmpl) {
                    if (t < 0 || t >= static_cast<int32_t>(self.n_templates()))
                        throw nb::value_error("anchor names an unknown template");
                    const size_t M = static_cast<size_t>(self.templates()[t].n_markers);
                    if (off + M > anchor_idx.size())
                        throw nb::value_error("anchor indices too short");
                    mocapkit::Anchor a;
                    a.tmpl = t;
                    a.fixed.assign(anchor_idx.begin() + off, anchor_idx.begin() + off + M);
                    for (int64_t p : a.fixed)
                        if (p >= n) throw nb::value_error("anchor point out of range");
                    anchors.push_back(std::move(a));
                    off += M;
                }
                mocapkit::FrameResult r;
                {
                    nb::gil_scoped_release release;
                    r = self.identify(points.data(), n, usable.data(), anchors, budget,
                                      mirror_check);
                }
                Flat flat;
                flat.add(r);
                return nb::make_tuple(flat.take(), r.flags, r.nodes);
            },
            "points"_a, "usable"_a, "anchor_tmpl"_a, "anchor_idx"_a, "budget"_a,
            "mirror_check"_a)
        .def(
            "identify_sequence",
            [](const mocapkit::Matcher& self, Points points, Offsets offsets, int64_t budget,
               bool mirror_check) {
                const size_t F = offsets.shape(0) ? offsets.shape(0) - 1 : 0;
                const int64_t* off = offsets.data();
                for (size_t f = 0; f < F; ++f)
                    if (off[f] < 0 || off[f + 1] < off[f] ||
                        off[f + 1] > static_cast<int64_t>(points.shape(0)))
                        throw nb::value_error("offsets must rise within the points");
                Flat flat;
                std::vector<int64_t> inst_off{0}, nodes(F), time_ns(F), cpu_ns(F);
                std::vector<int32_t> flags(F);
                {
                    nb::gil_scoped_release release;
                    const std::vector<mocapkit::Anchor> none;
                    std::vector<uint8_t> usable;
                    for (size_t f = 0; f < F; ++f) {
                        const int64_t n = off[f + 1] - off[f];
                        const double* p = points.data() + 3 * off[f];
                        const auto t0 = std::chrono::steady_clock::now();
                        const int64_t c0 = thread_cpu_ns();
                        usable.assign(static_cast<size_t>(n), 0);
                        for (int64_t k = 0; k < n; ++k)
                            usable[k] = std::isfinite(p[3 * k]) && std::isfinite(p[3 * k + 1]) &&
                                        std::isfinite(p[3 * k + 2]);
                        const mocapkit::FrameResult r =
                            self.identify(p, n, usable.data(), none, budget, mirror_check);
                        const auto t1 = std::chrono::steady_clock::now();
                        cpu_ns[f] = thread_cpu_ns() - c0;
                        time_ns[f] =
                            std::chrono::duration_cast<std::chrono::nanoseconds>(t1 - t0).count();
                        flat.add(r);
                        inst_off.push_back(static_cast<int64_t>(flat.tmpl.size()));
                        flags[f] = r.flags;
                        nodes[f] = r.nodes;
                    }
                }
                return nb::make_tuple(to_numpy(std::move(inst_off)), flat.take(),
                                      to_numpy(std::move(flags)), to_numpy(std::move(nodes)),
                                      to_numpy(std::move(time_ns)), to_numpy(std::move(cpu_ns)));
            },
            "points"_a, "offsets"_a, "budget"_a, "mirror_check"_a);
}

// -- track: the common tracking frame (mocapkit.track.Labeler._push_tracked) -------------
#include "mocapkit/track.hpp"

namespace {

using Indices = nb::ndarray<const int64_t, nb::shape<-1>, nb::c_contig, nb::device::cpu>;
using OutIndices = nb::ndarray<int64_t, nb::shape<-1>, nb::c_contig, nb::device::cpu>;
using OutVector = nb::ndarray<double, nb::shape<-1>, nb::c_contig, nb::device::cpu>;
using OutPoints = nb::ndarray<double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
using State = nb::ndarray<double, nb::shape<-1, -1, 3>, nb::c_contig, nb::device::cpu>;
using Gain = nb::ndarray<const double, nb::shape<-1, -1>, nb::c_contig, nb::device::cpu>;
using OutFlags = nb::ndarray<bool, nb::shape<-1>, nb::c_contig, nb::device::cpu>;
using Covariance = nb::ndarray<double, nb::shape<-1, -1, -1>, nb::c_contig, nb::device::cpu>;

// The links of a tracking step, their previous lengths and the lengths' output, checked
// to be of one length.
mocapkit::TrackLinks track_links(const Indices& a, const Indices& b, const Vector& mid,
                                 const Vector& half, const Vector& step,
                                 const Vector& prev_len, const OutVector& d) {
    const size_t L = a.shape(0);
    if (b.shape(0) != L || mid.shape(0) != L || half.shape(0) != L || step.shape(0) != L ||
        prev_len.shape(0) != L || d.shape(0) != L)
        throw nb::value_error("link arrays must have the same length");
    return {a.data(), b.data(), mid.data(), half.data(), step.data(), static_cast<int64_t>(L)};
}

}  // namespace

void bind_track(nb::module_& m) {
    // The GIL stays held: a frame's work is 2-3 us, and releasing it gained nothing
    // measurable (4.5 us a call either way on 135_02.c3d, one thread), while with another
    // Python thread running, taking it back waits until that thread yields it (up to the
    // 5 ms switch interval), a thousand frames' worth of this work.
    m.def(
        "track_step",
        [](double gate, Indices link_a, Indices link_b, Vector mid, Vector half, Vector step,
           Points pred, Vector S, Points points, Vector prev_len, OutIndices best,
           OutIndices labels, OutPoints z, OutVector d) {
            const size_t T = pred.shape(0);
            if (S.shape(0) != T || best.shape(0) != T || z.shape(0) != T)
                throw nb::value_error("S, best and z must have one row per track");
            if (labels.shape(0) != points.shape(0))
                throw nb::value_error("labels must have one entry per point");
            const auto links = track_links(link_a, link_b, mid, half, step, prev_len, d);
            try {
                return mocapkit::track_step(pred.data(), S.data(), static_cast<int64_t>(T),
                                            points.data(),
                                            static_cast<int64_t>(points.shape(0)), gate,
                                            links, prev_len.data(), best.data(),
                                            labels.data(), z.data(), d.data());
            } catch (const std::invalid_argument& e) {
                throw nb::value_error(e.what());
            }
        },
        // the frame's constants first (mocapkit.track._fast binds them once); outputs
        // without implicit conversion, which would write into a temporary copy
        "gate"_a, "link_a"_a, "link_b"_a, "mid"_a, "half"_a, "step"_a, "pred"_a, "S"_a,
        "points"_a, "prev_len"_a, "best"_a.noconvert(), "labels"_a.noconvert(),
        "z"_a.noconvert(), "d"_a.noconvert());

    m.def(
        "nearest_step",
        [](double gate, Indices link_a, Indices link_b, Vector mid, Vector half, Vector step,
           Points pred, Vector S, Indices act, Vector cap2, Points points, Vector prev_len,
           OutIndices assigned, OutVector d, OutIndices taken) {
            const size_t T = pred.shape(0), K = act.shape(0);
            if (S.shape(0) != T || assigned.shape(0) != T)
                throw nb::value_error("S and assigned must have one entry per track");
            if (cap2.shape(0) != K)
                throw nb::value_error("cap2 must have one entry per tracked marker");
            if (taken.shape(0) != points.shape(0))
                throw nb::value_error("taken must have one entry per point");
            const auto links = track_links(link_a, link_b, mid, half, step, prev_len, d);
            try {
                return mocapkit::nearest_step(
                    pred.data(), S.data(), static_cast<int64_t>(T), act.data(), cap2.data(),
                    static_cast<int64_t>(K), points.data(),
                    static_cast<int64_t>(points.shape(0)), gate, links, prev_len.data(),
                    assigned.data(), d.data(), taken.data());
            } catch (const std::invalid_argument& e) {
                throw nb::value_error(e.what());
            }
        },
        "gate"_a, "link_a"_a, "link_b"_a, "mid"_a, "half"_a, "step"_a, "pred"_a, "S"_a,
        "act"_a, "cap2"_a, "points"_a, "prev_len"_a, "assigned"_a.noconvert(),
        "d"_a.noconvert(), "taken"_a.noconvert());

    m.def(
        "steady_update",
        [](State x, Gain K, Points z) {
            const size_t n = x.shape(0), T = x.shape(1);
            if (K.shape(0) != n || K.shape(1) != T || z.shape(0) != T)
                throw nb::value_error("K must be (n, T) and z (T, 3) for x of (n, T, 3)");
            mocapkit::steady_update(x.data(), K.data(), static_cast<int64_t>(n),
                                    static_cast<int64_t>(T), z.data());
        },
        "x"_a.noconvert(), "K"_a, "z"_a);

    m.def(
        "partial_update",
        [](State x, Covariance P, double r, Indices tracks, Points z) {
            const size_t n = x.shape(0), T = x.shape(1);
            if (P.shape(0) != n || P.shape(1) != n || P.shape(2) != T)
                throw nb::value_error("P must be (n, n, T) for x of (n, T, 3)");
            if (z.shape(0) != tracks.shape(0))
                throw nb::value_error("z must have one row per corrected track");
            try {
                mocapkit::partial_update(x.data(), P.data(), static_cast<int64_t>(n),
                                         static_cast<int64_t>(T), r, tracks.data(),
                                         static_cast<int64_t>(tracks.shape(0)), z.data());
            } catch (const std::invalid_argument& e) {
                throw nb::value_error(e.what());
            }
        },
        "x"_a.noconvert(), "P"_a.noconvert(), "r"_a, "tracks"_a, "z"_a);

    m.def(
        "advance",
        [](Indices assigned, Points points, Vector d, int64_t frame, int64_t keep,
           int64_t max_coast, OutFlags active, OutIndices miss, OutPoints last, State snapshot,
           OutVector prev_len, OutIndices len_frame, OutIndices try_wait,
           OutIndices next_try) {
            const size_t T = assigned.shape(0), L = d.shape(0);
            if (active.shape(0) != T || miss.shape(0) != T || last.shape(0) != T ||
                try_wait.shape(0) != T || next_try.shape(0) != T)
                throw nb::value_error("slot arrays must have the same length");
            if (prev_len.shape(0) != L || len_frame.shape(0) != L)
                throw nb::value_error("link arrays must have the same length");
            const bool snap = snapshot.shape(0) != 0;
            if (snap && (snapshot.shape(0) != T || snapshot.shape(1) != T))
                throw nb::value_error("snapshot must be (T, T, 3), or empty for none");
            try {
                return mocapkit::advance(
                    static_cast<int64_t>(T), static_cast<int64_t>(points.shape(0)),
                    static_cast<int64_t>(L), assigned.data(), points.data(), d.data(), frame,
                    keep, max_coast, active.data(), miss.data(), last.data(),
                    snap ? snapshot.data() : nullptr, prev_len.data(), len_frame.data(),
                    try_wait.data(), next_try.data());
            } catch (const std::invalid_argument& e) {
                throw nb::value_error(e.what());
            }
        },
        "assigned"_a, "points"_a, "d"_a, "frame"_a, "keep"_a, "max_coast"_a,
        "active"_a.noconvert(), "miss"_a.noconvert(), "last"_a.noconvert(),
        "snapshot"_a.noconvert(), "prev_len"_a.noconvert(), "len_frame"_a.noconvert(),
        "try_wait"_a.noconvert(), "next_try"_a.noconvert());
}

// -- fit: the LSTM decode's placement from the neighbourhood (mocapkit.fill.lstm._fit) ----
#include "mocapkit/fit.hpp"

void bind_fit(nb::module_& m) {
    using Stack = nb::ndarray<const double, nb::shape<-1, -1, 3>, nb::c_contig, nb::device::cpu>;
    using Weights = nb::ndarray<const double, nb::shape<-1, -1>, nb::c_contig, nb::device::cpu>;
    using OutPoints = nb::ndarray<double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
    using OutVector = nb::ndarray<double, nb::shape<-1>, nb::c_contig, nb::device::cpu>;
    using OutFlags = nb::ndarray<bool, nb::shape<-1>, nb::c_contig, nb::device::cpu>;
    m.def(
        "rigid_fits",
        [](Stack P, Stack Y, Weights w, int iterations, double tol, OutPoints out,
           OutVector res, OutFlags slow) {
            const size_t R = P.shape(0), S = P.shape(1);
            if (Y.shape(0) != R || Y.shape(1) != S || w.shape(0) != R || w.shape(1) != S)
                throw nb::value_error("P and Y must be (R, S, 3) and w (R, S)");
            if (out.shape(0) != R || res.shape(0) != R || slow.shape(0) != R)
                throw nb::value_error("out, res and slow must have one row per fit");
            nb::gil_scoped_release release;
            mocapkit::rigid_fits(P.data(), Y.data(), w.data(), static_cast<int64_t>(R),
                                 static_cast<int64_t>(S), iterations, tol, out.data(),
                                 res.data(), slow.data());
        },
        "P"_a, "Y"_a, "w"_a, "iterations"_a, "tol"_a, "out"_a.noconvert(),
        "res"_a.noconvert(), "slow"_a.noconvert());

    using Positions = nb::ndarray<const double, nb::shape<-1, -1, 3>, nb::c_contig,
                                  nb::device::cpu>;
    using Seen = nb::ndarray<const bool, nb::shape<-1, -1>, nb::c_contig, nb::device::cpu>;
    using Indices = nb::ndarray<const int64_t, nb::shape<-1>, nb::c_contig, nb::device::cpu>;
    m.def(
        "distance_spread",
        [](Positions Y, Seen observed, int64_t k, Indices near, int64_t step, OutVector sd) {
            const size_t N = Y.shape(0), M = Y.shape(1), S = near.shape(0);
            if (observed.shape(0) != N || observed.shape(1) != M)
                throw nb::value_error("observed must be (N, M) for Y of (N, M, 3)");
            if (sd.shape(0) != S || step < 1)
                throw nb::value_error("sd needs one entry per neighbour, and step >= 1");
            try {
                nb::gil_scoped_release release;
                mocapkit::distance_spread(Y.data(), observed.data(), static_cast<int64_t>(N),
                                          static_cast<int64_t>(M), k, near.data(),
                                          static_cast<int64_t>(S), step, sd.data());
            } catch (const std::invalid_argument& e) {
                throw nb::value_error(e.what());
            }
        },
        "Y"_a, "observed"_a, "k"_a, "near"_a, "step"_a, "sd"_a.noconvert());

    using Vector = nb::ndarray<const double, nb::shape<-1>, nb::c_contig, nb::device::cpu>;
    m.def(
        "onto_bones",
        [](OutPoints x, Positions A, Vector L, int iterations, double tol) {
            const size_t N = x.shape(0), E = A.shape(0);
            if (A.shape(1) != N || L.shape(0) != E)
                throw nb::value_error("A must be (E, N, 3) and L (E,) for x of (N, 3)");
            nb::gil_scoped_release release;
            mocapkit::onto_bones(x.data(), static_cast<int64_t>(N), A.data(), L.data(),
                                 static_cast<int64_t>(E), iterations, tol);
        },
        "x"_a.noconvert(), "A"_a, "L"_a, "iterations"_a, "tol"_a);
}
