/*
 * The FMI 3.0 co-simulation API of an out-of-process FMU: the standard's signatures on
 * the core of pse_fmu_shim.c (worker, transport, instances, states), which the FMI 2.0
 * API (pse_fmi2.c) uses too.
 *
 * The FMU's variables are scalars of the types Float64, Int32, Boolean and String (the
 * worker's Real, Integer, Boolean and String): a get or set of any other type, or with
 * nValues != nValueReferences, is refused.  No event mode, no clocks, no intermediate
 * update, no early return.  fmi3EnterInitializationMode is the worker's setup-experiment
 * and enter-initialization calls in turn.
 *
 * Built by `pse fmu build --fmi-version 3`:
 *   gcc -shared -fPIC -O2 -fvisibility=hidden -I<fmi3 headers> pse_fmu_shim.c pse_fmi3.c
 */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "pse_fmu_shim.h"

static void emit(pse_fn logger, void* env, const char* instance, int status, const char* category, const char* message)
{
    (void)instance; /* an FMI 3.0 logger is told the environment, not the instance name */
    ((fmi3LogMessageCallback)logger)((fmi3InstanceEnvironment)env, (fmi3Status)status, category, message);
}

static const PseApi API = {3, "fmi3", "fmi3InstantiateCoSimulation", "fmi3EnterInitializationMode", "fmi3SetFloat64",
                           emit};

#define INST(comp)                      \
    Inst* c = pse_inst(comp);           \
    if (!c) return fmi3Error;

/* every variable is a scalar: one value per value reference */
static int scalars(Inst* c, const char* what, size_t nvr, size_t nValues)
{
    if (nValues == nvr) return 1;
    pse_log(c, fmi3Error, "%s: nValues = %zu for %zu value references: the variables of this FMU are scalars "
            "(nValues must equal nValueReferences); nothing done", what, nValues, nvr);
    return 0;
}

/* a get or set of a type this FMU has no variables of */
static fmi3Status no_such_type(fmi3Instance comp, const char* what, const fmi3ValueReference vr[], size_t nvr)
{
    INST(comp)
    if (nvr == 0) return fmi3OK;
    pse_log(c, fmi3Error, "%s: value reference %u: this FMU has no variables of this type (only Float64, Int32, "
            "Boolean and String); nothing done", what, vr ? (unsigned)vr[0] : 0u);
    return fmi3Error;
}

static fmi3Status not_provided(fmi3Instance comp, const char* what, const char* why)
{
    INST(comp)
    pse_log(c, fmi3Error, "%s: not provided (%s)", what, why);
    return fmi3Error;
}

