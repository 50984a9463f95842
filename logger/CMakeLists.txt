# logger/: the shared C core and one service per sensor driver.
add_library(rs_core STATIC
  core/rs_clock.c core/rs_unwrap.c core/rs_time.c core/rs_log.c core/rs_serial.c core/rs_input.c
  core/rs_timebase.c core/rs_service.c core/rs_service_cli.c core/rs_service_health.c
  core/rs_service_loop.c core/rs_app.c core/rs_lcm_guard.c)
target_include_directories(rs_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/core)
target_link_libraries(rs_core PUBLIC rigsync_lcmtypes lcm PkgConfig::SERIALPORT m)
target_compile_definitions(rs_core PRIVATE RIGSYNC_VERSION="${PROJECT_VERSION}")
if(SYSTEMD_FOUND)
  target_link_libraries(rs_core PUBLIC PkgConfig::SYSTEMD)
  target_compile_definitions(rs_core PRIVATE RS_HAVE_SYSTEMD=1)
endif()

# the time core as a shared library the Python tools load with ctypes
add_library(rs_time SHARED core/rs_clock.c core/rs_unwrap.c core/rs_timebase.c)
target_include_directories(rs_time PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/core)
target_link_libraries(rs_time PRIVATE m)
install(TARGETS rs_time LIBRARY DESTINATION lib)

# rs_add_service(NAME DRIVER_SYMBOL sources...): one line per sensor
function(rs_add_service name driver)
  add_executable(rigsync-${name} core/rs_main.c ${ARGN})
  target_compile_definitions(rigsync-${name} PRIVATE RS_DRIVER=${driver})
  target_link_libraries(rigsync-${name} PRIVATE rs_core)
  install(TARGETS rigsync-${name} RUNTIME DESTINATION bin)
endfunction()

add_library(dmu11_parser STATIC dmu11/dmu11_parser.c)
target_include_directories(dmu11_parser PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/dmu11)
rs_add_service(dmu11 dmu11_driver dmu11/dmu11_driver.c)
target_link_libraries(rigsync-dmu11 PRIVATE dmu11_parser)

file(GLOB extra_cmake CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*/service.cmake)
foreach(f ${extra_cmake})
  include(${f})
endforeach()
