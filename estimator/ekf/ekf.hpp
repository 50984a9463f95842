// The error-state EKF: its API (propagate over an IMU interval, one generic Joseph-form update, named blocks of P).
#pragma once

#include <memory>

#include "earth.hpp"
#include "ekf_model.hpp"
#include "ekf_state.hpp"

namespace rigsync {

constexpr int kMaxMeasDim = 6;
constexpr int kMaxStateDim = 3 * kBlockCount;

using MeasVec = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxMeasDim, 1>;
using MeasMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxMeasDim, kMaxMeasDim>;
using MeasJac = Eigen::Matrix<double, Eigen::Dynamic, 3, 0, kMaxMeasDim, 3>;

// A linearised measurement: residual = z - h(x), with the Jacobian given per named state block.
struct Measurement {
    struct Part {
        Block block;
        MeasJac h;  // d residual prediction / d error block (dim x 3)
    };
    int dim = 0;
    MeasVec residual;
    MeasMat r;                  // measurement noise covariance
    std::array<Part, 4> parts;  // the blocks this measurement touches
    int nparts = 0;
    double gate_chi2 = 0.0;     // reject when NIS > gate_chi2 (0: never)

    void init(int d)
    {
        dim = d;
        residual.setZero(d);
        r.setZero(d, d);
        nparts = 0;
    }
    MeasJac &jac(Block b)
    {
        parts[nparts].block = b;
        parts[nparts].h.setZero(dim, 3);
        return parts[nparts++].h;
    }
};

struct UpdateResult {
    bool accepted = false;
    double nis = 0.0;          // residual' S^-1 residual
    double test_ratio = 0.0;   // nis / gate (0 when not gated)
    double log_det_s = 0.0;    // log det S (with nis: the measurement's likelihood under the filter)
    MeasVec s_diag;            // diagonal of S
    bool numeric_failure = false;
};

// Saved filter (nominal + covariance) for the late-fix history; p is the filter's own padded covariance storage
// (only the filter that saved it reads it back: Ekf::covariance() is the matrix).
constexpr int kMaxPaddedDim = (kMaxStateDim + 7) / 8 * 8;
struct EkfSnapshot {
    NominalState x;
    alignas(64) double p[kMaxPaddedDim * kMaxPaddedDim];
    bool p_finite = true;
};

// How the covariance is propagated and updated: the SIMD kernels (cov_kernels.hpp) at a width of 2, 4 or 8 lanes,
// which all give bit-for-bit the same result (the same operations lane by lane, no FMA), or the plain Eigen
// reference of the model (ekf_model.hpp), equal to them to rounding. The widest width the CPU supports is chosen at
// run time; RIGSYNC_EKF_ISA=sse2|avx|avx512 caps it, RIGSYNC_EKF_ISA=reference selects the reference.
enum class EkfIsa : int { reference = -1, sse2 = 0, avx = 1, avx512 = 2 };
bool ekf_isa_supported(EkfIsa isa);
const char *ekf_isa_name(EkfIsa isa);
EkfIsa ekf_isa_best();

class Ekf {
public:
    virtual ~Ekf() = default;
    NominalState x;  // the nominal state; aiding code reads it to build measurements

    const StateLayout &layout() const { return layout_; }
    // Propagates the nominal state and covariance over one IMU interval (or a split part of one).
    virtual void propagate(const ImuInterval &imu) = 0;
    // The generic update: gate, Kalman gain, Joseph-form covariance, error injection.
    virtual UpdateResult update(const Measurement &m) = 0;
    virtual Mat3 cov(Block a, Block b) const = 0;
    // What every pose publishes: the position, velocity and attitude blocks; returns whether all of P is finite.
    virtual bool pose_cov(Mat3 &p, Mat3 &v, Mat3 &att) const = 0;
    // Sets a block's covariance and clears its correlations with the rest (initialisation, resets).
    virtual void reset_block(Block b, const Mat3 &c) = 0;
    virtual void save(EkfSnapshot &s) const = 0;
    virtual void restore(const EkfSnapshot &s) = 0;
    virtual bool covariance_finite() const = 0;
    virtual Eigen::MatrixXd covariance() const = 0;               // the full matrix (tests, diagnostics)
    virtual void set_covariance(const Eigen::MatrixXd &p) = 0;    // symmetrised; ignored unless dim x dim
    virtual EkfIsa isa() const = 0;

protected:
    StateLayout layout_;
};

// Builds the filter for a layout (dimension 15 to 24) with the site's Earth model.
std::unique_ptr<Ekf> ekf_create(const StateLayout &layout, const EarthModel &earth, const ProcessNoise &noise);
// The same with a given SIMD width (nullptr when the CPU lacks it).
std::unique_ptr<Ekf> ekf_create(const StateLayout &layout, const EarthModel &earth, const ProcessNoise &noise,
                                EkfIsa isa);

}  // namespace rigsync
