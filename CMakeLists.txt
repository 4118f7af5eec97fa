# mtc: mixed traffic control training service. This file only wires things;
# each concern lives in cmake/*.cmake and each module in its own folder.
cmake_minimum_required(VERSION 3.20)
project(mtc VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
# All executables land in <build>/bin (scripts and tests find them there).
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(MTC_BUILD_TESTS "Build the GoogleTest suites" ON)
option(MTC_BUILD_BENCHMARKS "Build the benchmark executables" ON)
option(MTC_BUILD_PYTHON "Build the Python package (pybind11 module, python/)" ON)

include(BuildType)
include(Ccache)
include(Warnings)
include(Sanitizers)
include(Fuzz)
include(Dependencies)

enable_testing()

add_subdirectory(proto)
add_subdirectory(common)
# Modules are added when present so that each can land on its own.
foreach(module cluster report nn learner worker scenarios server client python)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
if(MTC_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(MTC_FUZZ)
  add_subdirectory(fuzz)
endif()
