# tests/pps.cmake: unit tests of the PPS time base, the NMEA parser, the edge sources and labeller; fuzz target.
rs_add_test(test_rs_timebase unit/test_rs_timebase.c)
target_link_libraries(test_rs_timebase PRIVATE rs_core m)
target_compile_definitions(test_rs_timebase PRIVATE
  RS_TB_VECTOR_PATH="${CMAKE_CURRENT_SOURCE_DIR}/unit/test_rs_timebase_vector.txt")
