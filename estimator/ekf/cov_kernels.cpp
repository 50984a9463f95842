// SIMD covariance kernels: F P F' + Q block by block and the Joseph update, in lanes of 2, 4 or 8 doubles.
#include "cov_kernels.hpp"

#include <immintrin.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace rigsync {

namespace {

// The same generic code runs at each width (GCC vector extensions); the width is only chosen at run time (no -march).
#define RS_INLINE inline __attribute__((always_inline))
typedef double V2 __attribute__((vector_size(16)));
typedef double V4 __attribute__((vector_size(32)));
typedef double V8 __attribute__((vector_size(64)));
typedef long long M2 __attribute__((vector_size(16)));
typedef long long M4 __attribute__((vector_size(32)));
typedef long long M8 __attribute__((vector_size(64)));

// the core blocks' offsets (ekf_create refuses other layouts); the optional blocks follow from kCore on
constexpr int kPos = 0, kVel = 3, kAtt = 6, kAccelBias = 9, kGyroBias = 12, kCore = 15;

template <class V>
constexpr int lanes = (int)(sizeof(V) / sizeof(double));

template <class V>
RS_INLINE V vload(const double *p)
{
    V v;
    std::memcpy(&v, p, sizeof v);
    return v;
}
template <class V>
RS_INLINE void vstore(double *p, V v)
{
    std::memcpy(p, &v, sizeof v);
}
template <class V>
RS_INLINE V broadcast(double x)
{
    V v;
    for (int i = 0; i < lanes<V>; i++)
        v[i] = x;  // (V{} + x would be an add: -0 + 0 is +0)
    return v;
}
template <class V>
RS_INLINE V lane_index()
{
    V v;
    for (int i = 0; i < lanes<V>; i++)
        v[i] = (double)i;
    return v;
}
// x - x is exactly 0 for every finite x and NaN otherwise: a sum of those says whether all were finite
template <class V>
RS_INLINE bool all_finite(V sum_of_differences)
{
    double s = 0.0;
    for (int i = 0; i < lanes<V>; i++)
        s += sum_of_differences[i];
    return std::isfinite(s);
}

// In-register transpose of L vectors of L lanes (butterfly stages of 1, 2, 4 lanes).
template <class V, class M>
RS_INLINE void tstage(V *x, int i, int h, M lo, M hi)
{
    const V a = x[i], b = x[i + h];
    x[i] = __builtin_shuffle(a, b, lo);
    x[i + h] = __builtin_shuffle(a, b, hi);
}
RS_INLINE void transpose(V2 *x) { tstage(x, 0, 1, M2{0, 2}, M2{1, 3}); }
RS_INLINE void transpose(V4 *x)
{
    for (int i : {0, 2})
        tstage(x, i, 1, M4{0, 4, 2, 6}, M4{1, 5, 3, 7});
    for (int i : {0, 1})
        tstage(x, i, 2, M4{0, 1, 4, 5}, M4{2, 3, 6, 7});
}
RS_INLINE void transpose(V8 *x)
{
    for (int i : {0, 2, 4, 6})
        tstage(x, i, 1, M8{0, 8, 2, 10, 4, 12, 6, 14}, M8{1, 9, 3, 11, 5, 13, 7, 15});
    for (int i : {0, 1, 4, 5})
        tstage(x, i, 2, M8{0, 1, 8, 9, 4, 5, 12, 13}, M8{2, 3, 10, 11, 6, 7, 14, 15});
    for (int i : {0, 1, 2, 3})
        tstage(x, i, 4, M8{0, 1, 2, 3, 8, 9, 10, 11}, M8{4, 5, 6, 7, 12, 13, 14, 15});
}

// ---- F P F' ----

// The Transition with every coefficient broadcast to a whole vector, once per propagation (SSE2 and AVX have no
// broadcast operand: each scalar-by-vector product would broadcast again). AVX-512 reads the Transition itself.
template <class V>
struct VMat3 {
    V e[9];  // row-major
    RS_INLINE V operator()(int r, int c) const { return e[3 * r + c]; }
};
template <class V>
struct VTransition {
    V dt_s, accel_bias, gyro_bias;
    VMat3<V> vel_vel, vel_att, vel_accel_bias, vel_accel_scale, vel_gyro_bias, vel_gyro_scale, att_att, att_gyro_bias,
        att_gyro_scale;
    RS_INLINE VTransition(const Transition &F, bool scales)
    {
        auto put = [](VMat3<V> &d, const Mat3 &m) {
            for (int r = 0; r < 3; r++)
                for (int c = 0; c < 3; c++)
                    d.e[3 * r + c] = broadcast<V>(m(r, c));
        };
        dt_s = broadcast<V>(F.dt_s);
        accel_bias = broadcast<V>(F.accel_bias);
        gyro_bias = broadcast<V>(F.gyro_bias);
        put(vel_vel, F.vel_vel);
        put(vel_att, F.vel_att);
        put(vel_accel_bias, F.vel_accel_bias);
        put(vel_gyro_bias, F.vel_gyro_bias);
        put(att_att, F.att_att);
        put(att_gyro_bias, F.att_gyro_bias);
        if (scales) {
            put(vel_accel_scale, F.vel_accel_scale);
            put(vel_gyro_scale, F.vel_gyro_scale);
            put(att_gyro_scale, F.att_gyro_scale);
        }
    }
};

// x[0] m(row, 0) + x[1] m(row, 1) + x[2] m(row, 2); m: a Mat3 or a VMat3
template <class V, class M3>
RS_INLINE V row_dot(const V *x, const M3 &m, int row)
{
    return x[0] * m(row, 0) + x[1] * m(row, 1) + x[2] * m(row, 2);
}

// Rows [r, r + L) of src F' (src padded, column-major). First pass (src = P, symmetric): the result (P F')' = F P is
// written transposed through in-register L x L transposes, so the second pass reads F P by columns. Second pass
// (src = F P): dst = F P F', only the column blocks that reach the diagonal or beyond (the upper triangle; the
// lower one is mirrored afterwards). F: a Transition or a VTransition.
template <class V, int L, int N, int NP, bool Second, class T>
RS_INLINE void prop_rows(double *__restrict dst, const double *__restrict src, int r, const T &F, int accel_scale_at,
                         int gyro_scale_at)
{
    auto S = [&](int col) { return vload<V>(src + col * NP + r); };
    V out[NP];
    auto want = [&](int first_col) { return !Second || r <= first_col + 2; };
    auto put = [&](int col, V v) {
        if constexpr (Second)
            vstore<V>(dst + col * NP + r, v);
        else
            out[col] = v;
    };
    const V vel[3] = {S(kVel), S(kVel + 1), S(kVel + 2)};
    const V att[3] = {S(kAtt), S(kAtt + 1), S(kAtt + 2)};
    const V accel_bias[3] = {S(kAccelBias), S(kAccelBias + 1), S(kAccelBias + 2)};
    const V gyro_bias[3] = {S(kGyroBias), S(kGyroBias + 1), S(kGyroBias + 2)};
    if (want(kPos))
        for (int i = 0; i < 3; i++)
            put(kPos + i, S(kPos + i) + F.dt_s * vel[i]);
    // F[vel, vel] and F[att, att] are I plus a skew matrix (diagonal exactly 1) and F[vel, att] is skew (diagonal
    // exactly 0): only their off-diagonal terms are multiplied
    for (int c = 0; c < 3; c++) {
        const int c1 = (c + 1) % 3, c2 = (c + 2) % 3;
        if (want(kVel)) {
            V t = (vel[c] + (vel[c1] * F.vel_vel(c, c1) + vel[c2] * F.vel_vel(c, c2))) +
                  (att[c1] * F.vel_att(c, c1) + att[c2] * F.vel_att(c, c2));
            t += row_dot(accel_bias, F.vel_accel_bias, c);
            t += row_dot(gyro_bias, F.vel_gyro_bias, c);
            if constexpr (N > kCore) {
                if (accel_scale_at >= 0) {
                    const V s[3] = {S(accel_scale_at), S(accel_scale_at + 1), S(accel_scale_at + 2)};
                    t += row_dot(s, F.vel_accel_scale, c);
                }
                if (gyro_scale_at >= 0) {
                    const V s[3] = {S(gyro_scale_at), S(gyro_scale_at + 1), S(gyro_scale_at + 2)};
                    t += row_dot(s, F.vel_gyro_scale, c);
                }
            }
            put(kVel + c, t);
        }
        if (want(kAtt)) {
            V t = (att[c] + (att[c1] * F.att_att(c, c1) + att[c2] * F.att_att(c, c2))) +
                  row_dot(gyro_bias, F.att_gyro_bias, c);
            if constexpr (N > kCore)
                if (gyro_scale_at >= 0) {
                    const V s[3] = {S(gyro_scale_at), S(gyro_scale_at + 1), S(gyro_scale_at + 2)};
                    t += row_dot(s, F.att_gyro_scale, c);
                }
            put(kAtt + c, t);
        }
    }
    if (want(kAccelBias))
        for (int i = 0; i < 3; i++)
            put(kAccelBias + i, F.accel_bias * accel_bias[i]);
    for (int i = 0; i < 3; i++)
        put(kGyroBias + i, F.gyro_bias * gyro_bias[i]);
    for (int e = kCore; e < N; e++)  // the optional blocks: identity rows of F
        if (!Second || r <= e)
            put(e, S(e));
    if constexpr (!Second) {
        for (int e = N; e < NP; e++)
            out[e] = V{};
        for (int c0 = 0; c0 < NP; c0 += L) {
            transpose(out + c0);
            for (int i = 0; i < L; i++)
                vstore<V>(dst + (r + i) * NP + c0, out[c0 + i]);
        }
    }
}

// Makes the NP x NP matrix exactly symmetric from its upper triangle (L x L blocks: the off-diagonal ones
// transposed in registers, the diagonal ones blended with their transpose) and returns whether it is finite.
template <class V, int L, int NP>
RS_INLINE bool mirror_upper_kernel(double *p)
{
    const V lane = lane_index<V>();
    V fin{};
    for (int bi = 0; bi < NP; bi += L)
        for (int bj = bi; bj < NP; bj += L) {
            V x[L], y[L];
            for (int c = 0; c < L; c++)
                x[c] = y[c] = vload<V>(p + (bj + c) * NP + bi);  // block (bi, bj), its columns
            transpose(y);
            if (bi == bj) {
                for (int c = 0; c < L; c++) {
                    x[c] = lane > (double)c ? y[c] : x[c];  // below the diagonal: the mirrored entry
                    vstore<V>(p + (bj + c) * NP + bi, x[c]);
                    fin += x[c] - x[c];
                }
            } else {
                for (int c = 0; c < L; c++) {
                    vstore<V>(p + (bi + c) * NP + bj, y[c]);
                    fin += x[c] - x[c];
                }
            }
        }
    return all_finite(fin);
}

// The 16 x 16 mirror in AVX-512 (the 15-state filter): the off-diagonal 8 x 8 block transposed in registers, the
// diagonal ones blended with their transpose through lane masks; the finiteness over the same registers.
__attribute__((target("avx512f"))) RS_INLINE bool mirror16_avx512(double *p)
{
    V8 x[8], y[8], fin{};
    for (int c = 0; c < 8; c++) {
        x[c] = vload<V8>(p + (8 + c) * 16);  // block (0, 1): rows 0-7 of columns 8-15
        fin += x[c] - x[c];
    }
    transpose(x);
    for (int c = 0; c < 8; c++)
        vstore<V8>(p + c * 16 + 8, x[c]);  // block (1, 0)
    for (int b : {0, 8}) {
        for (int c = 0; c < 8; c++)
            x[c] = y[c] = vload<V8>(p + (b + c) * 16 + b);
        transpose(y);
        for (int c = 0; c < 8; c++) {
            // lanes below the diagonal (row > column) take the mirrored entry
            x[c] = (V8)_mm512_mask_blend_pd((__mmask8)((0xFF << (c + 1)) & 0xFF), (__m512d)x[c], (__m512d)y[c]);
            vstore<V8>(p + (b + c) * 16 + b, x[c]);
            fin += x[c] - x[c];
        }
    }
    return all_finite(fin);
}

// F P F' (two passes of prop_rows), + Q, mirrored. PreBroadcast: F's coefficients as whole vectors first.
// BlockMirror: the mirror and finiteness in L x L blocks; otherwise the finiteness over the upper triangle and a
// scalar mirror, except at 8 lanes and NP = 16, where the caller mirrors (mirror16_avx512 inlines only into an
// AVX-512 function).
template <class V, int L, int N, int NP, bool PreBroadcast, bool BlockMirror>
RS_INLINE bool prop_kernel(double *__restrict p, double *__restrict t, const StateLayout &layout, const Transition &F,
                           const double *q_diag)
{
    const int sa = layout.at(Block::accel_scale), sg = layout.at(Block::gyro_scale);
    if constexpr (PreBroadcast) {
        const VTransition<V> fv(F, N > kCore);
        for (int r = 0; r < N; r += L)
            prop_rows<V, L, N, NP, false>(t, p, r, fv, sa, sg);
        for (int r = 0; r < N; r += L)
            prop_rows<V, L, N, NP, true>(p, t, r, fv, sa, sg);
    } else {
        for (int r = 0; r < N; r += L)
            prop_rows<V, L, N, NP, false>(t, p, r, F, sa, sg);
        for (int r = 0; r < N; r += L)
            prop_rows<V, L, N, NP, true>(p, t, r, F, sa, sg);
    }
    // Q on the diagonal: one whole vector per column with Q's entry in its lane (a scalar store under the vector
    // loads that follow would stall them)
    const V lane = lane_index<V>();
    for (int col = 0; col < N; col++) {
        const int r = col / L * L;
        const V q = lane == (double)(col - r) ? broadcast<V>(q_diag[col]) : V{};
        vstore<V>(p + col * NP + r, vload<V>(p + col * NP + r) + q);
    }
    if constexpr (BlockMirror) {
        return mirror_upper_kernel<V, L, NP>(p);
    } else if constexpr (L == 8 && NP == 16) {
        return true;
    } else {
        V fin{};
        for (int col = 0; col < N; col++)
            for (int r = 0; r <= col; r += L) {
                const V v = vload<V>(p + col * NP + r);
                V d = v - v;
                if (r + L > col + 1)
                    d = lane <= (double)(col - r) ? d : V{};  // rows up to the diagonal only
                fin += d;
            }
        for (int col = 0; col < N; col++)
            for (int r = col + 1; r < N; r++)
                p[col * NP + r] = p[r * NP + col];
        return all_finite(fin);
    }
}

template <class V, int NP>
RS_INLINE bool finite_kernel(const double *p)
{
    constexpr int L = lanes<V>;
    static_assert(NP * NP % (4 * L) == 0, "padded size");
    V acc[4] = {};  // four independent sums: not bound by the latency of one chain of adds
    for (int i = 0; i < NP * NP; i += 4 * L)
        for (int j = 0; j < 4; j++) {
            const V v = vload<V>(p + i + j * L);
            acc[j] += v - v;
        }
    return all_finite((acc[0] + acc[1]) + (acc[2] + acc[3]));
}

// ---- the Joseph update, factor by factor in O(N^2 M) without forming I - K H ----

// B = P - K (P H')' (column by column, lanes along rows); b's padding columns stay as they are (zero).
template <class V, int L, int N, int NP, int M>
RS_INLINE void joseph_first_kernel(double *__restrict b, const double *__restrict p, const double *__restrict k,
                                   const double *__restrict pht)
{
    for (int j = 0; j < N; j++)
        for (int r = 0; r < NP; r += L) {
            V acc = vload<V>(k + r) * pht[j];
            for (int m = 1; m < M; m++)
                acc += vload<V>(k + m * NP + r) * pht[m * NP + j];
            vstore<V>(b + j * NP + r, vload<V>(p + j * NP + r) - acc);
        }
}

// T = (B - (B H') K') + (K R) K', then P = (T + T') / 2 through L x L block transposes (exactly symmetric: each
// pair of mirrored entries is the same sum).
template <class V, int L, int N, int NP, int M>
RS_INLINE bool joseph_second_kernel(double *__restrict p, double *__restrict t, const double *__restrict k,
                                    const double *__restrict bht, const double *__restrict kr)
{
    for (int j = 0; j < N; j++)
        for (int r = 0; r < NP; r += L) {
            V a = vload<V>(bht + r) * k[j];
            for (int m = 1; m < M; m++)
                a += vload<V>(bht + m * NP + r) * k[m * NP + j];
            V c = vload<V>(kr + r) * k[j];
            for (int m = 1; m < M; m++)
                c += vload<V>(kr + m * NP + r) * k[m * NP + j];
            vstore<V>(t + j * NP + r, (vload<V>(t + j * NP + r) - a) + c);
        }
    const V half = V{} + 0.5;
    V fin{};
    for (int bi = 0; bi < NP; bi += L)
        for (int bj = bi; bj < NP; bj += L) {
            V x[L], y[L];
            for (int c = 0; c < L; c++) {
                x[c] = vload<V>(t + (bj + c) * NP + bi);  // block (bi, bj), its columns
                y[c] = vload<V>(t + (bi + c) * NP + bj);  // block (bj, bi)
            }
            transpose(y);
            for (int c = 0; c < L; c++) {
                x[c] = half * (x[c] + y[c]);
                fin += x[c] - x[c];
            }
            for (int c = 0; c < L; c++)
                vstore<V>(p + (bj + c) * NP + bi, x[c]);
            if (bi != bj) {
                transpose(x);
                for (int c = 0; c < L; c++)
                    vstore<V>(p + (bi + c) * NP + bj, x[c]);
            }
        }
    return all_finite(fin);
}

// ---- one set of entry points per width, each compiled for its instruction set ----

template <int N>
struct Sse2 {
    static constexpr int NP = cov_padded_dim(N);
    static bool propagate(double *p, double *t, const StateLayout &l, const Transition &F, const double *q)
    {
        return prop_kernel<V2, 2, N, NP, true, true>(p, t, l, F, q);
    }
    template <int M>
    static void joseph_first(double *b, const double *p, const double *k, const double *pht)
    {
        joseph_first_kernel<V2, 2, N, NP, M>(b, p, k, pht);
    }
    template <int M>
    static bool joseph_second(double *p, double *t, const double *k, const double *bht, const double *kr)
    {
        return joseph_second_kernel<V2, 2, N, NP, M>(p, t, k, bht, kr);
    }
    static bool finite(const double *p) { return finite_kernel<V2, NP>(p); }
};

template <int N>
struct Avx {
    static constexpr int NP = cov_padded_dim(N);
    __attribute__((target("avx"))) static bool propagate(double *p, double *t, const StateLayout &l,
                                                          const Transition &F, const double *q)
    {
        return prop_kernel<V4, 4, N, NP, true, true>(p, t, l, F, q);
    }
    template <int M>
    __attribute__((target("avx"))) static void joseph_first(double *b, const double *p, const double *k,
                                                             const double *pht)
    {
        joseph_first_kernel<V4, 4, N, NP, M>(b, p, k, pht);
    }
    template <int M>
    __attribute__((target("avx"))) static bool joseph_second(double *p, double *t, const double *k,
                                                              const double *bht, const double *kr)
    {
        return joseph_second_kernel<V4, 4, N, NP, M>(p, t, k, bht, kr);
    }
    __attribute__((target("avx"))) static bool finite(const double *p) { return finite_kernel<V4, NP>(p); }
};

template <int N>
struct Avx512 {
    static constexpr int NP = cov_padded_dim(N);
    __attribute__((target("avx512f"))) static bool propagate(double *p, double *t, const StateLayout &l,
                                                              const Transition &F, const double *q)
    {
        const bool finite = prop_kernel<V8, 8, N, NP, false, false>(p, t, l, F, q);
        if constexpr (NP == 16)
            return mirror16_avx512(p);
        return finite;
    }
    template <int M>
    __attribute__((target("avx512f"))) static void joseph_first(double *b, const double *p, const double *k,
                                                                 const double *pht)
    {
        joseph_first_kernel<V8, 8, N, NP, M>(b, p, k, pht);
    }
    template <int M>
    __attribute__((target("avx512f"))) static bool joseph_second(double *p, double *t, const double *k,
                                                                  const double *bht, const double *kr)
    {
        return joseph_second_kernel<V8, 8, N, NP, M>(p, t, k, bht, kr);
    }
    __attribute__((target("avx512f"))) static bool finite(const double *p) { return finite_kernel<V8, NP>(p); }
};

template <template <int> class W, int N>
const CovKernels *kernels_of()
{
    using K = W<N>;
    static const CovKernels k = {
        &K::propagate,
        {nullptr, &K::template joseph_first<1>, &K::template joseph_first<2>, &K::template joseph_first<3>, nullptr,
         nullptr, &K::template joseph_first<6>},
        {nullptr, &K::template joseph_second<1>, &K::template joseph_second<2>, &K::template joseph_second<3>,
         nullptr, nullptr, &K::template joseph_second<6>},
        &K::finite,
    };
    return &k;
}

template <template <int> class W>
const CovKernels *kernels_for_dim(int dim)
{
    switch (dim) {
    case 15: return kernels_of<W, 15>();
    case 18: return kernels_of<W, 18>();
    case 21: return kernels_of<W, 21>();
    case 24: return kernels_of<W, 24>();
    default: return nullptr;
    }
}

}  // namespace

