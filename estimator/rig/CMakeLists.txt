# rigsync_rig: the rig file parser (yaml-cpp), used by the estimator and the tags service.
find_package(yaml-cpp REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
add_library(rigsync_rig STATIC rig.cpp yaml_read.cpp)
target_include_directories(rigsync_rig PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(rigsync_rig PUBLIC yaml-cpp Eigen3::Eigen)
