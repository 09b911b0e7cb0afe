/* How the FMU model says what went wrong (op_fmu_internal.h): the message every file of the model writes
 * on a refusal, to the instance and to the importer's log. Below the files that refuse, so that none of them
 * needs another's functions for it. */
#include "op_fmu_internal.h"

#include <stdarg.h>
#include <stdio.h>

int32_t op_fmu_fail(op_fmu *m, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(m->msg, sizeof m->msg, fmt, ap);
    va_end(ap);
    if (m->log) m->log(m->log_env, 3, "logStatusError", m->msg);
    return OP_ERR_BAD_INPUT;
}

const char *op_fmu_status_text(int32_t st)
{
    return st == OP_ERR_NONFINITE ? "a state became NaN or inf"
           : st == OP_ERR_DIVERGED ? "the speed or a wheel speed left its sane range (sim.v_max)"
           : st == OP_ERR_WHEEL_LIFT ? "an axle load became negative (a wheel lifted: outside the model)"
           : st == OP_ERR_OFF_PATH ? "the curve asked an axle for more lateral force than its friction (the car left the path: outside the model)"
                                   : "the run failed";
}
