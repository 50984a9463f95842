// The fuzz build's stand-in for estimator/ekf/cov_kernels.cpp, whose SIMD kernels need GCC's vector builtins:
// the reference width only, no kernels, which the filter takes as "use the reference path" (cov_kernels.hpp).
#include "cov_kernels.hpp"

namespace rigsync
{

const CovKernels *cov_kernels(int, EkfIsa)
{
    return nullptr;
}
bool ekf_isa_supported(EkfIsa isa)
{
    return isa == EkfIsa::reference;
}
const char *ekf_isa_name(EkfIsa)
{
    return "reference";
}
EkfIsa ekf_isa_best()
{
    return EkfIsa::reference;
}

}  // namespace rigsync
