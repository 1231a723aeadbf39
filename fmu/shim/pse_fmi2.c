/*
 * The FMI 2.0 co-simulation API of an out-of-process FMU: the standard's signatures on
 * the core of pse_fmu_shim.c (worker, transport, instances, states).
 *
 * Built by `pse fmu build`:  gcc -shared -fPIC -O2 -fvisibility=hidden -I<fmi2 headers>
 *                            pse_fmu_shim.c pse_fmi2.c
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "pse_fmu_shim.h"

/* fmi2CallbackLogger takes a printf format: every '%' of the text doubled */
static void emit(pse_fn logger, void* env, const char* instance, int status, const char* category, const char* message)
{
    char esc[8192];
    size_t j = 0;
    for (size_t i = 0; message[i] && j + 2 < sizeof esc; i++) {
        if (message[i] == '%') esc[j++] = '%';
        esc[j++] = message[i];
    }
    esc[j] = 0;
    ((fmi2CallbackLogger)logger)((fmi2ComponentEnvironment)env, instance, (fmi2Status)status, category, esc);
}

static const PseApi API = {2, "fmi2", "fmi2Instantiate", "fmi2SetupExperiment", "fmi2SetReal", emit};

#define INST(comp)                      \
    Inst* c = pse_inst(comp);           \
    if (!c) return fmi2Error;

/* a file: URI (RFC 8089: file:///path, file:/path, file://localhost/path; %XX escapes) as a path */
static void uri_to_path(const char* uri, char* out, size_t n)
{
    const char* p = uri ? uri : "";
    if (strncmp(p, "file://localhost/", 17) == 0) p += 16;
    else if (strncmp(p, "file:///", 8) == 0) p += 7;
    else if (strncmp(p, "file:/", 6) == 0) p += 5;
    size_t j = 0;
    for (; *p && j + 1 < n; p++) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            out[j++] = (char)strtol(hex, NULL, 16);
            p += 2;
        } else out[j++] = *p;
    }
    out[j] = 0;
}

/* ------------------------------------------------------------------ instances */
fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    pse_fn logger = functions ? (pse_fn)functions->logger : NULL;
    void* env = functions ? functions->componentEnvironment : NULL;
    if (fmuType != fmi2CoSimulation) {
        pse_log_host(&API, logger, env, instanceName, fmi2Error, "fmi2Instantiate: this FMU supports co-simulation only");
        return NULL;
    }
    char res[4096];
    uri_to_path(fmuResourceLocation, res, sizeof res);
    return pse_instantiate(&API, instanceName, fmuGUID, res, logger, env, visible, loggingOn);
}

void fmi2FreeInstance(fmi2Component comp) { pse_free(pse_inst(comp)); }

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t n, const fmi2String categories[])
{
    return (fmi2Status)pse_set_debug_logging(pse_inst(comp), loggingOn, n, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    return (fmi2Status)pse_setup_experiment(pse_inst(comp), toleranceDefined, tolerance, startTime, stopTimeDefined,
                                            stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return (fmi2Status)pse_enter_init(pse_inst(c)); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return (fmi2Status)pse_exit_init(pse_inst(c)); }
fmi2Status fmi2Terminate(fmi2Component c) { return (fmi2Status)pse_terminate(pse_inst(c)); }
fmi2Status fmi2Reset(fmi2Component c) { return (fmi2Status)pse_reset(pse_inst(c)); }

/* ------------------------------------------------------------------ get / set */
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[])
{
    return (fmi2Status)pse_get(pse_inst(c), PSE_REAL, vr, n, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[])
{
    return (fmi2Status)pse_get(pse_inst(c), PSE_INTEGER, vr, n, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[])
{
    return (fmi2Status)pse_get(pse_inst(c), PSE_BOOLEAN, vr, n, value); /* fmi2Boolean is an int */
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[])
{
    return (fmi2Status)pse_get_strings(pse_inst(c), vr, n, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[])
{
    return (fmi2Status)pse_set(pse_inst(c), PSE_REAL, vr, n, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[])
{
    return (fmi2Status)pse_set(pse_inst(c), PSE_INTEGER, vr, n, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[])
{
    return (fmi2Status)pse_set(pse_inst(c), PSE_BOOLEAN, vr, n, value);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[])
{
    return (fmi2Status)pse_set_strings(pse_inst(c), vr, n, value);
}

/* ------------------------------------------------------------------ FMU state */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* FMUstate)
{
    return (fmi2Status)pse_get_state(pse_inst(c), FMUstate, "fmi2GetFMUstate");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    return (fmi2Status)pse_set_state(pse_inst(c), FMUstate, "fmi2SetFMUstate");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* FMUstate)
{
    return (fmi2Status)pse_free_state(pse_inst(c), FMUstate, "fmi2FreeFMUstate");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t* size)
{
    return (fmi2Status)pse_state_size(pse_inst(c), FMUstate, size, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    return (fmi2Status)pse_serialize_state(pse_inst(c), FMUstate, (unsigned char*)serializedState, size,
                                           "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate* FMUstate)
{
    return (fmi2Status)pse_deserialize_state(pse_inst(c), (const unsigned char*)serializedState, size, FMUstate,
                                             "fmi2DeSerializeFMUstate");
}

/* ------------------------------------------------------------------ co-simulation */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    return (fmi2Status)pse_do_step(pse_inst(c), currentCommunicationPoint, communicationStepSize,
                                   noSetFMUStatePriorToCurrentPoint);
}

fmi2Status fmi2CancelStep(fmi2Component c) { return (fmi2Status)pse_cancel_step(pse_inst(c)); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* value)
{
    int32_t v = 0;
    int r = pse_status(pse_inst(c), 0, s, &v, 4);
    if (r <= fmi2Warning && value) *value = (fmi2Status)v;
    return (fmi2Status)r;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* value)
{
    return (fmi2Status)pse_status(pse_inst(c), 1, s, value, 8);
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* value)
{
    return (fmi2Status)pse_status(pse_inst(c), 2, s, value, 4);
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* value)
{
    return (fmi2Status)pse_status(pse_inst(c), 3, s, value, 4);
}
fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String* value)
{
    INST(comp)
    (void)s;
    (void)value;
    pse_log(c, fmi2Discard, "fmi2GetStringStatus: no string status is provided");
    return fmi2Discard;
}

/* ------------------------------------------------------------------ not provided */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    INST(comp)
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    pse_log(c, fmi2Error, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative = false)");
    return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    INST(comp)
    (void)vr, (void)nvr, (void)order, (void)value;
    pse_log(c, fmi2Error, "fmi2SetRealInputDerivatives: not provided (canInterpolateInputs = false)");
    return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    INST(comp)
    (void)vr, (void)nvr, (void)order, (void)value;
    pse_log(c, fmi2Error, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}
