# logger/camera: rigsync-camera, the GigE Vision (Aravis 0.8) camera service: a driver on the core (rs_service).
add_library(camera_frames STATIC ${CMAKE_CURRENT_LIST_DIR}/camera_frames.c)
target_include_directories(camera_frames PUBLIC ${CMAKE_CURRENT_LIST_DIR})
target_link_libraries(camera_frames PUBLIC m)
# the choice of a frame's time: pure, no Aravis (tests/camera/test_camera_time.c)
add_library(camera_time STATIC ${CMAKE_CURRENT_LIST_DIR}/camera_time.c)
target_link_libraries(camera_time PUBLIC camera_frames rs_core m)
if(ARAVIS_FOUND)
  find_package(PNG REQUIRED)
  rs_add_service(camera camera_driver
    ${CMAKE_CURRENT_LIST_DIR}/camera_driver.c ${CMAKE_CURRENT_LIST_DIR}/camera_options.c
    ${CMAKE_CURRENT_LIST_DIR}/camera_device.c ${CMAKE_CURRENT_LIST_DIR}/camera_latch.c
    ${CMAKE_CURRENT_LIST_DIR}/camera_ptp.c ${CMAKE_CURRENT_LIST_DIR}/camera_stream.c
    ${CMAKE_CURRENT_LIST_DIR}/camera_png.c ${CMAKE_CURRENT_LIST_DIR}/camera_health.c)
  target_link_libraries(rigsync-camera PRIVATE camera_time camera_frames PkgConfig::ARAVIS PNG::PNG m)
else()
  message(WARNING "aravis-0.8 not found (libaravis-dev, libusb-1.0-0-dev): rigsync-camera is not built")
endif()
