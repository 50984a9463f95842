# estimator/tags/: AprilTag detection and camera fixes (libapriltag + OpenCV), the rigsync-tags service.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
find_package(Threads REQUIRED)
find_library(APRILTAG_LIB apriltag REQUIRED)
find_path(APRILTAG_INCLUDE apriltag/apriltag.h REQUIRED)

add_library(rigsync_tags STATIC tags_detector.cpp tags_camera.cpp tags_pose.cpp tags_image.cpp tags_pipeline.cpp
            tags_regions.cpp tags_pose_msg.cpp tags_refine.cpp)
target_include_directories(rigsync_tags PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${APRILTAG_INCLUDE} ${OpenCV_INCLUDE_DIRS})
target_link_libraries(rigsync_tags PUBLIC rigsync_rig rigsync_lcmtypes_cpp ${APRILTAG_LIB} ${OpenCV_LIBS}
                      Threads::Threads)

add_executable(rigsync-tags tags_main.cpp)
target_link_libraries(rigsync-tags PRIVATE rigsync_tags rigsync_cxx_service lcm)
install(TARGETS rigsync-tags RUNTIME DESTINATION bin)
