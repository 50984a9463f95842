# tests for estimator/tags: the fix maths and frame decoding (C++), a fuzz target; the Python tests run under pytest.
if(TARGET rigsync_tags)
  rs_add_test(test_tags_pose unit/test_tags_pose.cpp)
  target_link_libraries(test_tags_pose PRIVATE rigsync_tags)

  if(RIGSYNC_FUZZ)
    find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs)
    find_package(Eigen3 3.3 REQUIRED NO_MODULE)
    # one libFuzzer target on the tags service's input code; its sources are compiled into the target so that
    # libFuzzer sees their coverage
    function(rs_tags_fuzz name)
      add_executable(${name} fuzz/${name}.cpp ${ARGN})
      target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR}/estimator/tags ${OpenCV_INCLUDE_DIRS})
      target_link_libraries(${name} PRIVATE rigsync_cxx_service Eigen3::Eigen opencv_core opencv_imgcodecs
                            opencv_imgproc)
      target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
      target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
      set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
      add_dependencies(fuzz_targets ${name})
    endfunction()
    rs_tags_fuzz(fuzz_tags_image ${CMAKE_SOURCE_DIR}/estimator/tags/tags_image.cpp)
    # rigsync-tags' CAMERA subscriber: guarded decoding, then the frame conversion
    rs_tags_fuzz(fuzz_tags_frame_msg ${CMAKE_SOURCE_DIR}/estimator/tags/tags_image.cpp)
    # rigsync-tags' POSE subscriber: the fused pose it takes its attitude prior and regions from
    rs_tags_fuzz(fuzz_tags_pose_msg ${CMAKE_SOURCE_DIR}/estimator/tags/tags_pose_msg.cpp)
  endif()
endif()
