/* FMI 3.0 co-simulation interface of onepedal's FMUs: the FMI 3 signatures and types over the instance
 * lifecycle both versions share (op_fmu_instance.c); the model is op_fmu_lifecycle.c and the files it names.
 * The FMI headers come from the FMI standard's release (as FMPy ships them, docs/fmu.md). */
#include <math.h>

#include "fmi3Functions.h"
#include "op_fmu_instance.h"

typedef struct {
    op_fmu m;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
    fmi3Float64 stop_s;
} op_fmi3;

static void log3_(void *e, int32_t status, const char *category, const char *message)
{
    op_fmi3 *c = (op_fmi3 *)e;
    if (c && c->logger && (c->m.logging_on || status >= 2))
        c->logger(c->env, status >= 3 ? fmi3Error : status == 1 ? fmi3Warning : fmi3OK, category, message);
}

#define OP_INST(i) ((op_fmi3 *)(i))
#define OP_UNUSED(x) (void)(x)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    OP_UNUSED(nCategories);
    OP_UNUSED(categories);
    if (!instance) return fmi3Error;
    OP_INST(instance)->m.logging_on = loggingOn ? 1 : 0;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    OP_UNUSED(instanceName); OP_UNUSED(instantiationToken); OP_UNUSED(resourcePath); OP_UNUSED(visible);
    OP_UNUSED(loggingOn);
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "onepedal's FMUs are co-simulation FMUs only");
    return 0;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    op_fmi3 *c;
    OP_UNUSED(instanceName); OP_UNUSED(instantiationToken); OP_UNUSED(visible); OP_UNUSED(eventModeUsed);
    OP_UNUSED(earlyReturnAllowed); OP_UNUSED(requiredIntermediateVariables);
    OP_UNUSED(nRequiredIntermediateVariables); OP_UNUSED(intermediateUpdate);
    c = (op_fmi3 *)op_fmu_instance_new(sizeof *c, log3_, loggingOn ? 1 : 0);
    if (!c) return 0;
    c->env = instanceEnvironment;
    c->logger = logMessage;
    /* FMI 3 gives the resources as a path, which may end at either separator */
    return op_fmu_instance_open(&c->m, resourcePath, "/\\", "path") ? c : 0;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    OP_UNUSED(instanceName); OP_UNUSED(instantiationToken); OP_UNUSED(resourcePath); OP_UNUSED(visible);
    OP_UNUSED(loggingOn); OP_UNUSED(clockUpdate); OP_UNUSED(lockPreemption); OP_UNUSED(unlockPreemption);
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "onepedal's FMUs are co-simulation FMUs only");
    return 0;
}

