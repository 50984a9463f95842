# tests/rovins: unit tests of the Rovins parsers (the real captures in tests/data) and their fuzz targets.
set(ROVINS_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/data)

rs_add_test(test_rovins_stdbin unit/test_rovins_stdbin.c)
target_link_libraries(test_rovins_stdbin PRIVATE rovins_parser m)
target_compile_definitions(test_rovins_stdbin PRIVATE ROVINS_DATA_DIR="${ROVINS_DATA_DIR}")

rs_add_test(test_rovins_ascii unit/test_rovins_ascii.c)
target_link_libraries(test_rovins_ascii PRIVATE rovins_parser m)
target_compile_definitions(test_rovins_ascii PRIVATE ROVINS_DATA_DIR="${ROVINS_DATA_DIR}")

rs_add_test(test_rovins_time unit/test_rovins_time.c)
target_link_libraries(test_rovins_time PRIVATE rovins_parser rovins_enu m)
set_target_properties(test_rovins_time PROPERTIES LINKER_LANGUAGE CXX)

if(RIGSYNC_FUZZ)
  foreach(t fuzz_rovins_stdbin fuzz_rovins_ascii)
    add_executable(${t} fuzz/${t}.c)
    target_link_libraries(${t} PRIVATE rovins_parser)
    target_compile_options(${t} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(${t} PRIVATE -fsanitize=fuzzer,address,undefined)
    set_target_properties(${t} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
    add_dependencies(fuzz_targets ${t})
  endforeach()
endif()