/* ------------------------------------------------------------------ instances */
const char* fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)earlyReturnAllowed, (void)requiredIntermediateVariables, (void)intermediateUpdate;
    pse_fn logger = (pse_fn)logMessage;
    if (eventModeUsed) {
        pse_log_host(&API, logger, instanceEnvironment, instanceName, fmi3Error,
                     "fmi3InstantiateCoSimulation: eventModeUsed = true, but this FMU has no event mode "
                     "(hasEventMode = false)");
        return NULL;
    }
    if (nRequiredIntermediateVariables) {
        pse_log_host(&API, logger, instanceEnvironment, instanceName, fmi3Error,
                     "fmi3InstantiateCoSimulation: %zu required intermediate variables, but this FMU has no "
                     "intermediate update (providesIntermediateUpdate = false)", nRequiredIntermediateVariables);
        return NULL;
    }
    return pse_instantiate(&API, instanceName, instantiationToken, resourcePath, logger, instanceEnvironment, visible,
                           loggingOn);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    pse_log_host(&API, (pse_fn)logMessage, instanceEnvironment, instanceName, fmi3Error,
                 "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn, (void)clockUpdate;
    (void)lockPreemption, (void)unlockPreemption;
    pse_log_host(&API, (pse_fn)logMessage, instanceEnvironment, instanceName, fmi3Error,
                 "fmi3InstantiateScheduledExecution: this FMU supports co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance comp) { pse_free(pse_inst(comp)); }

fmi3Status fmi3SetDebugLogging(fmi3Instance comp, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    return (fmi3Status)pse_set_debug_logging(pse_inst(comp), loggingOn, nCategories, categories);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance comp, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    INST(comp)
    int s = pse_setup_experiment(c, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
    if (s > fmi3Warning) return (fmi3Status)s;
    int t = pse_enter_init(c);
    return (fmi3Status)(t > s ? t : s);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { return (fmi3Status)pse_exit_init(pse_inst(c)); }
fmi3Status fmi3Terminate(fmi3Instance c) { return (fmi3Status)pse_terminate(pse_inst(c)); }
fmi3Status fmi3Reset(fmi3Instance c) { return (fmi3Status)pse_reset(pse_inst(c)); }

/* ------------------------------------------------------------------ get / set */
fmi3Status fmi3GetFloat64(fmi3Instance comp, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues)
{
    INST(comp)
    if (!scalars(c, "fmi3GetFloat64", nvr, nValues)) return fmi3Error;
    return (fmi3Status)pse_get(c, PSE_REAL, vr, nvr, values);
}
fmi3Status fmi3GetInt32(fmi3Instance comp, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                        size_t nValues)
{
    INST(comp)
    if (!scalars(c, "fmi3GetInt32", nvr, nValues)) return fmi3Error;
    return (fmi3Status)pse_get(c, PSE_INTEGER, vr, nvr, values);
}
fmi3Status fmi3GetBoolean(fmi3Instance comp, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean values[],
                          size_t nValues)
{
    INST(comp)
    if (!scalars(c, "fmi3GetBoolean", nvr, nValues)) return fmi3Error;
    int32_t* v = malloc((nvr ? nvr : 1) * sizeof *v); /* the protocol's booleans are int32, fmi3Boolean is bool */
    if (!v) return fmi3Error;
    int s = pse_get(c, PSE_BOOLEAN, vr, nvr, v);
    if (s <= fmi3Warning)
        for (size_t i = 0; i < nvr; i++) values[i] = v[i] != 0;
    free(v);
    return (fmi3Status)s;
}
fmi3Status fmi3GetString(fmi3Instance comp, const fmi3ValueReference vr[], size_t nvr, fmi3String values[],
                         size_t nValues)
{
    INST(comp)
    if (!scalars(c, "fmi3GetString", nvr, nValues)) return fmi3Error;
    return (fmi3Status)pse_get_strings(c, vr, nvr, values);
}

fmi3Status fmi3SetFloat64(fmi3Instance comp, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 values[],
                          size_t nValues)
{
    INST(comp)
    if (!scalars(c, "fmi3SetFloat64", nvr, nValues)) return fmi3Error;
    return (fmi3Status)pse_set(c, PSE_REAL, vr, nvr, values);
}
fmi3Status fmi3SetInt32(fmi3Instance comp, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[],
                        size_t nValues)
{
    INST(comp)
    if (!scalars(c, "fmi3SetInt32", nvr, nValues)) return fmi3Error;
    return (fmi3Status)pse_set(c, PSE_INTEGER, vr, nvr, values);
}
fmi3Status fmi3SetBoolean(fmi3Instance comp, const fmi3ValueReference vr[], size_t nvr, const fmi3Boolean values[],
                          size_t nValues)
{
    INST(comp)
    if (!scalars(c, "fmi3SetBoolean", nvr, nValues)) return fmi3Error;
    int32_t* v = malloc((nvr ? nvr : 1) * sizeof *v);
    if (!v) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) v[i] = values[i] ? 1 : 0;
    int s = pse_set(c, PSE_BOOLEAN, vr, nvr, v);
    free(v);
    return (fmi3Status)s;
}
fmi3Status fmi3SetString(fmi3Instance comp, const fmi3ValueReference vr[], size_t nvr, const fmi3String values[],
                         size_t nValues)
{
    INST(comp)
    if (!scalars(c, "fmi3SetString", nvr, nValues)) return fmi3Error;
    return (fmi3Status)pse_set_strings(c, vr, nvr, values);
}

/* the types this FMU has no variables of */
#define NO_GET(T, name)                                                                                             \
    fmi3Status name(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, T values[], size_t nValues)         \
    {                                                                                                               \
        (void)values, (void)nValues;                                                                                \
        return no_such_type(c, #name, vr, nvr);                                                                     \
    }
#define NO_SET(T, name)                                                                                             \
    fmi3Status name(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const T values[], size_t nValues)   \
    {                                                                                                               \
        (void)values, (void)nValues;                                                                                \
        return no_such_type(c, #name, vr, nvr);                                                                     \
    }
NO_GET(fmi3Float32, fmi3GetFloat32)
NO_GET(fmi3Int8, fmi3GetInt8)
NO_GET(fmi3UInt8, fmi3GetUInt8)
NO_GET(fmi3Int16, fmi3GetInt16)
NO_GET(fmi3UInt16, fmi3GetUInt16)
NO_GET(fmi3UInt32, fmi3GetUInt32)
NO_GET(fmi3Int64, fmi3GetInt64)
NO_GET(fmi3UInt64, fmi3GetUInt64)
NO_SET(fmi3Float32, fmi3SetFloat32)
NO_SET(fmi3Int8, fmi3SetInt8)
NO_SET(fmi3UInt8, fmi3SetUInt8)
NO_SET(fmi3Int16, fmi3SetInt16)
NO_SET(fmi3UInt16, fmi3SetUInt16)
NO_SET(fmi3UInt32, fmi3SetUInt32)
NO_SET(fmi3Int64, fmi3SetInt64)
NO_SET(fmi3UInt64, fmi3SetUInt64)

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues)
{
    (void)valueSizes, (void)values, (void)nValues;
    return no_such_type(c, "fmi3GetBinary", vr, nvr);
}
fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes, (void)values, (void)nValues;
    return no_such_type(c, "fmi3SetBinary", vr, nvr);
}
fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[])
{
    (void)values;
    return no_such_type(c, "fmi3GetClock", vr, nvr);
}
fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[])
{
    (void)values;
    return no_such_type(c, "fmi3SetClock", vr, nvr);
}

/* ------------------------------------------------------------------ FMU state */
fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState* FMUState)
{
    return (fmi3Status)pse_get_state(pse_inst(c), FMUState, "fmi3GetFMUState");
}
fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState FMUState)
{
    return (fmi3Status)pse_set_state(pse_inst(c), FMUState, "fmi3SetFMUState");
}
fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState* FMUState)
{
    return (fmi3Status)pse_free_state(pse_inst(c), FMUState, "fmi3FreeFMUState");
}
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState FMUState, size_t* size)
{
    return (fmi3Status)pse_state_size(pse_inst(c), FMUState, size, "fmi3SerializedFMUStateSize");
}
fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size)
{
    return (fmi3Status)pse_serialize_state(pse_inst(c), FMUState, serializedState, size, "fmi3SerializeFMUState");
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState* FMUState)
{
    return (fmi3Status)pse_deserialize_state(pse_inst(c), serializedState, size, FMUState, "fmi3DeserializeFMUState");
}

