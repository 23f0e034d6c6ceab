cmake_minimum_required(VERSION 3.22)
project(superpose VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# OFF; ON or address: AddressSanitizer and UndefinedBehaviorSanitizer; thread: ThreadSanitizer.
set(SUPERPOSE_SANITIZE OFF CACHE STRING "Sanitizers: OFF, ON/address (ASan+UBSan) or thread (TSan)")
set_property(CACHE SUPERPOSE_SANITIZE PROPERTY STRINGS OFF ON address thread)
option(SUPERPOSE_BUILD_TESTS "Build the test suite" ON)
option(SUPERPOSE_FUZZ "Build libFuzzer targets (needs clang)" OFF)

# Warnings live on an interface target that every project target links privately.
add_library(superpose_warnings INTERFACE)
target_compile_options(superpose_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor
                       -Wold-style-cast -Wcast-align -Woverloaded-virtual)
add_library(superpose::warnings ALIAS superpose_warnings)

add_library(superpose_options INTERFACE)
if(SUPERPOSE_SANITIZE STREQUAL "thread")
  target_compile_options(superpose_options INTERFACE -fsanitize=thread -fno-omit-frame-pointer)
  target_link_options(superpose_options INTERFACE -fsanitize=thread)
elseif(SUPERPOSE_SANITIZE STREQUAL "address" OR SUPERPOSE_SANITIZE)
  target_compile_options(superpose_options INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer
                         -fno-sanitize-recover=undefined)
  target_link_options(superpose_options INTERFACE -fsanitize=address,undefined)
endif()
add_library(superpose::options ALIAS superpose_options)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Ceres 2.1 REQUIRED)
find_package(flann REQUIRED CONFIG)
find_package(OpenMesh REQUIRED)
# OpenCV: Debian's split -dev packages (core, imgproc, imgcodecs, video) ship no CMake config; the
# full libopencv-dev pulls in ~130 packages. Use the config when present, else find the libraries.
find_package(OpenCV 4 QUIET COMPONENTS core imgproc imgcodecs video)
if(NOT OpenCV_FOUND)
  find_path(SUPERPOSE_OPENCV_INCLUDE opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
  add_library(superpose_opencv INTERFACE)
  target_include_directories(superpose_opencv SYSTEM INTERFACE ${SUPERPOSE_OPENCV_INCLUDE})
  foreach(m video imgcodecs imgproc core)
    find_library(SUPERPOSE_OPENCV_${m} opencv_${m} REQUIRED)
    target_link_libraries(superpose_opencv INTERFACE ${SUPERPOSE_OPENCV_${m}})
  endforeach()
  set(OpenCV_LIBS superpose_opencv)
endif()
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)

add_subdirectory(mesh)
add_subdirectory(io)
add_subdirectory(solver)
add_subdirectory(apps)

if(SUPERPOSE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SUPERPOSE_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
