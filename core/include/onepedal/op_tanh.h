/**
 * @file op_tanh.h
 * @brief The laws' tanh (Eqs 12, 29, 31, 38): the same number on every platform and in every SIMD lane.
 *
 * op_tanh is fdlibm's tanh on fdlibm's expm1 with the fused multiply-adds where glibc's x86-64 FMA build of expm1
 * has them (glibc 2.36, __expm1_fma, the build glibc takes where the CPU has FMA and AVX2): there it returns the C
 * library's tanh bit for bit (tests/c/test_tanh.c compares them over every branch), and the SIMD lanes
 * (op_lanes.h) evaluate the same operations, so a batch and a single run agree bit for bit on every platform.
 * Accuracy is fdlibm's: within 2.5 ulp of the exact tanh (measured worst about 2.1 ulp against long double).
 */
#ifndef ONEPEDAL_OP_TANH_H
#define ONEPEDAL_OP_TANH_H

#include "op_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/**
 * tanh(x), bit for bit fdlibm's with glibc's FMA contractions.
 * @param x argument [-] (any double: +-0, subnormals, +-inf and NaN as the C library's tanh)
 * @return tanh(x) [-]
 * @note Uses C99 fma(), exact everywhere: on glibc x86-64 a build with the FMA instruction is chosen where the CPU
 *       has it (11.5 ns a call on a Zen 3 VM, the C library's tanh 10.9 ns); elsewhere each fma() is the compiler's
 *       instruction where it targets FMA (arm64) or a call into the C library (about 41 ns a tanh on that VM), an
 *       exact emulation on a CPU without FMA (an ECU without FMA hardware pays that per call).
 */
op_real op_tanh(op_real x);

/**
 * The expm1 under op_tanh (its tests compare it with the C library's expm1 on its own).
 * @param u argument: -2 < u <= -2^-54 or 2 <= u < 44 (op_tanh's; any other is outside its range)
 * @return expm1(u)
 */
op_real op_tanh_expm1(op_real u);

#ifdef __cplusplus
}
#endif

#endif
