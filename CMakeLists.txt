cmake_minimum_required(VERSION 3.18...3.30)
project(bccmesh_core LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)
find_package(Threads REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)

# The meshing core: a plain static library that knows nothing of Python, in folders by paper step
# (docs/architecture.md); its files include each other by folder ("conform/clipper.hpp").
set(CORE_DIR ${CMAKE_CURRENT_SOURCE_DIR}/mesher/src/core)
file(GLOB_RECURSE CORE_SOURCES CONFIGURE_DEPENDS ${CORE_DIR}/*.cpp)
# The core options are declared once, in mesher/option_table.py; this writes their C++ side
# (docs/architecture.md, "One declaration per option"). Standard library only: it runs in pip's
# isolated build environment.
set(OPTION_TABLE ${CMAKE_CURRENT_SOURCE_DIR}/mesher/option_table.py)
set(GENERATED_DIR ${CMAKE_CURRENT_BINARY_DIR}/generated)
file(MAKE_DIRECTORY ${GENERATED_DIR})
add_custom_command(
  OUTPUT ${GENERATED_DIR}/options_table.hpp
  COMMAND "${Python_EXECUTABLE}" ${OPTION_TABLE} ${GENERATED_DIR}/options_table.hpp
  DEPENDS ${OPTION_TABLE}
  COMMENT "options_table.hpp from mesher/option_table.py")
add_custom_target(option_table DEPENDS ${GENERATED_DIR}/options_table.hpp)
add_library(bcccore STATIC ${CORE_SOURCES})
add_dependencies(bcccore option_table)
target_include_directories(bcccore PUBLIC ${CORE_DIR} ${GENERATED_DIR})
target_link_libraries(bcccore PUBLIC Threads::Threads)
target_compile_options(bcccore PRIVATE -O3 -Wall -Wextra -Wno-unused-parameter)
# The statistics and smoothing kernels are written for the vectoriser: square roots without
# errno, selects and guarded divisions without trap semantics. The values are the same (no FMA
# is enabled, so nothing is contracted, and no rounding changes).
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  file(GLOB VECTOR_SOURCES CONFIGURE_DEPENDS ${CORE_DIR}/metrics/*.cpp ${CORE_DIR}/smooth/*.cpp
    ${CORE_DIR}/base/quality.cpp)
  set_source_files_properties(${VECTOR_SOURCES} PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-fno-trapping-math")
endif()

# The binding: one thin module, private to the mesher package.
set(BIND_DIR ${CMAKE_CURRENT_SOURCE_DIR}/mesher/src/bind)
file(GLOB BIND_SOURCES CONFIGURE_DEPENDS ${BIND_DIR}/*.cpp)
nanobind_add_module(_core NB_STATIC ${BIND_SOURCES})
target_include_directories(_core PRIVATE ${BIND_DIR})
target_link_libraries(_core PRIVATE bcccore)
add_dependencies(_core option_table)
# The test entries (single steps of the core, analytic indicators) in a module of their own, so that
# the production module holds none of them; only the tests import it.
file(GLOB TESTING_SOURCES CONFIGURE_DEPENDS ${BIND_DIR}/testing/*.cpp)
nanobind_add_module(_core_testing NB_STATIC ${TESTING_SOURCES})
target_include_directories(_core_testing PRIVATE ${BIND_DIR})
target_link_libraries(_core_testing PRIVATE bcccore)
add_dependencies(_core_testing option_table)
install(TARGETS _core _core_testing LIBRARY DESTINATION mesher)
