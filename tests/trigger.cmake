# tests/trigger.cmake: the fuzz target of the sync board's frame parser and command input (firmware/core).
if(RIGSYNC_FUZZ)
  add_executable(fuzz_trigger_parser fuzz/fuzz_trigger_parser.c)
  target_link_libraries(fuzz_trigger_parser PRIVATE sb_core)
  target_compile_options(fuzz_trigger_parser PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(fuzz_trigger_parser PRIVATE -fsanitize=fuzzer,address,undefined)
  set_target_properties(fuzz_trigger_parser PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  add_dependencies(fuzz_targets fuzz_trigger_parser)
endif()
