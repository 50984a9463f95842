# logger/pps: rigsync-pps (PPS edges + NMEA labels -> pps_t on PPS) and its testable pieces.
add_library(pps_core STATIC pps/pps_nmea.c pps/pps_label.c)
target_include_directories(pps_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/pps)
target_link_libraries(pps_core PUBLIC m)
