# Generates the rigsync LCM types for C, C++, Python and Java at build time (never committed).
file(GLOB RIGSYNC_LCM_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.lcm)
set(GEN ${CMAKE_BINARY_DIR}/lcmtypes)
set(gen_c "")
set(gen_h "")
set(gen_hpp "")
set(gen_py "")
set(gen_java "")
foreach(f ${RIGSYNC_LCM_FILES})
  get_filename_component(n ${f} NAME_WE)
  list(APPEND gen_c ${GEN}/c/rigsync_${n}.c)
  list(APPEND gen_h ${GEN}/c/rigsync_${n}.h)
  list(APPEND gen_hpp ${GEN}/cpp/rigsync/${n}.hpp)
  list(APPEND gen_py ${GEN}/python/rigsync/${n}.py)
  list(APPEND gen_java ${GEN}/java/rigsync/${n}.java)
endforeach()

# lcm-gen runs when CMake configures, and again whenever a .lcm file changes (CMAKE_CONFIGURE_DEPENDS):
# one generation step for every language, so parallel targets never race on the same files.
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${RIGSYNC_LCM_FILES})
get_target_property(LCM_GEN lcm-gen IMPORTED_LOCATION_RELEASE)
file(REMOVE_RECURSE ${GEN}/c ${GEN}/cpp ${GEN}/python ${GEN}/java)
file(MAKE_DIRECTORY ${GEN}/c ${GEN}/cpp ${GEN}/python ${GEN}/java)
execute_process(
  COMMAND ${LCM_GEN} -c --c-cpath ${GEN}/c --c-hpath ${GEN}/c
          -x --cpp-hpath ${GEN}/cpp -p --ppath ${GEN}/python -j --jpath ${GEN}/java
          ${RIGSYNC_LCM_FILES}
  RESULT_VARIABLE lcm_gen_rc OUTPUT_VARIABLE lcm_gen_out ERROR_VARIABLE lcm_gen_out)
if(NOT lcm_gen_rc EQUAL 0)
  message(FATAL_ERROR "lcm-gen failed on lcmtypes/*.lcm:\n${lcm_gen_out}")
endif()
message(STATUS "lcm-gen: rigsync types for C, C++, Python, Java in ${GEN}")

add_library(rigsync_lcmtypes STATIC ${gen_c})
target_include_directories(rigsync_lcmtypes PUBLIC ${GEN}/c)
target_compile_options(rigsync_lcmtypes PRIVATE -Wno-unused-parameter -Wno-unused-function)
target_link_libraries(rigsync_lcmtypes PUBLIC lcm)

add_library(rigsync_lcmtypes_cpp INTERFACE)
target_include_directories(rigsync_lcmtypes_cpp INTERFACE ${GEN}/cpp)
target_link_libraries(rigsync_lcmtypes_cpp INTERFACE lcm)

# the jar lcm-spy scans for types
find_package(Java COMPONENTS Development)
get_target_property(LCM_JAR lcm-java IMPORTED_LOCATION)
if(Java_JAVAC_EXECUTABLE AND LCM_JAR)
  set(JAR ${CMAKE_BINARY_DIR}/share/java/rigsync_lcmtypes.jar)
  add_custom_command(
    OUTPUT ${JAR}
    COMMAND ${CMAKE_COMMAND} -E rm -rf ${GEN}/classes
    COMMAND ${CMAKE_COMMAND} -E make_directory ${GEN}/classes ${CMAKE_BINARY_DIR}/share/java
    COMMAND ${Java_JAVAC_EXECUTABLE} -nowarn -source 8 -target 8 -cp ${LCM_JAR} -d ${GEN}/classes ${gen_java}
    COMMAND ${Java_JAR_EXECUTABLE} cf ${JAR} -C ${GEN}/classes .
    DEPENDS ${gen_java}
    COMMENT "javac: rigsync_lcmtypes.jar for lcm-spy")
  add_custom_target(rigsync_lcmtypes_jar ALL DEPENDS ${JAR})
  install(FILES ${JAR} DESTINATION share/java)
else()
  message(WARNING "no javac or lcm.jar: the lcm-spy jar is not built")
endif()
install(DIRECTORY ${GEN}/python/rigsync DESTINATION share/rigsync/python)
