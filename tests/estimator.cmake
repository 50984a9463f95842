# Estimator tests: rig parser and EKF unit tests (C++), registered with rs_add_test.
if(TARGET rigsync_rig)
  rs_add_test(test_ekf_rig_parser unit/test_ekf_rig_parser.cpp)
  target_link_libraries(test_ekf_rig_parser PRIVATE rigsync_rig)
  target_compile_definitions(test_ekf_rig_parser PRIVATE RIG_EXAMPLE_PATH="${CMAKE_SOURCE_DIR}/estimator/rig.example.yaml")
endif()
