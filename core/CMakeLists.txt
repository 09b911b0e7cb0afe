# The deployable C99 core: no heap, no globals, no I/O.

# Flags shared by every C99 target of the core.
function(op_c99_target tgt)
  target_include_directories(${tgt} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
  set_target_properties(${tgt} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
  target_compile_definitions(${tgt} PRIVATE _USE_MATH_DEFINES _XOPEN_SOURCE=600)
  if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
    # -fno-math-errno: the core never reads errno (it checks isfinite), so sqrt can be inlined
    target_compile_options(${tgt} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
      -Wno-sign-conversion -fno-math-errno -ffp-contract=off $<$<CONFIG:Release>:-O3>)
    # -ffp-contract=off: no fused multiply-add where the source has a product and a sum, so the SIMD lanes
    # (op_lanes.h) and the scalar path round alike on every CPU
    # -fno-semantic-interposition: the core is position-independent (linked into the Python module); without it
    # every call between the core's own exported functions goes through the PLT and none is inlined
    include(CheckCCompilerFlag)
    check_c_compiler_flag(-fno-semantic-interposition OP_HAVE_NO_SEM_INTERPOSITION)
    if(OP_HAVE_NO_SEM_INTERPOSITION)
      target_compile_options(${tgt} PRIVATE -fno-semantic-interposition)
    endif()
  endif()
  if(NOT WIN32)
    target_link_libraries(${tgt} PUBLIC m)
  endif()
  if(ONEPEDAL_SANITIZE)
    target_compile_options(${tgt} PUBLIC -fsanitize=address,undefined -fno-omit-frame-pointer)
    target_link_options(${tgt} PUBLIC -fsanitize=address,undefined)
  endif()
endfunction()

# The loop's stages (registry, ECU part): every C file of src/ but the plant's and the runner's, so that a new
# stage's file is built without a list to edit (the registry, op_loop.h, is the one list of stages).
set(OP_PLANT_SOURCES src/tire.c src/plant.c src/sim.c src/bound.c src/lanes.c src/lanes_loop.c)
file(GLOB OP_STAGE_SOURCES CONFIGURE_DEPENDS RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} src/*.c)
list(REMOVE_ITEM OP_STAGE_SOURCES ${OP_PLANT_SOURCES})
list(SORT OP_STAGE_SOURCES)

add_library(onepedal_core STATIC ${OP_PLANT_SOURCES} ${OP_STAGE_SOURCES})
op_c99_target(onepedal_core)

# The loop's stages alone, as they would be built for an ECU (no plant, no runner).
add_library(onepedal_ctrl STATIC ${OP_STAGE_SOURCES})
op_c99_target(onepedal_ctrl)
