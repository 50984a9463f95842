# estimator/: the rig parser, the error-state EKF library and the rigsync-estimator service (and the tags service).
add_subdirectory(rig)
add_subdirectory(ekf)
add_executable(rigsync-estimator service/estimator_main.cpp service/estimator_lcm.cpp service/lcm_log_reader.cpp)
# Linked statically where the archives exist (liblcm from the venv's wheel, glib, pcre2; yaml-cpp and GeographicLib
# through rigsync_rig and rigsync_ekf; libstdc++): loading seven shared libraries took 1 ms of a 25 ms replay.
get_target_property(_est_lcm_so lcm IMPORTED_LOCATION_RELEASE)
get_filename_component(_est_lcm_dir "${_est_lcm_so}" DIRECTORY)
find_library(RIGSYNC_LCM_STATIC NAMES liblcm.a HINTS ${_est_lcm_dir} NO_DEFAULT_PATH)
find_library(RIGSYNC_GLIB_STATIC NAMES libglib-2.0.a)
find_library(RIGSYNC_PCRE2_STATIC NAMES libpcre2-8.a)
find_package(Threads REQUIRED)
if(RIGSYNC_LCM_STATIC AND RIGSYNC_GLIB_STATIC AND RIGSYNC_PCRE2_STATIC)
  target_link_libraries(rigsync-estimator PRIVATE rigsync_ekf ${RIGSYNC_LCM_STATIC} ${RIGSYNC_GLIB_STATIC}
                        ${RIGSYNC_PCRE2_STATIC} Threads::Threads rigsync_lcmtypes_cpp)
  target_link_options(rigsync-estimator PRIVATE -Wl,--as-needed)  # the shared liblcm is then not needed
else()
  target_link_libraries(rigsync-estimator PRIVATE rigsync_ekf rigsync_lcmtypes_cpp lcm)
endif()
target_link_options(rigsync-estimator PRIVATE -static-libstdc++ -static-libgcc)
target_compile_options(rigsync-estimator PRIVATE -O2 -g1)
install(TARGETS rigsync-estimator RUNTIME DESTINATION bin)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/tags/CMakeLists.txt)
  add_subdirectory(tags)
endif()
