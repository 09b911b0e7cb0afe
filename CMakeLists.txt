cmake_minimum_required(VERSION 3.18)
project(onepedal VERSION 0.1.0 LANGUAGES C CXX)

option(ONEPEDAL_PYTHON "Build the Python extension (nanobind)" OFF)
option(ONEPEDAL_TESTS "Build the C unit tests" OFF)
option(ONEPEDAL_SANITIZE "Build with address/undefined sanitizers" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

add_subdirectory(core)

# The FMU layer's C files that need no FMI header (core/fmu/, docs/architecture.md): the variable tables,
# the resource file's reader, the parameters, the lifecycle of every kind, one file per kind, and the
# instance lifecycle fmi2.c and fmi3.c share. The FMUs themselves are compiled by FMPy from the list in
# src/onepedal/fmu.py (_FMU_FILES); here the tests build these with their formats checked.
set(OP_FMU_DIR ${CMAKE_CURRENT_SOURCE_DIR}/core/fmu)
set(OP_FMU_SOURCES ${OP_FMU_DIR}/op_fmu_fail.c ${OP_FMU_DIR}/op_fmu_vars.c ${OP_FMU_DIR}/op_fmu_load.c ${OP_FMU_DIR}/op_fmu_params.c
  ${OP_FMU_DIR}/op_fmu_lifecycle.c ${OP_FMU_DIR}/op_fmu_closed_loop.c ${OP_FMU_DIR}/op_fmu_plant.c
  ${OP_FMU_DIR}/op_fmu_controller.c ${OP_FMU_DIR}/op_fmu_instance.c)

if(ONEPEDAL_TESTS)
  enable_testing()
  add_subdirectory(tests/c)
endif()

if(ONEPEDAL_PYTHON)
  find_package(Python 3.9 COMPONENTS Interpreter Development.Module REQUIRED)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
    OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
  find_package(nanobind CONFIG REQUIRED)
  # op_fmu_vars.c: the FMU variable tables the exporter reads (the binding calls nothing else of the FMU)
  nanobind_add_module(_core NB_STATIC src/onepedal/_core.cpp core/fmu/op_fmu_vars.c)
  target_link_libraries(_core PRIVATE onepedal_core)
  if(CMAKE_SYSTEM_NAME STREQUAL "Linux")
    # the core's symbols stay inside the module (nothing dlopens them): its calls between files bind directly,
    # not through the PLT
    target_link_options(_core PRIVATE -Wl,--exclude-libs,ALL)
  endif()
  # the FMU tables (core/fmu/op_fmu.h)
  target_include_directories(_core PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/core/fmu)
  install(TARGETS _core LIBRARY DESTINATION onepedal)
  # the C sources the FMU exporter puts into every FMU (onepedal.fmu, docs/fmu.md)
  install(DIRECTORY core/include/onepedal DESTINATION onepedal/_csrc/include)
  install(DIRECTORY core/src/ DESTINATION onepedal/_csrc/src FILES_MATCHING PATTERN "*.c" PATTERN "*.h")
  install(DIRECTORY core/fmu/ DESTINATION onepedal/_csrc/fmu FILES_MATCHING PATTERN "*.c" PATTERN "*.h")
endif()
