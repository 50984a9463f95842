# tests/fuzz.cmake: the fuzz targets of issue 14 (the C subscribers, camera_frames.c, the command-line specs, the
# fifo edge lines, the replay's log reader, the rig and tuning readers); the older ones sit beside their tests.
if(RIGSYNC_FUZZ)
  rs_add_fuzz(fuzz_camera_frames fuzz/fuzz_camera_frames.c)
  target_link_libraries(fuzz_camera_frames PRIVATE camera_frames)
  rs_add_fuzz(fuzz_c_subscribers fuzz/fuzz_c_subscribers.c)
  target_link_libraries(fuzz_c_subscribers PRIVATE camera_frames rs_core)
  if(TARGET pps_edge)
    rs_add_fuzz(fuzz_cli_specs fuzz/fuzz_cli_specs.c)
    target_link_libraries(fuzz_cli_specs PRIVATE pps_edge rs_core rovins_parser m)
    rs_add_fuzz(fuzz_fifo_edge fuzz/fuzz_fifo_edge.c)
    target_link_libraries(fuzz_fifo_edge PRIVATE pps_edge)
  endif()
  rs_add_fuzz(fuzz_log_reader fuzz/fuzz_log_reader.cpp ${CMAKE_SOURCE_DIR}/estimator/service/lcm_log_reader.cpp)
  target_include_directories(fuzz_log_reader PRIVATE ${CMAKE_SOURCE_DIR}/estimator/service)
  if(TARGET rigsync_rig)
    # the tuning reader is in rigsync_ekf (GCC-only SIMD kernels, a heavy build): its own sources suffice, the
    # layout, the registry and the sources' sections (ekf_layout.cpp, aiding.cpp, aid_*.cpp), not the filter
    file(GLOB _aid_src ${CMAKE_SOURCE_DIR}/estimator/ekf/aid_*.cpp)
    find_package(Eigen3 3.3 REQUIRED NO_MODULE)
    rs_add_fuzz(fuzz_yaml_readers fuzz/fuzz_yaml_readers.cpp ${CMAKE_SOURCE_DIR}/estimator/ekf/ekf_config.cpp
                ${CMAKE_SOURCE_DIR}/estimator/ekf/ekf_layout.cpp ${CMAKE_SOURCE_DIR}/estimator/ekf/aiding.cpp
                ${_aid_src})
    target_include_directories(fuzz_yaml_readers PRIVATE ${CMAKE_SOURCE_DIR}/estimator/ekf ${GEOGRAPHICLIB_INCLUDE_DIR})
    target_link_libraries(fuzz_yaml_readers PRIVATE rigsync_rig Eigen3::Eigen)
  endif()
endif()
