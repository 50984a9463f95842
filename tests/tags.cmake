# tests for estimator/tags: the fix maths and frame decoding (C++); the Python tests run under pytest.
if(TARGET rigsync_tags)
  rs_add_test(test_tags_pose unit/test_tags_pose.cpp)
  target_link_libraries(test_tags_pose PRIVATE rigsync_tags)
endif()
