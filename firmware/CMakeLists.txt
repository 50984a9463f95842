# firmware/: the sync board's portable core, its host tests on a simulated crystal, and the pty board simulator.
# (The STM32F4 image is cross-compiled by firmware/port/stm32f4/Makefile: `make firmware` at the top.)
add_library(sb_core STATIC core/sb_crc.c core/sb_proto.c core/sb_clock.c core/sb_board.c)
target_include_directories(sb_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/core)
target_compile_options(sb_core PRIVATE -Wall -Wextra)
set_target_properties(sb_core PROPERTIES POSITION_INDEPENDENT_CODE ON)

add_library(sb_sim STATIC sim/sb_crystal.c sim/sb_sim.c)
target_include_directories(sb_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/sim)
target_link_libraries(sb_sim PUBLIC sb_core m)
target_compile_options(sb_sim PRIVATE -Wall -Wextra)

foreach(t test_sb_proto test_sb_board)
  add_executable(${t} tests/${t}.c)
  target_include_directories(${t} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/tests)
  target_link_libraries(${t} PRIVATE sb_core sb_sim)
  set_target_properties(${t} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  add_test(NAME ${t} COMMAND ${t})
endforeach()

# prints a board's byte stream as text (the QEMU test reads the emulated board's UART with it)
add_executable(sb_dump sim/sb_dump.c)
target_link_libraries(sb_dump PRIVATE sb_core)
set_target_properties(sb_dump PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

# the board simulator behind a pty (tools/rigsync/sim/trigger.py runs it)
add_executable(sb_sim_pty sim/sb_sim_pty.c)
target_link_libraries(sb_sim_pty PRIVATE sb_sim)
set_target_properties(sb_sim_pty PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
