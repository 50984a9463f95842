# rigsync_ekf: the error-state EKF library (Eigen fixed-size, GeographicLib Earth model), one file per aiding source.
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_library(RIGSYNC_GEOGRAPHICLIB_LIB NAMES libGeographicLib.a GeographicLib Geographic REQUIRED)  # static first
find_path(GEOGRAPHICLIB_INCLUDE_DIR GeographicLib/NormalGravity.hpp REQUIRED)
# every aid_*.cpp is an aiding source (registered in aiding_sources.def)
file(GLOB RIGSYNC_AID_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/aid_*.cpp)
add_library(rigsync_ekf STATIC
  ekf.cpp ekf_layout.cpp ekf_model.cpp cov_kernels.cpp earth.cpp ekf_config.cpp aiding.cpp ${RIGSYNC_AID_SOURCES}
  estimator.cpp)
target_include_directories(rigsync_ekf PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${GEOGRAPHICLIB_INCLUDE_DIR})
target_link_libraries(rigsync_ekf PUBLIC rigsync_rig Eigen3::Eigen ${RIGSYNC_GEOGRAPHICLIB_LIB})
# bit-for-bit replay: no fast-math, no FMA contraction (also inside the AVX/AVX-512 kernels chosen at run time:
# every SIMD width then gives the same result)
target_compile_options(rigsync_ekf PRIVATE -O3 -fno-fast-math -ffp-contract=off -fno-tree-slp-vectorize -Wno-psabi -g1)  # line tables only: Eigen debug info is huge
