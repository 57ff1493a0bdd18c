# CMakeLists.txt -- build the generated physics-model MPC (written by smampc codegen
# --controller pmpc): the static library pmpc, the shared library pmpc_shared and the trace
# replay program pmpc_replay.
#
#   cmake -S . -B build && cmake --build build
#
# pmpc.c includes pmpc_core.c and pmpc_config.h: one translation unit. Keep fast-math and
# FMA contraction off: the double build gives Python's commands to the bit only then.
cmake_minimum_required(VERSION 3.13)
project(pmpc C)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  add_compile_options(-Wall -Wextra -pedantic -ffp-contract=off)
endif()

find_library(M_LIBRARY m)

add_library(pmpc STATIC pmpc.c)
target_include_directories(pmpc PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

add_library(pmpc_shared SHARED pmpc.c)
set_target_properties(pmpc_shared PROPERTIES OUTPUT_NAME pmpc)
target_include_directories(pmpc_shared PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

foreach(lib pmpc pmpc_shared)
  if(M_LIBRARY)
    target_link_libraries(${lib} PUBLIC ${M_LIBRARY})
  endif()
endforeach()

add_executable(pmpc_replay pmpc_replay.c)
target_link_libraries(pmpc_replay PRIVATE pmpc)
