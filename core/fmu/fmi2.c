/* FMI 2.0 co-simulation interface of onepedal's FMUs: the FMI 2 signatures and types over the instance
 * lifecycle both versions share (op_fmu_instance.c); the model is op_fmu_lifecycle.c and the files it names.
 * The FMI headers come from the FMI standard's release (as FMPy ships them, docs/fmu.md). */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "op_fmu_instance.h"

typedef struct {
    op_fmu m;
    fmi2CallbackFunctions cb;
    char name[128];
} op_fmi2;

static void log2_(void *env, int32_t status, const char *category, const char *message)
{
    op_fmi2 *c = (op_fmi2 *)env;
    if (c && c->cb.logger && (c->m.logging_on || status >= 2))
        c->cb.logger(c->cb.componentEnvironment, c->name, status >= 3 ? fmi2Error : status == 1 ? fmi2Warning : fmi2OK,
                     category, "%s", message);
}

/* A file URI (file:///a/b, file:/a/b, file://host/a/b) to a path, %XX decoded. */
static void uri_to_path(const char *uri, char *out, size_t n)
{
    const char *p = uri;
    size_t k = 0;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (*p != '/') { /* file://host/path */
            while (*p && *p != '/') ++p;
        }
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    }
    while (*p && k + 1 < n) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            out[k++] = (char)strtol(hex, 0, 16);
            p += 3;
        } else {
            out[k++] = *p++;
        }
    }
    out[k] = '\0';
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories, const fmi2String categories[])
{
    (void)nCategories;
    (void)categories;
    if (!c) return fmi2Error;
    ((op_fmi2 *)c)->m.logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    op_fmi2 *c;
    char dir[OP_FMU_DIR_MAX];
    (void)fmuGUID;
    (void)visible;
    if (fmuType != fmi2CoSimulation) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "onepedal's FMUs are co-simulation FMUs only");
        return 0;
    }
    c = (op_fmi2 *)op_fmu_instance_new(sizeof *c, log2_, loggingOn ? 1 : 0);
    if (!c) return 0;
    if (functions) c->cb = *functions;
    strncpy(c->name, instanceName ? instanceName : "onepedal", sizeof c->name - 1);
    /* FMI 2 gives the resources as a URI; the path it names ends at a '/' or gets one */
    if (fmuResourceLocation) uri_to_path(fmuResourceLocation, dir, sizeof dir);
    return op_fmu_instance_open(&c->m, fmuResourceLocation ? dir : 0, "/", "location") ? c : 0;
}

void fmi2FreeInstance(fmi2Component c) { op_fmu_instance_free(c ? &((op_fmi2 *)c)->m : 0); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!c) return fmi2Error;
    op_fmu_instance_set_start(&((op_fmi2 *)c)->m, startTime);
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    if (!c) return fmi2Error;
    op_fmu_instance_enter_init(&((op_fmi2 *)c)->m);
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    if (!c) return fmi2Error;
    return op_fmu_instance_exit_init(&((op_fmi2 *)c)->m) == OP_OK ? fmi2OK : fmi2Error;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    if (!c) return fmi2Error;
    op_fmu_instance_terminate(&((op_fmi2 *)c)->m);
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    if (!c) return fmi2Error;
    op_fmu_instance_reset(&((op_fmi2 *)c)->m);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    size_t i;
    op_fmi2 *f = (op_fmi2 *)c;
    if (!c || (nvr > 0 && (!vr || !value))) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        if (op_fmu_instance_get(&f->m, vr[i], 0, &value[i]) != OP_OK) return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    size_t i;
    op_fmi2 *f = (op_fmi2 *)c;
    if (!c || (nvr > 0 && (!vr || !value))) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        op_real v;
        if (op_fmu_instance_get(&f->m, vr[i], 1, &v) != OP_OK) return fmi2Error;
        value[i] = (fmi2Integer)v;
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    return c && nvr == 0 ? fmi2OK : fmi2Error; /* no Boolean variables */
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    (void)vr;
    (void)value;
    return c && nvr == 0 ? fmi2OK : fmi2Error; /* no String variables */
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    size_t i;
    op_fmi2 *f = (op_fmi2 *)c;
    if (!c || (nvr > 0 && (!vr || !value))) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        if (op_fmu_instance_set(&f->m, vr[i], 0, value[i], "fmi2SetReal on an Integer parameter") != OP_OK)
            return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    size_t i;
    op_fmi2 *f = (op_fmi2 *)c;
    if (!c || (nvr > 0 && (!vr || !value))) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        if (op_fmu_instance_set(&f->m, vr[i], 1, (op_real)value[i],
                                "fmi2SetInteger on a variable that is not an Integer parameter") != OP_OK)
            return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    return c && nvr == 0 ? fmi2OK : fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    (void)vr;
    (void)value;
    return c && nvr == 0 ? fmi2OK : fmi2Error;
}

/* FMU state, derivatives, model exchange: not supported (canGetAndSetFMUstate = false, CS only). */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)c; (void)s; (void)n; return fmi2Error; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{ (void)c; (void)s; (void)b; (void)n; return fmi2Error; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
{ (void)c; (void)b; (void)n; (void)s; return fmi2Error; }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])
{ (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error; }
fmi2Status fmi2EnterEventMode(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *e) { (void)c; (void)e; return fmi2Error; }
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean n, fmi2Boolean *e, fmi2Boolean *t)
{ (void)c; (void)n; (void)e; (void)t; return fmi2Error; }
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { (void)c; (void)t; return fmi2Error; }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n) { (void)c; (void)x; (void)n; return fmi2Error; }
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real d[], size_t n) { (void)c; (void)d; (void)n; return fmi2Error; }
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real e[], size_t n) { (void)c; (void)e; (void)n; return fmi2Error; }
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) { (void)c; (void)x; (void)n; return fmi2Error; }
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n) { (void)c; (void)x; (void)n; return fmi2Error; }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{ (void)c; (void)vr; (void)nvr; (void)order; (void)value; return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{ (void)c; (void)vr; (void)nvr; (void)order; (void)value; return fmi2Error; }

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    op_fmi2 *f = (op_fmi2 *)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!c) return fmi2Error;
    return op_fmu_step(&f->m, currentCommunicationPoint, communicationStepSize) == OP_OK ? fmi2OK : fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v)
{
    op_fmi2 *f = (op_fmi2 *)c;
    if (!c || !v || s != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = f->m.time_s;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
