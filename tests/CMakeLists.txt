# tests/: C unit tests (ctest), fuzz targets; the Python tests run under pytest.
function(rs_add_test name)
  add_executable(${name} ${ARGN})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/unit)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  add_test(NAME ${name} COMMAND ${name})
endfunction()

rs_add_test(test_rs_clock unit/test_rs_clock.c)
target_link_libraries(test_rs_clock PRIVATE rs_core m)
rs_add_test(test_rs_app unit/test_rs_app.c)
target_link_libraries(test_rs_app PRIVATE rs_core)
rs_add_test(test_dmu11_parser unit/test_dmu11_parser.c)
target_link_libraries(test_dmu11_parser PRIVATE dmu11_parser m)

# the test-only LD_PRELOAD shim that lets libserialport open pseudo-terminals
add_library(rs_pty_shim SHARED shim/rs_pty_shim.c)
target_link_libraries(rs_pty_shim PRIVATE dl)
set_target_properties(rs_pty_shim PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)

if(RIGSYNC_FUZZ)
  add_custom_target(fuzz_targets)
  add_executable(fuzz_dmu11_parser fuzz/fuzz_dmu11_parser.c)
  target_link_libraries(fuzz_dmu11_parser PRIVATE dmu11_parser)
  target_link_options(fuzz_dmu11_parser PRIVATE -fsanitize=fuzzer)
  set_target_properties(fuzz_dmu11_parser PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  add_dependencies(fuzz_targets fuzz_dmu11_parser)
endif()

file(GLOB extra_cmake CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cmake)
foreach(f ${extra_cmake})
  include(${f})
endforeach()
