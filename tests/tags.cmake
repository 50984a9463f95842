# tests for estimator/tags: the fix maths and frame decoding (C++), a fuzz target; the Python tests run under pytest.
if(TARGET rigsync_tags)
  rs_add_test(test_tags_pose unit/test_tags_pose.cpp)
  target_link_libraries(test_tags_pose PRIVATE rigsync_tags)

  if(RIGSYNC_FUZZ)
    # tags_image.cpp is compiled into the target so libFuzzer sees its coverage
    find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs)
    add_executable(fuzz_tags_image fuzz/fuzz_tags_image.cpp ${CMAKE_SOURCE_DIR}/estimator/tags/tags_image.cpp)
    target_include_directories(fuzz_tags_image PRIVATE ${CMAKE_SOURCE_DIR}/estimator/tags ${OpenCV_INCLUDE_DIRS})
    target_link_libraries(fuzz_tags_image PRIVATE rigsync_lcmtypes_cpp opencv_core opencv_imgcodecs opencv_imgproc)
    target_compile_options(fuzz_tags_image PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(fuzz_tags_image PRIVATE -fsanitize=fuzzer,address,undefined)
    set_target_properties(fuzz_tags_image PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
    add_dependencies(fuzz_targets fuzz_tags_image)
  endif()
endif()