/* ------------------------------------------------------------------ co-simulation */
fmi3Status fmi3DoStep(fmi3Instance comp, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* eventHandlingNeeded,
                      fmi3Boolean* terminateSimulation, fmi3Boolean* earlyReturn, fmi3Float64* lastSuccessfulTime)
{
    INST(comp)
    int s = pse_do_step(c, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) {
        if (s <= fmi3Warning) *lastSuccessfulTime = currentCommunicationPoint + communicationStepSize;
        else {
            /* where the FMU is: the start of the step (refused) or the last good internal step */
            double now = currentCommunicationPoint;
            if (s == fmi3Discard && pse_status(c, 1, 2 /* fmi2LastSuccessfulTime */, &now, 8) > fmi3Warning)
                now = currentCommunicationPoint;
            *lastSuccessfulTime = now;
        }
    }
    return (fmi3Status)s;
}

/* ------------------------------------------------------------------ not provided */
fmi3Status fmi3EnterEventMode(fmi3Instance c)
{
    return not_provided(c, "fmi3EnterEventMode", "hasEventMode = false");
}
fmi3Status fmi3EnterStepMode(fmi3Instance c)
{
    return not_provided(c, "fmi3EnterStepMode", "hasEventMode = false: the FMU is in step mode after "
                        "fmi3ExitInitializationMode");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance c)
{
    return not_provided(c, "fmi3EnterConfigurationMode", "no structural parameters");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance c)
{
    return not_provided(c, "fmi3ExitConfigurationMode", "no structural parameters");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c)
{
    return not_provided(c, "fmi3EvaluateDiscreteStates", "providesEvaluateDiscreteStates = false");
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean* discreteStatesNeedUpdate,
                                    fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged,
                                    fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined,
                                    fmi3Float64* nextEventTime)
{
    (void)discreteStatesNeedUpdate, (void)terminateSimulation, (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged, (void)nextEventTimeDefined, (void)nextEventTime;
    return not_provided(c, "fmi3UpdateDiscreteStates", "hasEventMode = false");
}
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference valueReference,
                                               size_t* nDependencies)
{
    (void)valueReference, (void)nDependencies;
    return not_provided(c, "fmi3GetNumberOfVariableDependencies", "providesPerElementDependencies = false");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    return not_provided(c, "fmi3GetVariableDependencies", "providesPerElementDependencies = false");
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    return not_provided(c, "fmi3GetDirectionalDerivative", "providesDirectionalDerivatives = false");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    return not_provided(c, "fmi3GetAdjointDerivative", "providesAdjointDerivatives = false");
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
{
    (void)vr, (void)nvr, (void)orders, (void)values, (void)nValues;
    return not_provided(c, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder = 0");
}

/* clocks: the FMU has none */
fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)intervals, (void)qualifiers;
    return no_such_type(c, "fmi3GetIntervalDecimal", vr, nvr);
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)counters, (void)resolutions, (void)qualifiers;
    return no_such_type(c, "fmi3GetIntervalFraction", vr, nvr);
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[])
{
    (void)shifts;
    return no_such_type(c, "fmi3GetShiftDecimal", vr, nvr);
}
fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[])
{
    (void)counters, (void)resolutions;
    return no_such_type(c, "fmi3GetShiftFraction", vr, nvr);
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[])
{
    (void)intervals;
    return no_such_type(c, "fmi3SetIntervalDecimal", vr, nvr);
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)counters, (void)resolutions;
    return no_such_type(c, "fmi3SetIntervalFraction", vr, nvr);
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 shifts[])
{
    (void)shifts;
    return no_such_type(c, "fmi3SetShiftDecimal", vr, nvr);
}
fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)counters, (void)resolutions;
    return no_such_type(c, "fmi3SetShiftFraction", vr, nvr);
}

