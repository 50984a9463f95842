// SIMD covariance kernels (SSE2, AVX, AVX-512): F P F' + Q from the model's Transition, and the Joseph update.
#pragma once

#include "ekf.hpp"
#include "ekf_model.hpp"

namespace rigsync {

// Storage: P column-major with its rows and columns padded to a multiple of 8 (the padding is zero), so every
// column is a whole number of vectors at any width.
constexpr int cov_padded_dim(int dim) { return (dim + 7) / 8 * 8; }

// The kernels for one state dimension at one SIMD width. Every width performs the same IEEE operations in the same
// order lane by lane (no FMA: the library is built with -ffp-contract=off), so all widths give the same bits; they
// differ from propagate_covariance_reference only by rounding (test_ekf_model).
struct CovKernels {
    // P = F P F' + Q, Q diagonal (q_diag: dim entries), exactly symmetric; scratch: a padded matrix. F must have the
    // model's shape (ekf_model.hpp): only F's blocks other than the identity are multiplied. Returns whether all of
    // P is finite.
    bool (*propagate)(double *p, double *scratch, const StateLayout &layout, const Transition &F, const double *q_diag);
    // The Joseph form P = (I - K H) P (I - K H)' + K R K' in two factors, indexed by the measurement dimension m
    // (1, 2, 3 or 6; nullptr otherwise). k, pht = P H', bht = B H', kr = K R: padded rows x m, column-major.
    // First: B = (I - K H) P = P - K (P H')'.
    void (*joseph_first[kMaxMeasDim + 1])(double *b, const double *p, const double *k, const double *pht);
    // Second: T = (B - (B H') K') + (K R) K' (t holds B and is overwritten), then P = (T + T') / 2; returns whether
    // all of P is finite.
    bool (*joseph_second[kMaxMeasDim + 1])(double *p, double *t, const double *k, const double *bht,
                                          const double *kr);
    // Whether every entry of the padded matrix is finite.
    bool (*finite)(const double *p);
};

// The kernels for dim 15, 18, 21 or 24 at a width the CPU has (nullptr otherwise, and for EkfIsa::reference).
const CovKernels *cov_kernels(int dim, EkfIsa isa);

}  // namespace rigsync
