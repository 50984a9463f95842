# CMake build of rigsync's C and C++ parts (the Makefile is the front door and passes lcm_DIR).
cmake_minimum_required(VERSION 3.20)
project(rigsync VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter)

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
# installed binaries find liblcm (copied beside them) through $ORIGIN
set(CMAKE_INSTALL_RPATH "$ORIGIN/../lib")

find_package(lcm 1.5 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(SERIALPORT REQUIRED IMPORTED_TARGET libserialport)
pkg_check_modules(SYSTEMD IMPORTED_TARGET libsystemd)
pkg_check_modules(GPIOD IMPORTED_TARGET libgpiod)
pkg_check_modules(ARAVIS IMPORTED_TARGET aravis-0.8)

option(RIGSYNC_FUZZ "build libFuzzer targets (needs clang)" OFF)
if(RIGSYNC_FUZZ)
  # everything is instrumented, so the fuzzers see coverage inside the parsers they drive
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

enable_testing()
add_subdirectory(lcmtypes)
add_subdirectory(logger)
if(EXISTS ${CMAKE_SOURCE_DIR}/estimator/CMakeLists.txt)
  add_subdirectory(estimator)
endif()
if(EXISTS ${CMAKE_SOURCE_DIR}/firmware/CMakeLists.txt)
  add_subdirectory(firmware)
endif()
add_subdirectory(tests)

# liblcm from the venv's wheel travels with the installed binaries
get_target_property(_lcm_so lcm IMPORTED_LOCATION_RELEASE)
install(FILES ${_lcm_so} DESTINATION lib RENAME liblcm.so.1)
