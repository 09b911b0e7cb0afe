# C unit tests of the onepedal core (enabled by -DONEPEDAL_TESTS=ON at the root).
# Each test is one C99 binary that returns non-zero on any failed check.

set(OP_TEST_WARNINGS "")
if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  set(OP_TEST_WARNINGS -Wall -Wextra -Wpedantic -Wshadow)
endif()

# op_add_c_test(<name> <library>): tests/c/<name>.c linked against <library> only.
function(op_add_c_test name lib)
  add_executable(${name} ${name}.c)
  target_link_libraries(${name} PRIVATE ${lib})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  set_target_properties(${name} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
  target_compile_options(${name} PRIVATE ${OP_TEST_WARNINGS})
  if(NOT WIN32)
    # onepedal_ctrl does not carry libm itself (onepedal_core does)
    target_link_libraries(${name} PRIVATE m)
  endif()
  if(ONEPEDAL_SANITIZE AND CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
    # onepedal_core propagates the sanitizers; onepedal_ctrl does not, so the
    # test binary asks for them itself (harmless duplicate for the core tests).
    target_compile_options(${name} PRIVATE -fsanitize=address,undefined -fno-omit-frame-pointer
                                           -fno-sanitize-recover=all)
    target_link_options(${name} PRIVATE -fsanitize=address,undefined)
  endif()
  add_test(NAME ${name} COMMAND ${name})
  # any sanitizer report fails the test (UBSan would otherwise only print)
  set_tests_properties(${name} PROPERTIES TIMEOUT 300
    ENVIRONMENT "UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1;ASAN_OPTIONS=detect_leaks=1:abort_on_error=0:strict_string_checks=1")
endfunction()

op_add_c_test(test_tire onepedal_core)
op_add_c_test(test_plant onepedal_core)
op_add_c_test(test_integrator onepedal_core)
op_add_c_test(test_signal onepedal_core)
op_add_c_test(test_bound onepedal_core)
op_add_c_test(test_sim onepedal_core)
op_add_c_test(test_lanes onepedal_core)
op_add_c_test(test_tanh onepedal_core)
if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  # it builds core/src/tanh.c once more itself: with the core's flags (no contraction the source does not write)
  target_compile_options(test_tanh PRIVATE -ffp-contract=off -fno-math-errno)
endif()
# the ECU part alone: proves control.c builds and links without the plant
op_add_c_test(test_control onepedal_ctrl)

# The FMU's model and instance lifecycle (OP_FMU_SOURCES, the root CMakeLists.txt) compiled with every
# printf-like call's format checked (op_fmu_fail carries a format attribute): a wrong argument is a
# build error, not a crash on a user's machine.
if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  add_library(op_fmu_format_check OBJECT ${OP_FMU_SOURCES})
  target_include_directories(op_fmu_format_check PRIVATE ${PROJECT_SOURCE_DIR}/core/fmu ${PROJECT_SOURCE_DIR}/core/include)
  set_target_properties(op_fmu_format_check PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
  target_compile_options(op_fmu_format_check PRIVATE -Wall -Wformat=2 -Wno-format-nonliteral -Werror=format)
endif()