void fmi3FreeInstance(fmi3Instance instance) { op_fmu_instance_free(instance ? &OP_INST(instance)->m : 0); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    OP_UNUSED(toleranceDefined); OP_UNUSED(tolerance);
    if (!instance) return fmi3Error;
    op_fmu_instance_set_start(&OP_INST(instance)->m, startTime);
    OP_INST(instance)->stop_s = stopTimeDefined ? stopTime : INFINITY;
    op_fmu_instance_enter_init(&OP_INST(instance)->m);
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    if (!instance) return fmi3Error;
    return op_fmu_instance_exit_init(&OP_INST(instance)->m) == OP_OK ? fmi3OK : fmi3Error;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { OP_UNUSED(instance); return fmi3Error; }

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    if (!instance) return fmi3Error;
    op_fmu_instance_terminate(&OP_INST(instance)->m);
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    if (!instance) return fmi3Error;
    op_fmu_instance_reset(&OP_INST(instance)->m);
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues)
{
    size_t i;
    op_fmi3 *f = OP_INST(instance);
    if (!instance || nValues < nValueReferences || (nValueReferences > 0 && (!valueReferences || !values)))
        return fmi3Error;
    for (i = 0; i < nValueReferences; ++i) {
        if (op_fmu_instance_get(&f->m, valueReferences[i], 0, &values[i]) != OP_OK) return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int32 values[], size_t nValues)
{
    size_t i;
    op_fmi3 *f = OP_INST(instance);
    if (!instance || nValues < nValueReferences || (nValueReferences > 0 && (!valueReferences || !values)))
        return fmi3Error;
    for (i = 0; i < nValueReferences; ++i) {
        op_real v;
        if (op_fmu_instance_get(&f->m, valueReferences[i], 1, &v) != OP_OK) return fmi3Error;
        values[i] = (fmi3Int32)v;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues)
{
    size_t i;
    op_fmi3 *f = OP_INST(instance);
    if (!instance || nValues < nValueReferences || (nValueReferences > 0 && (!valueReferences || !values)))
        return fmi3Error;
    for (i = 0; i < nValueReferences; ++i) {
        if (op_fmu_instance_set(&f->m, valueReferences[i], 0, values[i], "fmi3SetFloat64 on an Int32 parameter") != OP_OK)
            return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int32 values[], size_t nValues)
{
    size_t i;
    op_fmi3 *f = OP_INST(instance);
    if (!instance || nValues < nValueReferences || (nValueReferences > 0 && (!valueReferences || !values)))
        return fmi3Error;
    for (i = 0; i < nValueReferences; ++i) {
        if (op_fmu_instance_set(&f->m, valueReferences[i], 1, (op_real)values[i],
                                "fmi3SetInt32 on a variable that is not an Int32 parameter") != OP_OK)
            return fmi3Error;
    }
    return fmi3OK;
}

/* Types the FMUs have no variables of: only an empty request succeeds. */
#define OP_NO_GET(fn, T)                                                                                  \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                  T values[], size_t nValues)                                                             \
    {                                                                                                     \
        OP_UNUSED(valueReferences); OP_UNUSED(values); OP_UNUSED(nValues);                                \
        return instance && nValueReferences == 0 ? fmi3OK : fmi3Error;                                    \
    }
#define OP_NO_SET(fn, T)                                                                                  \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                  const T values[], size_t nValues)                                                       \
    {                                                                                                     \
        OP_UNUSED(valueReferences); OP_UNUSED(values); OP_UNUSED(nValues);                                \
        return instance && nValueReferences == 0 ? fmi3OK : fmi3Error;                                    \
    }
OP_NO_GET(fmi3GetFloat32, fmi3Float32)
OP_NO_GET(fmi3GetInt8, fmi3Int8)
OP_NO_GET(fmi3GetUInt8, fmi3UInt8)
OP_NO_GET(fmi3GetInt16, fmi3Int16)
OP_NO_GET(fmi3GetUInt16, fmi3UInt16)
OP_NO_GET(fmi3GetUInt32, fmi3UInt32)
OP_NO_GET(fmi3GetInt64, fmi3Int64)
OP_NO_GET(fmi3GetUInt64, fmi3UInt64)
OP_NO_GET(fmi3GetBoolean, fmi3Boolean)
OP_NO_GET(fmi3GetString, fmi3String)
OP_NO_SET(fmi3SetFloat32, fmi3Float32)
OP_NO_SET(fmi3SetInt8, fmi3Int8)
OP_NO_SET(fmi3SetUInt8, fmi3UInt8)
OP_NO_SET(fmi3SetInt16, fmi3Int16)
OP_NO_SET(fmi3SetUInt16, fmi3UInt16)
OP_NO_SET(fmi3SetUInt32, fmi3UInt32)
OP_NO_SET(fmi3SetInt64, fmi3Int64)
OP_NO_SET(fmi3SetUInt64, fmi3UInt64)
OP_NO_SET(fmi3SetBoolean, fmi3Boolean)
OP_NO_SET(fmi3SetString, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    OP_UNUSED(valueReferences); OP_UNUSED(valueSizes); OP_UNUSED(values); OP_UNUSED(nValues);
    return instance && nValueReferences == 0 ? fmi3OK : fmi3Error;
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
{
    OP_UNUSED(valueReferences); OP_UNUSED(valueSizes); OP_UNUSED(values); OP_UNUSED(nValues);
    return instance && nValueReferences == 0 ? fmi3OK : fmi3Error;
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[])
{
    OP_UNUSED(valueReferences); OP_UNUSED(values);
    return instance && nValueReferences == 0 ? fmi3OK : fmi3Error;
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[])
{
    OP_UNUSED(valueReferences); OP_UNUSED(values);
    return instance && nValueReferences == 0 ? fmi3OK : fmi3Error;
}

/* Dependencies: not given (the model structure lists none, so every output may depend on every input). */
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{ OP_UNUSED(instance); OP_UNUSED(valueReference); OP_UNUSED(nDependencies); return fmi3Error; }
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    OP_UNUSED(instance); OP_UNUSED(dependent); OP_UNUSED(elementIndicesOfDependent); OP_UNUSED(independents);
    OP_UNUSED(elementIndicesOfIndependents); OP_UNUSED(dependencyKinds); OP_UNUSED(nDependencies);
    return fmi3Error;
}

/* FMU state, derivatives, clocks, model exchange: not supported (canGetAndSetFMUState = false, CS only). */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) { OP_UNUSED(instance); OP_UNUSED(FMUState); return fmi3Error; }
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) { OP_UNUSED(instance); OP_UNUSED(FMUState); return fmi3Error; }
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) { OP_UNUSED(instance); OP_UNUSED(FMUState); return fmi3Error; }
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{ OP_UNUSED(instance); OP_UNUSED(FMUState); OP_UNUSED(size); return fmi3Error; }
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size)
{ OP_UNUSED(instance); OP_UNUSED(FMUState); OP_UNUSED(serializedState); OP_UNUSED(size); return fmi3Error; }
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{ OP_UNUSED(instance); OP_UNUSED(serializedState); OP_UNUSED(size); OP_UNUSED(FMUState); return fmi3Error; }
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    OP_UNUSED(instance); OP_UNUSED(unknowns); OP_UNUSED(nUnknowns); OP_UNUSED(knowns); OP_UNUSED(nKnowns);
    OP_UNUSED(seed); OP_UNUSED(nSeed); OP_UNUSED(sensitivity); OP_UNUSED(nSensitivity);
    return fmi3Error;
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    OP_UNUSED(instance); OP_UNUSED(unknowns); OP_UNUSED(nUnknowns); OP_UNUSED(knowns); OP_UNUSED(nKnowns);
    OP_UNUSED(seed); OP_UNUSED(nSeed); OP_UNUSED(sensitivity); OP_UNUSED(nSensitivity);
    return fmi3Error;
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) { OP_UNUSED(instance); return fmi3Error; }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) { OP_UNUSED(instance); return fmi3Error; }
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{ OP_UNUSED(instance); OP_UNUSED(valueReferences); OP_UNUSED(nValueReferences); OP_UNUSED(intervals); OP_UNUSED(qualifiers); return fmi3Error; }
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{ OP_UNUSED(instance); OP_UNUSED(valueReferences); OP_UNUSED(nValueReferences); OP_UNUSED(counters); OP_UNUSED(resolutions); OP_UNUSED(qualifiers); return fmi3Error; }
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{ OP_UNUSED(instance); OP_UNUSED(valueReferences); OP_UNUSED(nValueReferences); OP_UNUSED(shifts); return fmi3Error; }
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{ OP_UNUSED(instance); OP_UNUSED(valueReferences); OP_UNUSED(nValueReferences); OP_UNUSED(counters); OP_UNUSED(resolutions); return fmi3Error; }
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{ OP_UNUSED(instance); OP_UNUSED(valueReferences); OP_UNUSED(nValueReferences); OP_UNUSED(intervals); return fmi3Error; }
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{ OP_UNUSED(instance); OP_UNUSED(valueReferences); OP_UNUSED(nValueReferences); OP_UNUSED(counters); OP_UNUSED(resolutions); return fmi3Error; }
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{ OP_UNUSED(instance); OP_UNUSED(valueReferences); OP_UNUSED(nValueReferences); OP_UNUSED(shifts); return fmi3Error; }
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{ OP_UNUSED(instance); OP_UNUSED(valueReferences); OP_UNUSED(nValueReferences); OP_UNUSED(counters); OP_UNUSED(resolutions); return fmi3Error; }
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { OP_UNUSED(instance); return fmi3Error; }
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    OP_UNUSED(instance); OP_UNUSED(discreteStatesNeedUpdate); OP_UNUSED(terminateSimulation);
    OP_UNUSED(nominalsOfContinuousStatesChanged); OP_UNUSED(valuesOfContinuousStatesChanged);
    OP_UNUSED(nextEventTimeDefined); OP_UNUSED(nextEventTime);
    return fmi3Error;
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { OP_UNUSED(instance); return fmi3Error; }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{ OP_UNUSED(instance); OP_UNUSED(noSetFMUStatePriorToCurrentPoint); OP_UNUSED(enterEventMode); OP_UNUSED(terminateSimulation); return fmi3Error; }
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { OP_UNUSED(instance); OP_UNUSED(time); return fmi3Error; }
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates)
{ OP_UNUSED(instance); OP_UNUSED(continuousStates); OP_UNUSED(nContinuousStates); return fmi3Error; }
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates)
{ OP_UNUSED(instance); OP_UNUSED(derivatives); OP_UNUSED(nContinuousStates); return fmi3Error; }
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{ OP_UNUSED(instance); OP_UNUSED(eventIndicators); OP_UNUSED(nEventIndicators); return fmi3Error; }
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates)
{ OP_UNUSED(instance); OP_UNUSED(continuousStates); OP_UNUSED(nContinuousStates); return fmi3Error; }
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates)
{ OP_UNUSED(instance); OP_UNUSED(nominals); OP_UNUSED(nContinuousStates); return fmi3Error; }
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{ OP_UNUSED(instance); OP_UNUSED(nEventIndicators); return fmi3Error; }
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{ OP_UNUSED(instance); OP_UNUSED(nContinuousStates); return fmi3Error; }
fmi3Status fmi3EnterStepMode(fmi3Instance instance) { return instance ? fmi3OK : fmi3Error; }
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{ OP_UNUSED(instance); OP_UNUSED(valueReferences); OP_UNUSED(nValueReferences); OP_UNUSED(orders); OP_UNUSED(values); OP_UNUSED(nValues); return fmi3Error; }

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    op_fmi3 *f = OP_INST(instance);
    int32_t st;
    OP_UNUSED(noSetFMUStatePriorToCurrentPoint);
    if (!instance) return fmi3Error;
    st = op_fmu_step(&f->m, currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = st != OP_OK ? fmi3True : fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = f->m.time_s;
    return st == OP_OK ? fmi3OK : fmi3Error;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{ OP_UNUSED(instance); OP_UNUSED(clockReference); OP_UNUSED(activationTime); return fmi3Error; }
