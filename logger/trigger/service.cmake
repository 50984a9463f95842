# logger/trigger: rigsync-trigger, the sync board's host side (its telegram code is firmware/core's: one implementation).
rs_add_service(trigger trigger_driver ${CMAKE_CURRENT_LIST_DIR}/trigger_driver.c)
target_link_libraries(rigsync-trigger PRIVATE sb_core)
