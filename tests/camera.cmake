# tests/camera: the fake GigE Vision camera the camera tests run against, and the camera unit tests.
rs_add_test(test_camera_frames camera/test_camera_frames.c)
target_link_libraries(test_camera_frames PRIVATE camera_frames)
if(ARAVIS_FOUND)
  add_executable(rs_fake_camera camera/rs_fake_camera.c)
  target_link_libraries(rs_fake_camera PRIVATE PkgConfig::ARAVIS)
  set_target_properties(rs_fake_camera PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
endif()
find_package(Threads REQUIRED)
if(TARGET rs_fake_camera)
  # the fake interposes glib socket calls made by libaravis (packet loss and resend): export them
  set_target_properties(rs_fake_camera PROPERTIES ENABLE_EXPORTS ON)
  target_link_libraries(rs_fake_camera PRIVATE ${CMAKE_DL_LIBS} Threads::Threads)
endif()
