#include "mocapkit/fit.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

namespace mocapkit {
namespace {

using M3 = double[3][3];

// C = det(X) X^-T: C_ij = X_{i+1,j+1} X_{i+2,j+2} - X_{i+1,j+2} X_{i+2,j+1} (mod 3)
void cofactors(const M3 X, M3 C) {
    for (int i = 0; i < 3; ++i) {
        const int a = (i + 1) % 3, b = (i + 2) % 3;
        for (int j = 0; j < 3; ++j) {
            const int c = (j + 1) % 3, d = (j + 2) % 3;
            C[i][j] = X[a][c] * X[b][d] - X[a][d] * X[b][c];
        }
    }
}

double det_from(const M3 X, const M3 C) {
    return X[0][0] * C[0][0] + X[0][1] * C[0][1] + X[0][2] * C[0][2];
}

double frob2(const M3 X) {
    double s = 0.0;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) s += X[i][j] * X[i][j];
    return s;
}

// The polar factor of X (here H^T) by the scaled Newton iteration; false where the
// caller must use the SVD.
bool polar(M3 X, int iterations, double tol) {
    const double size = std::sqrt(frob2(X));
    M3 C;
    cofactors(X, C);
    double det = det_from(X, C);
    if (!(det > 1e-6 * size * size * size)) return false;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
            X[i][j] /= size;
            C[i][j] /= size * size;
        }
    det /= size * size * size;
    for (int it = 0; it < iterations; ++it) {
        M3 inv_t;  // X^-T
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) inv_t[i][j] = C[i][j] / det;
        // X <- (z X + X^-T / z) / 2, z = (|X^-1| / |X|)^(1/2) for the first steps (Higham)
        const double z = it < 3 ? std::pow(frob2(inv_t) / frob2(X), 0.25) : 1.0;
        double change = 0.0;
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) {
                const double v = 0.5 * (z * X[i][j] + inv_t[i][j] / z);
                change = std::max(change, std::abs(v - X[i][j]));
                X[i][j] = v;
            }
        if (change < tol) return true;
        cofactors(X, C);
        det = det_from(X, C);
    }
    return false;
}

}  // namespace

void rigid_fits(const double* P, const double* Y, const double* w, int64_t R, int64_t S,
                int iterations, double tol, double* out, double* res, bool* slow) {
    for (int64_t r = 0; r < R; ++r) {
        const double* p = P + r * S * 3;
        const double* y = Y + r * S * 3;
        const double* wr = w + r * S;
        double cp[3] = {0, 0, 0}, cy[3] = {0, 0, 0};
        for (int64_t s = 0; s < S; ++s)
            for (int i = 0; i < 3; ++i) {
                cp[i] += wr[s] * p[s * 3 + i];
                cy[i] += wr[s] * y[s * 3 + i];
            }
        // X = H^T, H_ij = sum_s w_s (p_si - cp_i)(y_sj - cy_j)
        M3 X = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
        for (int64_t s = 0; s < S; ++s)
            for (int i = 0; i < 3; ++i)
                for (int j = 0; j < 3; ++j)
                    X[j][i] += wr[s] * (p[s * 3 + i] - cp[i]) * (y[s * 3 + j] - cy[j]);
        slow[r] = !polar(X, iterations, tol);
        if (slow[r]) continue;
        double e2 = 0.0;  // e^2 = sum_s w_s |Q (p_s - cp) - (y_s - cy)|^2
        for (int64_t s = 0; s < S; ++s)
            for (int i = 0; i < 3; ++i) {
                double q = 0.0;
                for (int j = 0; j < 3; ++j) q += X[i][j] * (p[s * 3 + j] - cp[j]);
                const double d = q - (y[s * 3 + i] - cy[i]);
                e2 += wr[s] * d * d;
            }
        res[r] = std::sqrt(e2);
        for (int i = 0; i < 3; ++i)  // the marker itself sits at p = 0
            out[r * 3 + i] = cy[i] - (X[i][0] * cp[0] + X[i][1] * cp[1] + X[i][2] * cp[2]);
    }
}

void distance_spread(const double* Y, const bool* observed, int64_t N, int64_t M,
                     int64_t k, const int64_t* near, int64_t S, int64_t step, double* sd) {
    if (k < 0 || k >= M) throw std::invalid_argument("marker out of range");
    for (int64_t s = 0; s < S; ++s)
        if (near[s] < 0 || near[s] >= M) throw std::invalid_argument("marker out of range");
    std::vector<double> sum(S, 0.0), sum2(S, 0.0);
    std::vector<int64_t> count(S, 0);
    for (int64_t n = 0; n < N; n += step) {
        if (!observed[n * M + k]) continue;
        const double* yk = Y + (n * M + k) * 3;
        for (int64_t s = 0; s < S; ++s) {
            const int64_t j = near[s];
            if (!observed[n * M + j]) continue;
            const double* yj = Y + (n * M + j) * 3;
            const double dx = yj[0] - yk[0], dy = yj[1] - yk[1], dz = yj[2] - yk[2];
            const double d2 = dx * dx + dy * dy + dz * dz;
            sum[s] += std::sqrt(d2);
            sum2[s] += d2;
            ++count[s];
        }
    }
    for (int64_t s = 0; s < S; ++s) {
        if (count[s] < 2) {  // a neighbour never seen with k weighs 0
            sd[s] = std::numeric_limits<double>::infinity();
            continue;
        }
        const double mean = sum[s] / count[s];
        sd[s] = std::sqrt(std::max(sum2[s] / count[s] - mean * mean, 0.0));
    }
}

void onto_bones(double* x, int64_t N, const double* A, const double* L, int64_t E,
                int iterations, double tol) {
    auto finite = [](const double* v) {
        return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]);
    };
    std::vector<int64_t> rows;
    std::vector<int64_t> n_ends;  // per row: how many ends are known
    for (int64_t n = 0; n < N; ++n) {
        if (!finite(x + n * 3)) continue;
        int64_t c = 0;
        for (int64_t e = 0; e < E; ++e) c += finite(A + (e * N + n) * 3);
        if (c > 0) {
            rows.push_back(n);
            n_ends.push_back(c);
        }
    }
    for (int it = 0; it < iterations; ++it) {
        double moved = 0.0;  // the largest step of the round, over all points
        for (size_t i = 0; i < rows.size(); ++i) {
            double* p = x + rows[i] * 3;
            double step[3] = {0, 0, 0};
            for (int64_t e = 0; e < E; ++e) {
                const double* a = A + (e * N + rows[i]) * 3;
                if (!finite(a)) continue;
                const double v[3] = {p[0] - a[0], p[1] - a[1], p[2] - a[2]};
                const double r = std::max(std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]),
                                          1e-12);
                // onto the sphere of end e: v (L / r - 1), averaged over the known ends
                const double f = (L[e] / r - 1.0) / static_cast<double>(n_ends[i]);
                for (int c = 0; c < 3; ++c) step[c] += f * v[c];
            }
            for (int c = 0; c < 3; ++c) {
                p[c] += step[c];
                moved = std::max(moved, std::abs(step[c]));
            }
        }
        if (moved < tol) break;
    }
}

}  // namespace mocapkit