const CovKernels *cov_kernels(int dim, EkfIsa isa)
{
    if (!ekf_isa_supported(isa))
        return nullptr;
    switch (isa) {
    case EkfIsa::sse2: return kernels_for_dim<Sse2>(dim);
    case EkfIsa::avx: return kernels_for_dim<Avx>(dim);
    case EkfIsa::avx512: return kernels_for_dim<Avx512>(dim);
    default: return nullptr;
    }
}

bool ekf_isa_supported(EkfIsa isa)
{
    switch (isa) {
    case EkfIsa::reference: return true;
    case EkfIsa::sse2: return true;
    case EkfIsa::avx: return __builtin_cpu_supports("avx");
    case EkfIsa::avx512: return __builtin_cpu_supports("avx512f");
    default: return false;
    }
}

const char *ekf_isa_name(EkfIsa isa)
{
    switch (isa) {
    case EkfIsa::reference: return "reference";
    case EkfIsa::sse2: return "sse2";
    case EkfIsa::avx: return "avx";
    case EkfIsa::avx512: return "avx512";
    default: return "?";
    }
}

EkfIsa ekf_isa_best()
{
    // RIGSYNC_EKF_ISA=sse2|avx|avx512 caps the width (tests, measurements; every width gives the same bits);
    // RIGSYNC_EKF_ISA=reference runs the plain Eigen propagation and update instead of the kernels
    static const EkfIsa best = [] {
        EkfIsa cap = EkfIsa::avx512;
        if (const char *e = std::getenv("RIGSYNC_EKF_ISA")) {
            if (!std::strcmp(e, "reference"))
                return EkfIsa::reference;
            if (!std::strcmp(e, "sse2"))
                cap = EkfIsa::sse2;
            else if (!std::strcmp(e, "avx"))
                cap = EkfIsa::avx;
            else if (std::strcmp(e, "avx512"))
                fprintf(stderr, "rigsync: RIGSYNC_EKF_ISA=%s is none of reference, sse2, avx, avx512: ignored\n", e);
        }
        for (EkfIsa i : {EkfIsa::avx512, EkfIsa::avx})
            if ((int)i <= (int)cap && ekf_isa_supported(i))
                return i;
        return EkfIsa::sse2;
    }();
    return best;
}

}  // namespace rigsync
