// Error-state EKF core: fixed-size Eigen per state dimension, block-sparse propagation, Joseph-form update.
#include "ekf.hpp"

#include <immintrin.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <iterator>
#include <type_traits>

namespace rigsync {

const char *block_name(Block b)
{
    switch (b) {
    case Block::pos: return "pos";
    case Block::vel: return "vel";
    case Block::att: return "att";
    case Block::accel_bias: return "accel_bias";
    case Block::gyro_bias: return "gyro_bias";
    case Block::accel_scale: return "accel_scale";
    case Block::gyro_scale: return "gyro_scale";
    case Block::cam_misalign: return "cam_misalign";
    default: return "?";
    }
}

StateLayout StateLayout::make(bool accel_scale, bool gyro_scale, bool cam_misalign)
{
    StateLayout l;
    l.offset.fill(-1);
    auto add = [&](Block b) {
        l.offset[(int)b] = l.dim;
        l.dim += 3;
    };
    add(Block::pos);
    add(Block::vel);
    add(Block::att);
    add(Block::accel_bias);
    add(Block::gyro_bias);
    if (accel_scale)
        add(Block::accel_scale);
    if (gyro_scale)
        add(Block::gyro_scale);
    if (cam_misalign)
        add(Block::cam_misalign);
    return l;
}

namespace {

// ---- covariance propagation kernels: F P F' block by block, in SIMD lanes of 2, 4 or 8 doubles ----
//
// P is stored column-major with its row count padded to NP (a multiple of 8; padding rows and columns are zero),
// so every column is a whole number of vectors at any width. The same generic code runs at each width: every
// lane performs the same operations in the same order (no FMA: the library is built with -ffp-contract=off), so
// the result is bit-for-bit the same whichever width the CPU offers; the width is only chosen at run time.
#define RS_INLINE inline __attribute__((always_inline))
typedef double V2 __attribute__((vector_size(16)));
typedef double V4 __attribute__((vector_size(32)));
typedef double V8 __attribute__((vector_size(64)));
typedef long long M2 __attribute__((vector_size(16)));
typedef long long M4 __attribute__((vector_size(32)));
typedef long long M8 __attribute__((vector_size(64)));

// F's blocks other than identity: p-v (dt I), v-v, v-att, v-accel bias, att-att, att-gyro bias, the bias decays
// (scalar), and the optional v-accel scale and att-gyro scale couplings; 3x3 blocks row-major
struct PropCoeffs {
    double dt = 0.0, fa = 1.0, fg = 1.0;
    double vv[9], va[9], vba[9], aa[9], abg[9], vsa[9], asg[9];
    int isa = -1, isg = -1;  // offsets of the accel and gyro scale blocks (-1: not in the layout)
    double q[3 * kBlockCount] = {};  // the discrete process noise on P's diagonal
    alignas(64) double qm[kMaxPaddedDim * kMaxPaddedDim] = {};  // the same as a padded diagonal matrix
};
constexpr int kP = 0, kV = 3, kA = 6, kBa = 9, kBg = 12, kCore = 15;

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

// Rows [r, r + L) of src F' (src is NP-padded, column-major). First pass (src = P, symmetric): the result is
// (P F')' = F P, written transposed through in-register L x L transposes, so the second pass reads F P by
// columns. Second pass (src = F P): dst = F P F', only the column blocks that reach the diagonal or beyond
// (the lower triangle is mirrored from the upper one afterwards).
// F's coefficients broadcast to whole vectors once per propagation (AVX and SSE2 have no broadcast operand: each
// scalar-by-vector product would broadcast again)
template <class V>
struct PropVecs {
    V dt, fa, fg, vv[9], va[9], vba[9], aa[9], abg[9], vsa[9], asg[9];
    int isa, isg;
    RS_INLINE explicit PropVecs(const PropCoeffs &k, bool scales)
    {
        auto b = [](double x) {
            V v;
            for (int i = 0; i < (int)(sizeof(V) / sizeof(double)); i++)
                v[i] = x;  // a broadcast (V{} + x would be an add: -0 + 0 is +0)
            return v;
        };
        dt = b(k.dt);
        fa = b(k.fa);
        fg = b(k.fg);
        for (int i = 0; i < 9; i++) {
            vv[i] = b(k.vv[i]);
            va[i] = b(k.va[i]);
            vba[i] = b(k.vba[i]);
            aa[i] = b(k.aa[i]);
            abg[i] = b(k.abg[i]);
            if (scales) {
                vsa[i] = b(k.vsa[i]);
                asg[i] = b(k.asg[i]);
            }
        }
        isa = k.isa;
        isg = k.isg;
    }
};
template <class V, class C>
RS_INLINE V dot3v(V x0, V x1, V x2, const C *row)
{
    return x0 * row[0] + x1 * row[1] + x2 * row[2];
}

// K: PropCoeffs (scalar coefficients: AVX-512 folds their broadcast into the multiply) or PropVecs<V>
template <class V, int L, int N, int NP, bool Second, class K>
RS_INLINE void prop_rows(double *__restrict dst, const double *__restrict src, int r, const K &k)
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
    const V v0 = S(kV), v1 = S(kV + 1), v2 = S(kV + 2);
    const V a0 = S(kA), a1 = S(kA + 1), a2 = S(kA + 2);
    const V b0 = S(kBa), b1 = S(kBa + 1), b2 = S(kBa + 2);
    const V g0 = S(kBg), g1 = S(kBg + 1), g2 = S(kBg + 2);
    if (want(kP)) {
        put(kP, S(kP) + k.dt * v0);
        put(kP + 1, S(kP + 1) + k.dt * v1);
        put(kP + 2, S(kP + 2) + k.dt * v2);
    }
    // v-v and att-att are I plus a skew matrix (diagonal exactly 1) and v-att is skew (diagonal exactly 0): only
    // their off-diagonal terms are multiplied
    const V vs[3] = {v0, v1, v2}, as[3] = {a0, a1, a2};
    for (int c = 0; c < 3; c++) {
        const int c1 = (c + 1) % 3, c2 = (c + 2) % 3;
        if (want(kV)) {
            V t = (vs[c] + (vs[c1] * k.vv[3 * c + c1] + vs[c2] * k.vv[3 * c + c2])) +
                  (as[c1] * k.va[3 * c + c1] + as[c2] * k.va[3 * c + c2]);
            t += dot3v(b0, b1, b2, k.vba + 3 * c);
            if constexpr (N > kCore)
                if (k.isa >= 0)
                    t += dot3v(S(k.isa), S(k.isa + 1), S(k.isa + 2), k.vsa + 3 * c);
            put(kV + c, t);
        }
        if (want(kA)) {
            V t = (as[c] + (as[c1] * k.aa[3 * c + c1] + as[c2] * k.aa[3 * c + c2])) + dot3v(g0, g1, g2, k.abg + 3 * c);
            if constexpr (N > kCore)
                if (k.isg >= 0)
                    t += dot3v(S(k.isg), S(k.isg + 1), S(k.isg + 2), k.asg + 3 * c);
            put(kA + c, t);
        }
    }
    if (want(kBa)) {
        put(kBa, k.fa * b0);
        put(kBa + 1, k.fa * b1);
        put(kBa + 2, k.fa * b2);
    }
    put(kBg, k.fg * g0);
    put(kBg + 1, k.fg * g1);
    put(kBg + 2, k.fg * g2);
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
// transposed in registers, the diagonal ones blended with their transpose) and returns whether the whole matrix
// is finite: x - x is exactly 0 for every finite x and NaN otherwise, summed over every upper entry.
template <class V, int L, int NP>
RS_INLINE bool mirror_upper_kernel(double *p)
{
    V lane;
    for (int i = 0; i < L; i++)
        lane[i] = (double)i;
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
    double sum = 0.0;
    for (int i = 0; i < L; i++)
        sum += fin[i];
    return std::isfinite(sum);
}

template <class V, int NP>
RS_INLINE bool finite_kernel(const double *p);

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
    double sum = 0.0;
    for (int i = 0; i < 8; i++)
        sum += fin[i];
    return std::isfinite(sum);
}

template <class V, int L, int N, int NP, bool PreBroadcast, bool BlockMirror>
RS_INLINE bool prop_kernel(double *__restrict p, double *__restrict t, const PropCoeffs &k)
{
    if constexpr (PreBroadcast) {
        const PropVecs<V> kv(k, N > kCore);
        for (int r = 0; r < N; r += L)
            prop_rows<V, L, N, NP, false>(t, p, r, kv);
        for (int r = 0; r < N; r += L)
            prop_rows<V, L, N, NP, true>(p, t, r, kv);
    } else {
        for (int r = 0; r < N; r += L)
            prop_rows<V, L, N, NP, false>(t, p, r, k);
        for (int r = 0; r < N; r += L)
            prop_rows<V, L, N, NP, true>(p, t, r, k);
    }
    // the process noise on the diagonal, one whole vector per column (a scalar store under the vector loads that
    // follow would stall them): Q is kept as a padded diagonal matrix
    for (int col = 0; col < N; col++) {
        const int r = col / L * L;
        vstore<V>(p + col * NP + r, vload<V>(p + col * NP + r) + vload<V>(k.qm + col * NP + r));
    }
    if constexpr (BlockMirror) {
        return mirror_upper_kernel<V, L, NP>(p);
    } else if constexpr (L == 8 && NP == 16) {
        return true;  // the caller (prop_avx512) mirrors: mirror16_avx512 inlines only into an AVX-512 function
    } else {
        // finite over the upper triangle (masked lanes below the diagonal), then the scalar mirror
        V lane, fin{};
        for (int i = 0; i < L; i++)
            lane[i] = (double)i;
        for (int col = 0; col < N; col++)
            for (int r = 0; r <= col; r += L) {
                const V v = vload<V>(p + col * NP + r);
                V d = v - v;
                if (r + L > col + 1)
                    d = lane <= (double)(col - r) ? d : V{};
                fin += d;
            }
        for (int col = 0; col < N; col++)
            for (int r = col + 1; r < N; r++)
                p[col * NP + r] = p[r * NP + col];
        double sum = 0.0;
        for (int i = 0; i < L; i++)
            sum += fin[i];
        return std::isfinite(sum);
    }
}

// x - x is exactly 0 for every finite x and NaN otherwise: one vectorised sum
template <class V, int NP>
RS_INLINE bool finite_kernel(const double *p)
{
    constexpr int L = (int)(sizeof(V) / sizeof(double));
    static_assert(NP * NP % (4 * L) == 0, "padded size");
    V acc[4] = {};  // four independent sums: not bound by the latency of one chain of adds
    for (int i = 0; i < NP * NP; i += 4 * L)
        for (int j = 0; j < 4; j++) {
            const V v = vload<V>(p + i + j * L);
            acc[j] += v - v;
        }
    const V a = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    double s = 0.0;
    for (int i = 0; i < L; i++)
        s += a[i];
    return std::isfinite(s);
}

template <int N, int NP>
bool prop_sse2(double *p, double *t, const PropCoeffs &k) { return prop_kernel<V2, 2, N, NP, true, true>(p, t, k); }
template <int N, int NP>
__attribute__((target("avx"))) bool prop_avx(double *p, double *t, const PropCoeffs &k)
{
    return prop_kernel<V4, 4, N, NP, true, true>(p, t, k);
}
template <int N, int NP>
__attribute__((target("avx512f"))) bool prop_avx512(double *p, double *t, const PropCoeffs &k)
{
    const bool finite = prop_kernel<V8, 8, N, NP, false, false>(p, t, k);
    if constexpr (NP == 16)
        return mirror16_avx512(p);
    return finite;
}
template <int NP>
bool finite_sse2(const double *p) { return finite_kernel<V2, NP>(p); }
template <int NP>
__attribute__((target("avx"))) bool finite_avx(const double *p) { return finite_kernel<V4, NP>(p); }
template <int NP>
__attribute__((target("avx512f"))) bool finite_avx512(const double *p) { return finite_kernel<V8, NP>(p); }

// Joseph form on the padded storage, first factor: B = P - K (P H')' (column by column, lanes along rows).
// k, pht: NP x M, column-major, zero padding rows; b's padding columns stay as they are (zero).
template <class V, int L, int N, int NP, int M>
RS_INLINE void joseph_b_kernel(double *__restrict b, const double *__restrict p, const double *__restrict k,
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

// Second factor and symmetrisation: T = (B - (B H') K') + (K R) K', then P = (T + T') / 2 through L x L block
// transposes (exactly symmetric: each pair of mirrored entries is the same sum).
template <class V, int L, int N, int NP, int M>
RS_INLINE bool joseph_p_kernel(double *__restrict p, double *__restrict t, const double *__restrict k,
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
    double sum = 0.0;
    for (int i = 0; i < L; i++)
        sum += fin[i];
    return std::isfinite(sum);
}

template <int N, int NP, int M>
struct JosephFns {
    static void b_sse2(double *b, const double *p, const double *k, const double *pht)
    {
        joseph_b_kernel<V2, 2, N, NP, M>(b, p, k, pht);
    }
    __attribute__((target("avx"))) static void b_avx(double *b, const double *p, const double *k, const double *pht)
    {
        joseph_b_kernel<V4, 4, N, NP, M>(b, p, k, pht);
    }
    __attribute__((target("avx512f"))) static void b_avx512(double *b, const double *p, const double *k,
                                                             const double *pht)
    {
        joseph_b_kernel<V8, 8, N, NP, M>(b, p, k, pht);
    }
    static bool p_sse2(double *p, double *t, const double *k, const double *bht, const double *kr)
    {
        return joseph_p_kernel<V2, 2, N, NP, M>(p, t, k, bht, kr);
    }
    __attribute__((target("avx"))) static bool p_avx(double *p, double *t, const double *k, const double *bht,
                                                      const double *kr)
    {
        return joseph_p_kernel<V4, 4, N, NP, M>(p, t, k, bht, kr);
    }
    __attribute__((target("avx512f"))) static bool p_avx512(double *p, double *t, const double *k, const double *bht,
                                                             const double *kr)
    {
        return joseph_p_kernel<V8, 8, N, NP, M>(p, t, k, bht, kr);
    }
};

template <int N>
class EkfImpl final : public Ekf {
    static constexpr int NP = (N + 7) / 8 * 8;
    using MatN = Eigen::Matrix<double, N, N>;
    using MatP = Eigen::Matrix<double, NP, NP>;
    using VecN = Eigen::Matrix<double, N, 1>;

public:
    EkfImpl(const StateLayout &l, const EarthModel &earth, const ProcessNoise &noise, EkfIsa isa)
        : earth_(earth), noise_(noise), isa_(isa)
    {
        layout_ = l;
        pp_.setZero();
        tt_.setZero();
        fpp_.setZero();  // its padding columns are never written
        switch (isa) {
        case EkfIsa::avx512:
            prop_ = &prop_avx512<N, NP>;
            nominal_ = &EkfImpl::propagate_avx512;
            finite_ = &finite_avx512<NP>;
            break;
        case EkfIsa::avx:
            prop_ = &prop_avx<N, NP>;
            nominal_ = &EkfImpl::propagate_sse2;
            finite_ = &finite_avx<NP>;
            break;
        default:
            prop_ = &prop_sse2<N, NP>;
            nominal_ = &EkfImpl::propagate_sse2;
            finite_ = &finite_sse2<NP>;
            break;
        }
        std::fill(std::begin(k_.vsa), std::end(k_.vsa), 0.0);
        std::fill(std::begin(k_.asg), std::end(k_.asg), 0.0);
        k_.isa = l.at(Block::accel_scale);
        k_.isg = l.at(Block::gyro_scale);
    }

    EkfIsa isa() const override { return isa_; }

    void propagate(const ImuInterval &imu) override { nominal_(this, imu); }

    // The strapdown and F's blocks, compiled twice: baseline, and for AVX-512 CPUs with the same IEEE operations
    // VEX-encoded (fewer register moves; measured 1 ms faster per 60000 samples there, slower built for AVX),
    // then the covariance kernel
    static void propagate_sse2(EkfImpl *e, const ImuInterval &imu) { e->propagate_body(imu); }
    __attribute__((target("avx512f"))) static void propagate_avx512(EkfImpl *e, const ImuInterval &imu)
    {
        e->propagate_body(imu);
    }

    RS_INLINE void propagate_body(const ImuInterval &imu)
    {
        const double dt = imu.dt_s;
        if (!(dt > 0.0))
            return;
        if (dt != cache_.dt)
            use_dt(dt);  // what depends on dt alone: nearly every interval has the nominal one
        PropCoeffs &k = k_;
        // the nominal state in plain scalars (3-vectors in SSE pairs stall on store forwarding)
        const Vec3 &w = earth_.omega_ie_site_rad_s, &g = earth_.g_site_m_s2;
        // C = R(q_site_from_body), element by element in named scalars (kept in registers)
        const double qw = x.q_site_from_body.w(), qx = x.q_site_from_body.x(), qy = x.q_site_from_body.y(),
                     qz = x.q_site_from_body.z();
        const double tx = 2 * qx, ty = 2 * qy, tz = 2 * qz;
        const double twx = tx * qw, twy = ty * qw, twz = tz * qw, txx = tx * qx, txy = ty * qx, txz = tz * qx;
        const double tyy = ty * qy, tyz = tz * qy, tzz = tz * qz;
        const double c00 = 1 - (tyy + tzz), c01 = txy - twz, c02 = txz + twy;
        const double c10 = txy + twz, c11 = 1 - (txx + tzz), c12 = tyz - twx;
        const double c20 = txz - twy, c21 = tyz + twx, c22 = 1 - (txx + tyy);
        // corrected increments: measured = (1 + s) * true + bias * dt
        // (a scale of exactly zero, as without the scale blocks, skips the division by 1: the same result)
        double t0 = imu.dtheta_rad[0] - x.gyro_bias_rad_s[0] * dt, t1 = imu.dtheta_rad[1] - x.gyro_bias_rad_s[1] * dt,
               t2 = imu.dtheta_rad[2] - x.gyro_bias_rad_s[2] * dt;
        double u0 = imu.dvel_m_s[0] - x.accel_bias_m_s2[0] * dt, u1 = imu.dvel_m_s[1] - x.accel_bias_m_s2[1] * dt,
               u2 = imu.dvel_m_s[2] - x.accel_bias_m_s2[2] * dt;
        if (x.gyro_scale != Vec3::Zero()) {
            t0 /= 1.0 + x.gyro_scale[0];
            t1 /= 1.0 + x.gyro_scale[1];
            t2 /= 1.0 + x.gyro_scale[2];
        }
        if (x.accel_scale != Vec3::Zero()) {
            u0 /= 1.0 + x.accel_scale[0];
            u1 /= 1.0 + x.accel_scale[1];
            u2 /= 1.0 + x.accel_scale[2];
        }
        {
            // rotation of the specific force during the interval: dv += 0.5 dth x dv
            const double r0 = t1 * u2 - t2 * u1, r1 = t2 * u0 - t0 * u2, r2 = t0 * u1 - t1 * u0;
            u0 += 0.5 * r0;
            u1 += 0.5 * r1;
            u2 += 0.5 * r2;
        }
        // the site frame turns with the Earth during the interval too (half of it, to first order)
        const double e0 = c00 * u0 + c01 * u1 + c02 * u2, e1 = c10 * u0 + c11 * u1 + c12 * u2,
                     e2 = c20 * u0 + c21 * u1 + c22 * u2;
        const double w0 = w[0], w1 = w[1], w2 = w[2], hdt = 0.5 * dt;
        const double s0 = e0 - hdt * (w1 * e2 - w2 * e1), s1 = e1 - hdt * (w2 * e0 - w0 * e2),
                     s2 = e2 - hdt * (w0 * e1 - w1 * e0);

        // nominal strapdown in the Earth-fixed site frame (Coriolis with the old velocity)
        const double vo0 = x.v_m_s[0], vo1 = x.v_m_s[1], vo2 = x.v_m_s[2];
        const double vn0 = vo0 + s0 + (g[0] - 2.0 * (w1 * vo2 - w2 * vo1)) * dt;
        const double vn1 = vo1 + s1 + (g[1] - 2.0 * (w2 * vo0 - w0 * vo2)) * dt;
        const double vn2 = vo2 + s2 + (g[2] - 2.0 * (w0 * vo1 - w1 * vo0)) * dt;
        x.v_m_s[0] = vn0;
        x.v_m_s[1] = vn1;
        x.v_m_s[2] = vn2;
        x.p_m[0] += 0.5 * (vo0 + vn0) * dt;
        x.p_m[1] += 0.5 * (vo1 + vn1) * dt;
        x.p_m[2] += 0.5 * (vo2 + vn2) * dt;
        // q = q_earth(-w dt) q exp(dth), normalised
        {
            const Quat dq = quat_exp(t0, t1, t2);
            const Quat &e = cache_.q_earth;
            const double aw = e.w() * qw - e.x() * qx - e.y() * qy - e.z() * qz;
            const double ax = e.w() * qx + e.x() * qw + e.y() * qz - e.z() * qy;
            const double ay = e.w() * qy - e.x() * qz + e.y() * qw + e.z() * qx;
            const double az = e.w() * qz + e.x() * qy - e.y() * qx + e.z() * qw;
            const double bw = dq.w(), bx = dq.x(), by = dq.y(), bz = dq.z();
            const double nw = aw * bw - ax * bx - ay * by - az * bz;
            const double nx = aw * bx + ax * bw + ay * bz - az * by;
            const double ny = aw * by - ax * bz + ay * bw + az * bx;
            const double nz = aw * bz + ax * by - ay * bx + az * bw;
            const double inv = 1.0 / std::sqrt(nw * nw + nx * nx + ny * ny + nz * nz);
            x.q_site_from_body = Quat(nw * inv, nx * inv, ny * inv, nz * inv);
        }

        // the transition matrix F, by named block (identity where not set): v-att = -[dv_site]x, v-accel bias =
        // att-gyro bias = -C dt, and the optional v-accel scale = -C diag(dv), att-gyro scale = -C diag(dth)
        k.va[0] = 0.0, k.va[1] = s2, k.va[2] = -s1;
        k.va[3] = -s2, k.va[4] = 0.0, k.va[5] = s0;
        k.va[6] = s1, k.va[7] = -s0, k.va[8] = 0.0;
        // element by element: a loop over an array of these scalars becomes one vector load of eight fresh scalar
        // stores, which stalls
        const double mdt = -dt;
        k.vba[0] = k.abg[0] = c00 * mdt;
        k.vba[1] = k.abg[1] = c01 * mdt;
        k.vba[2] = k.abg[2] = c02 * mdt;
        k.vba[3] = k.abg[3] = c10 * mdt;
        k.vba[4] = k.abg[4] = c11 * mdt;
        k.vba[5] = k.abg[5] = c12 * mdt;
        k.vba[6] = k.abg[6] = c20 * mdt;
        k.vba[7] = k.abg[7] = c21 * mdt;
        k.vba[8] = k.abg[8] = c22 * mdt;
        const double c[9] = {c00, c01, c02, c10, c11, c12, c20, c21, c22};
        if (k.isa >= 0) {
            const double dv[3] = {u0, u1, u2};
            for (int i = 0; i < 9; i++)
                k.vsa[i] = -c[i] * dv[i % 3];
        }
        if (k.isg >= 0) {
            const double dth[3] = {t0, t1, t2};
            for (int i = 0; i < 9; i++)
                k.asg[i] = -c[i] * dth[i % 3];
        }

        // F P F' block-wise in SIMD lanes, the upper triangle mirrored so P stays exactly symmetric
        // and the discrete process noise on the diagonal; the kernel also says whether P is still finite
        finite_p_ = prop_(pp_.data(), tt_.data(), k);
    }

    UpdateResult update(const Measurement &m) override
    {
        // fixed-size maths for the measurement dimensions in use (1, 2, 3, 6); others are refused
        switch (m.dim) {
        case 1: return update_fixed<1>(m);
        case 2: return update_fixed<2>(m);
        case 3: return update_fixed<3>(m);
        case 6: return update_fixed<6>(m);
        default: {
            UpdateResult r;
            r.numeric_failure = true;
            return r;
        }
        }
    }

    template <int M>
    UpdateResult update_fixed(const Measurement &m)
    {
        using MatM = Eigen::Matrix<double, M, M>;
        using VecM = Eigen::Matrix<double, M, 1>;
        UpdateResult res;
        // H is sparse: a few 3-wide blocks; every product with it runs over those blocks only
        std::array<Eigen::Matrix<double, M, 3>, 4> hb;
        std::array<int, 4> ho{};
        int nh = 0;
        for (int k = 0; k < m.nparts; k++) {
            const int o = layout_.at(m.parts[k].block);
            if (o < 0)
                continue;  // an inactive block: its error is held at zero
            ho[nh] = o;
            hb[nh++] = m.parts[k].h;
        }
        const VecM r = m.residual;
        const MatM rm = m.r;
        // every product on the padded storage (zero padding rows and columns stay zero): whole SIMD columns
        using MatPM = Eigen::Matrix<double, NP, M>;
        MatPM pht = MatPM::Zero();
        for (int q = 0; q < nh; q++)
            pht.noalias() += pp_.template middleCols<3>(ho[q]).lazyProduct(hb[q].transpose());
        MatM s = rm;
        for (int q = 0; q < nh; q++)
            s.noalias() += hb[q].lazyProduct(pht.template middleRows<3>(ho[q]));
        s = (0.5 * (s + s.transpose())).eval();
        res.s_diag = s.diagonal();
        MatM s_inv;
        if constexpr (M == 1) {
            if (!(s(0, 0) > 0.0)) {
                res.numeric_failure = true;
                return res;
            }
            s_inv(0, 0) = 1.0 / s(0, 0);
        } else {
            Eigen::LDLT<MatM> ldlt(s);
            if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) {
                res.numeric_failure = true;
                return res;
            }
            s_inv = ldlt.solve(MatM::Identity());
        }
        res.nis = r.dot(s_inv * r);
        if (!std::isfinite(res.nis)) {
            res.numeric_failure = true;
            return res;
        }
        if (m.gate_chi2 > 0.0) {
            res.test_ratio = res.nis / m.gate_chi2;
            if (res.test_ratio > 1.0)
                return res;
        }
        // K = P H' S^-1
        const MatPM k = pht * s_inv;
        const Eigen::Matrix<double, NP, 1> dxp = k * r;
        const VecN dx = dxp.template head<N>();
        // Joseph form P = (I - K H) P (I - K H)' + K R K', factor by factor in O(N^2 M) without forming I - K H:
        // B = (I - K H) P = P - K (P H')' (P symmetric), then B (I - K H)' = B - (B H') K'
        using J = JosephFns<N, NP, M>;
        const bool w8 = isa_ == EkfIsa::avx512, w4 = isa_ == EkfIsa::avx;
        (w8 ? J::b_avx512 : w4 ? J::b_avx : J::b_sse2)(fpp_.data(), pp_.data(), k.data(), pht.data());
        MatPM bht = MatPM::Zero();
        for (int q = 0; q < nh; q++)
            bht.noalias() += fpp_.template middleCols<3>(ho[q]).lazyProduct(hb[q].transpose());
        const MatPM kr = k * rm;
        // the second factor and P = (T + T') / 2, T in fpp_'s place
        finite_p_ = (w8 ? J::p_avx512 : w4 ? J::p_avx : J::p_sse2)(pp_.data(), fpp_.data(), k.data(), bht.data(),
                                                                   kr.data());
        inject(dx);
        res.accepted = true;
        return res;
    }

    bool pose_cov(Mat3 &p, Mat3 &v, Mat3 &att) const override
    {
        const StateLayout &L = layout_;
        auto put = [&](Block b, Mat3 &dst) {
            const int k = L.at(b);
            for (int j = 0; j < 3; j++)
                for (int i = 0; i < 3; i++)
                    dst(i, j) = pp_(k + i, k + j);
        };
        put(Block::pos, p);
        put(Block::vel, v);
        put(Block::att, att);
        return finite_p_;
    }

    Mat3 cov(Block a, Block b) const override
    {
        const int oa = layout_.at(a), ob = layout_.at(b);
        if (oa < 0 || ob < 0)
            return Mat3::Zero();
        return P().template block<3, 3>(oa, ob);
    }

    void reset_block(Block b, const Mat3 &c) override
    {
        const int o = layout_.at(b);
        if (o < 0)
            return;
        auto P = this->P();
        P.template middleRows<3>(o).setZero();
        P.template middleCols<3>(o).setZero();
        P.template block<3, 3>(o, o) = 0.5 * (c + c.transpose());
        finite_p_ = finite_(pp_.data());
    }

    void save(EkfSnapshot &s) const override
    {
        s.x = x;
        std::memcpy(s.p, pp_.data(), sizeof(double) * NP * NP);  // padding included: it is zero
        s.p_finite = finite_p_;
    }

    void restore(const EkfSnapshot &s) override
    {
        x = s.x;
        std::memcpy(pp_.data(), s.p, sizeof(double) * NP * NP);
        finite_p_ = s.p_finite;
    }

    Eigen::MatrixXd covariance() const override { return P(); }

    void set_covariance(const Eigen::MatrixXd &p) override
    {
        if (p.rows() == N && p.cols() == N)
            P() = 0.5 * (p + p.transpose());
        finite_p_ = finite_(pp_.data());
    }

    bool covariance_finite() const override { return finite_p_; }

private:
    Eigen::Block<MatP, N, N> P() { return pp_.template topLeftCorner<N, N>(); }
    Eigen::Block<const MatP, N, N> P() const { return pp_.template topLeftCorner<N, N>(); }
    // The dt-dependent coefficients of the last three interval lengths (a fix splits an interval in two, then the
    // nominal one comes back: a least-recently-used cache of three keeps it)
    struct DtSet {
        double dt = -1.0;
        Quat q_earth = Quat::Identity();
        double vv[9], aa[9], fa = 1.0, fg = 1.0, q[3 * kBlockCount];
        int64_t used = 0;
    };
    DtSet dts_[3];
    int64_t dt_clock_ = 0;
    void use_dt(double dt)
    {
        PropCoeffs &k = k_;
        int slot = -1, lru = 0;
        for (int i = 0; i < 3; i++) {
            if (dts_[i].dt == dt)
                slot = i;
            if (dts_[i].used < dts_[lru].used)
                lru = i;
        }
        if (slot < 0) {
            set_dt(dt);
            DtSet &d = dts_[lru];
            d.dt = dt;
            d.q_earth = cache_.q_earth;
            std::copy(k.vv, k.vv + 9, d.vv);
            std::copy(k.aa, k.aa + 9, d.aa);
            d.fa = k.fa;
            d.fg = k.fg;
            std::copy(k.q, k.q + 3 * kBlockCount, d.q);
            d.used = ++dt_clock_;
            return;
        }
        DtSet &d = dts_[slot];
        d.used = ++dt_clock_;
        cache_.dt = dt;
        cache_.q_earth = d.q_earth;
        std::copy(d.vv, d.vv + 9, k.vv);
        std::copy(d.aa, d.aa + 9, k.aa);
        k.dt = dt;
        k.fa = d.fa;
        k.fg = d.fg;
        std::copy(d.q, d.q + 3 * kBlockCount, k.q);
        for (int i = 0; i < N; i++)
            k.qm[i * NP + i] = k.q[i];
    }
    void set_dt(double dt)
    {
        const Vec3 &w_ie = earth_.omega_ie_site_rad_s;
        PropCoeffs &k = k_;
        cache_.dt = dt;
        cache_.q_earth = quat_exp(-w_ie * dt);
        store3(Mat3::Identity() - 2.0 * dt * skew(w_ie), k.vv);
        store3(Mat3::Identity() - dt * skew(w_ie), k.aa);
        k.dt = dt;
        k.fa = std::exp(-dt / noise_.accel_bias_tau_s);
        k.fg = std::exp(-dt / noise_.gyro_bias_tau_s);
        // discrete process noise: random walks grow with dt, the Gauss-Markov biases by sigma^2 (1 - f^2)
        const ProcessNoise &n = noise_;
        const double qv = n.vrw_m_s_sqrt_s * n.vrw_m_s_sqrt_s * dt;
        const double qa = n.arw_rad_sqrt_s * n.arw_rad_sqrt_s * dt;
        const double qba = n.accel_bias_sigma_m_s2 * n.accel_bias_sigma_m_s2 * (1.0 - k.fa * k.fa);
        const double qbg = n.gyro_bias_sigma_rad_s * n.gyro_bias_sigma_rad_s * (1.0 - k.fg * k.fg);
        const double qp = n.pos_rw_m_sqrt_s * n.pos_rw_m_sqrt_s * dt;
        const double qs = n.scale_rw_per_sqrt_s * n.scale_rw_per_sqrt_s * dt;
        const double qm = n.misalign_rw_rad_sqrt_s * n.misalign_rw_rad_sqrt_s * dt;
        const StateLayout &L = layout_;
        std::fill(std::begin(k.q), std::end(k.q), 0.0);
        auto set = [&](Block b, double q) {
            if (L.has(b))
                for (int i = 0; i < 3; i++)
                    k.q[L.at(b) + i] = q;
        };
        set(Block::pos, qp);
        set(Block::vel, qv);
        set(Block::att, qa);
        set(Block::accel_bias, qba);
        set(Block::gyro_bias, qbg);
        set(Block::accel_scale, qs);
        set(Block::gyro_scale, qs);
        set(Block::cam_misalign, qm);
        for (int i = 0; i < N; i++)
            k.qm[i * NP + i] = k.q[i];
    }
    static void store3(const Mat3 &m, double *row_major)
    {
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                row_major[3 * i + j] = m(i, j);
    }
    void add_diag(int o, double q)
    {
        for (int i = 0; i < 3; i++)
            pp_(o + i, o + i) += q;
    }
    void inject(const VecN &dx)
    {
        const StateLayout &L = layout_;
        x.p_m += dx.template segment<3>(L.at(Block::pos));
        x.v_m_s += dx.template segment<3>(L.at(Block::vel));
        x.q_site_from_body = quat_exp(dx.template segment<3>(L.at(Block::att))) * x.q_site_from_body;
        x.q_site_from_body.normalize();
        x.accel_bias_m_s2 += dx.template segment<3>(L.at(Block::accel_bias));
        x.gyro_bias_rad_s += dx.template segment<3>(L.at(Block::gyro_bias));
        if (L.has(Block::accel_scale))
            x.accel_scale += dx.template segment<3>(L.at(Block::accel_scale));
        if (L.has(Block::gyro_scale))
            x.gyro_scale += dx.template segment<3>(L.at(Block::gyro_scale));
        if (L.has(Block::cam_misalign)) {
            x.q_body_from_camfix = x.q_body_from_camfix * quat_exp(dx.template segment<3>(L.at(Block::cam_misalign)));
            x.q_body_from_camfix.normalize();
        }
    }

    EarthModel earth_;
    ProcessNoise noise_;
    EkfIsa isa_;
    bool (*prop_)(double *, double *, const PropCoeffs &) = nullptr;
    void (*nominal_)(EkfImpl *, const ImuInterval &) = nullptr;
    bool finite_p_ = true;  // every entry of P is finite (kept by every change of P)
    bool (*finite_)(const double *) = nullptr;
    MatP pp_;  // P, padded to NP rows and columns (zero padding)
    MatP tt_;  // scratch: F P, padded the same way
    MatP fpp_;  // update scratch
    PropCoeffs k_;
    struct DtCache {
        double dt = -1.0;
        Quat q_earth = Quat::Identity();
    } cache_;
};

}  // namespace

