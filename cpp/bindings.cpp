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

NB_MODULE(_core, m) {
    m.doc() = "mocapkit C++ core";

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
