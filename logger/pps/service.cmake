# logger/pps: rigsync-pps (PPS edges + NMEA labels -> pps_t on PPS) and its testable pieces.
add_library(pps_core STATIC pps/pps_nmea.c pps/pps_label.c pps/pps_chrony.c pps/pps_leap.c)
target_include_directories(pps_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/pps)
target_link_libraries(pps_core PUBLIC m)

include(CheckIncludeFile)
check_include_file(sys/timepps.h PPS_HAVE_TIMEPPS)
find_package(Threads REQUIRED)
if(GPIOD_FOUND AND PPS_HAVE_TIMEPPS)
  # the edge sources (gpiod, PPS API, fifo) behind one interface
  add_library(pps_edge STATIC pps/pps_edge.c pps/pps_edge_fifo.c pps/pps_edge_gpiod.c pps/pps_edge_ppsapi.c)
  target_include_directories(pps_edge PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/pps ${CMAKE_CURRENT_SOURCE_DIR}/core)
  target_link_libraries(pps_edge PUBLIC PkgConfig::GPIOD Threads::Threads rs_core)

  rs_add_service(pps pps_driver pps/pps_driver.c)
  target_link_libraries(rigsync-pps PRIVATE pps_edge pps_core)
else()
  message(WARNING "rigsync-pps not built: needs libgpiod (libgpiod-dev) and sys/timepps.h (pps-tools)")
endif()