bool ekf_isa_supported(EkfIsa isa)
{
    switch (isa) {
    case EkfIsa::sse2: return true;
    case EkfIsa::avx: return __builtin_cpu_supports("avx");
    case EkfIsa::avx512: return __builtin_cpu_supports("avx512f");
    default: return false;
    }
}

const char *ekf_isa_name(EkfIsa isa)
{
    switch (isa) {
    case EkfIsa::sse2: return "sse2";
    case EkfIsa::avx: return "avx";
    case EkfIsa::avx512: return "avx512";
    default: return "?";
    }
}

EkfIsa ekf_isa_best()
{
    // RIGSYNC_EKF_ISA=sse2|avx|avx512 caps the width (tests, measurements); the result is the same at every width
    static const EkfIsa best = [] {
        EkfIsa cap = EkfIsa::avx512;
        if (const char *e = std::getenv("RIGSYNC_EKF_ISA")) {
            if (!std::strcmp(e, "sse2")) cap = EkfIsa::sse2;
            else if (!std::strcmp(e, "avx")) cap = EkfIsa::avx;
        }
        for (EkfIsa i : {EkfIsa::avx512, EkfIsa::avx})
            if ((int)i <= (int)cap && ekf_isa_supported(i))
                return i;
        return EkfIsa::sse2;
    }();
    return best;
}

std::unique_ptr<Ekf> ekf_create(const StateLayout &layout, const EarthModel &earth, const ProcessNoise &noise)
{
    return ekf_create(layout, earth, noise, ekf_isa_best());
}

std::unique_ptr<Ekf> ekf_create(const StateLayout &layout, const EarthModel &earth, const ProcessNoise &noise,
                                EkfIsa isa)
{
    // the propagation relies on the core blocks' fixed offsets
    if (layout.at(Block::pos) != 0 || layout.at(Block::vel) != 3 || layout.at(Block::att) != 6 ||
        layout.at(Block::accel_bias) != 9 || layout.at(Block::gyro_bias) != 12 || !ekf_isa_supported(isa))
        return nullptr;
    switch (layout.dim) {
    case 15: return std::make_unique<EkfImpl<15>>(layout, earth, noise, isa);
    case 18: return std::make_unique<EkfImpl<18>>(layout, earth, noise, isa);
    case 21: return std::make_unique<EkfImpl<21>>(layout, earth, noise, isa);
    case 24: return std::make_unique<EkfImpl<24>>(layout, earth, noise, isa);
    default: return nullptr;
    }
}

}  // namespace rigsync