/* Model Exchange and Scheduled Execution: not provided, but exported (importers such as
 * fmpy bind every function of the standard when they load the binary) */
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c)
{
    return not_provided(c, "fmi3EnterContinuousTimeMode", "co-simulation only");
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    return not_provided(c, "fmi3CompletedIntegratorStep", "co-simulation only");
}
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time)
{
    (void)time;
    return not_provided(c, "fmi3SetTime", "co-simulation only");
}
fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 continuousStates[], size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    return not_provided(c, "fmi3SetContinuousStates", "co-simulation only");
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 derivatives[], size_t nContinuousStates)
{
    (void)derivatives, (void)nContinuousStates;
    return not_provided(c, "fmi3GetContinuousStateDerivatives", "co-simulation only");
}
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{
    (void)eventIndicators, (void)nEventIndicators;
    return not_provided(c, "fmi3GetEventIndicators", "co-simulation only");
}
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 continuousStates[], size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    return not_provided(c, "fmi3GetContinuousStates", "co-simulation only");
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[], size_t nContinuousStates)
{
    (void)nominals, (void)nContinuousStates;
    return not_provided(c, "fmi3GetNominalsOfContinuousStates", "co-simulation only");
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t* nEventIndicators)
{
    (void)nEventIndicators;
    return not_provided(c, "fmi3GetNumberOfEventIndicators", "co-simulation only");
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t* nContinuousStates)
{
    (void)nContinuousStates;
    return not_provided(c, "fmi3GetNumberOfContinuousStates", "co-simulation only");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference, fmi3Float64 activationTime)
{
    (void)clockReference, (void)activationTime;
    return not_provided(c, "fmi3ActivateModelPartition", "co-simulation only");
}
