cmake_minimum_required(VERSION 3.18)
project(acdc_edge_native LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

option(ACDC_SANITIZE "Build the extension with AddressSanitizer and UBSan" OFF)

find_package(Python REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG REQUIRED)

file(GLOB ACDC_NATIVE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/native/src/*.cpp)
pybind11_add_module(_native MODULE ${ACDC_NATIVE_SOURCES} native/bindings.cpp)
target_include_directories(_native PRIVATE native/include)
if(ACDC_SANITIZE)
  target_compile_options(_native PRIVATE -fsanitize=address,undefined -fno-omit-frame-pointer -O1 -g)
  target_link_options(_native PRIVATE -fsanitize=address,undefined)
else()
  target_compile_options(_native PRIVATE -O3 -Wall -Wextra)
endif()
install(TARGETS _native LIBRARY DESTINATION acdc_edge)
