# estimator/: the rig parser, the error-state EKF library and the rigsync-estimator service (and the tags service).
add_subdirectory(rig)
add_subdirectory(ekf)
# rigsync_cxx_service: what the C++ services share: CLI, signals, sd_notify/watchdog, HEALTH, guarded LCM decoding
add_library(rigsync_cxx_service STATIC service/rs_cxx_service.cpp service/lcm_codec.cpp)
target_include_directories(rigsync_cxx_service PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/service)
target_link_libraries(rigsync_cxx_service PUBLIC rigsync_lcmtypes_cpp lcm)
target_compile_definitions(rigsync_cxx_service PRIVATE RIGSYNC_VERSION="${PROJECT_VERSION}")
add_executable(rigsync-estimator service/estimator_main.cpp service/estimator_lcm.cpp service/lcm_log_reader.cpp)
# LCM and glib stay shared: they are LGPL, and a static link would oblige every appliance image to ship our objects
# for relinking. yaml-cpp and GeographicLib (MIT, through rigsync_rig and rigsync_ekf) and libstdc++ (runtime
# exception) are linked statically where archives exist: fewer shared libraries to load at each replay's start.
target_link_libraries(rigsync-estimator PRIVATE rigsync_ekf rigsync_cxx_service rigsync_lcmtypes_cpp lcm)
target_link_options(rigsync-estimator PRIVATE -static-libstdc++ -static-libgcc)
target_compile_options(rigsync-estimator PRIVATE -O2 -g1)
install(TARGETS rigsync-estimator RUNTIME DESTINATION bin)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/tags/CMakeLists.txt)
  add_subdirectory(tags)
endif()
