# tests/pps.cmake: unit tests of the PPS time base, the NMEA parser, the edge sources and labeller; fuzz target.
rs_add_test(test_rs_timebase unit/test_rs_timebase.c)
target_link_libraries(test_rs_timebase PRIVATE rs_core m)
target_compile_definitions(test_rs_timebase PRIVATE
  RS_TB_VECTOR_PATH="${CMAKE_CURRENT_SOURCE_DIR}/unit/test_rs_timebase_vector.txt")

rs_add_test(test_nmea unit/test_nmea.c)
target_link_libraries(test_nmea PRIVATE pps_core m)
rs_add_test(test_pps_label unit/test_pps_label.c)
target_link_libraries(test_pps_label PRIVATE pps_core m)

if(RIGSYNC_FUZZ)
  add_executable(fuzz_nmea fuzz/fuzz_nmea.c ${PROJECT_SOURCE_DIR}/logger/pps/pps_nmea.c)
  target_include_directories(fuzz_nmea PRIVATE ${PROJECT_SOURCE_DIR}/logger/pps)
  target_compile_options(fuzz_nmea PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(fuzz_nmea PRIVATE -fsanitize=fuzzer,address,undefined)
  set_target_properties(fuzz_nmea PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  add_dependencies(fuzz_targets fuzz_nmea)
endif()
