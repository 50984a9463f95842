# logger/rovins: rigsync-rovins (iXblue Std Bin + PHINS ASCII), its parsers as a library, and the capture dumper.
find_library(ROVINS_GEOGRAPHICLIB GeographicLib REQUIRED)

add_library(rovins_parser STATIC
  ${CMAKE_CURRENT_LIST_DIR}/rovins_stdbin.c
  ${CMAKE_CURRENT_LIST_DIR}/rovins_stdbin_blocks.c
  ${CMAKE_CURRENT_LIST_DIR}/rovins_stdbin_stream.c
  ${CMAKE_CURRENT_LIST_DIR}/rovins_ascii.c
  ${CMAKE_CURRENT_LIST_DIR}/rovins_nav.c
  ${CMAKE_CURRENT_LIST_DIR}/rovins_time.c)
target_include_directories(rovins_parser PUBLIC ${CMAKE_CURRENT_LIST_DIR})
target_link_libraries(rovins_parser PUBLIC m)

add_library(rovins_enu STATIC ${CMAKE_CURRENT_LIST_DIR}/rovins_enu.cpp)
target_include_directories(rovins_enu PUBLIC ${CMAKE_CURRENT_LIST_DIR})
target_link_libraries(rovins_enu PUBLIC ${ROVINS_GEOGRAPHICLIB})

rs_add_service(rovins rovins_driver ${CMAKE_CURRENT_LIST_DIR}/rovins_driver.c)
target_link_libraries(rigsync-rovins PRIVATE rovins_parser rovins_enu)
set_target_properties(rigsync-rovins PROPERTIES LINKER_LANGUAGE CXX)

# decodes a capture to text with the service's own parsers (the golden tests diff its output)
add_executable(rovins_dump ${CMAKE_CURRENT_LIST_DIR}/rovins_dump.c)
target_link_libraries(rovins_dump PRIVATE rovins_parser)
set_target_properties(rovins_dump PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
