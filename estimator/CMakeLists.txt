# estimator/: the rig parser, the error-state EKF library and the rigsync-estimator service (and the tags service).
add_subdirectory(rig)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/ekf/CMakeLists.txt)
  add_subdirectory(ekf)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/tags/CMakeLists.txt)
  add_subdirectory(tags)
endif()
