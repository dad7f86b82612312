/* The FMI 2.0 co-simulation interface of robocosim's Python FMUs: a thin adapter of the FMI 2.0
 * functions onto the version-independent core (core.h, cosim_core.c), which runs the FMU's Python
 * slave class.
 *
 * Every function with an instance goes through BEGIN: the instance must be a live instance of this
 * binary (a NULL, freed or foreign pointer gives fmi2Error and is never dereferenced) and in one of
 * the states the FMI 2.0 state machine allows the function in (the masks below); otherwise the
 * call returns fmi2Error and the host's logger gets one line naming the call and the state.
 * Specific to FMI 2.0 here: the logger takes a printf format (any '%' of a message is doubled),
 * fmi2SetupExperiment is its own call, and the status calls (fmi2GetRealStatus of
 * fmi2LastSuccessfulTime, fmi2GetBooleanStatus of fmi2Terminated).
 *
 * Built by orchestration/fmi/build.py together with cosim_core.c (see there).
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#include "core.h"

const char CORE_FMI[] = "fmi2";

_Static_assert(sizeof(fmi2ValueReference) == sizeof(unsigned int), "value references");
_Static_assert(sizeof(fmi2Integer) == 4 && sizeof(fmi2Boolean) == sizeof(int), "value types");

/* FMI's logger takes a printf format; hosts such as FMPy print it as it is. So the message is
 * the format, with any '%' doubled: the same text either way unless it has a '%'. */
void adapter_log(const LogSink *sink, CoreStatus status, const char *category, const char *msg) {
    fmi2CallbackLogger logger = (fmi2CallbackLogger)sink->logger;
    if (!logger) return;
    if (!strchr(msg, '%')) {
        logger(sink->env, sink->name, (fmi2Status)status, category, msg);
        return;
    }
    size_t n = strlen(msg);
    char *escaped = malloc(2 * n + 1);
    if (!escaped) return;
    char *p = escaped;
    for (const char *q = msg; *q; ++q) {
        *p++ = *q;
        if (*q == '%') *p++ = '%';
    }
    *p = '\0';
    logger(sink->env, sink->name, (fmi2Status)status, category, escaped);
    free(escaped);
}

/* ------------------------------------------------------------------ the guard, the masks */
#define BEGIN(F)                                                                              \
    Instance *S = core_begin(c, #F, MASK_##F);                                                \
    if (!S) return fmi2Error

#define MASK_fmi2SetDebugLogging ST_ANY
#define MASK_fmi2FreeInstance ST_ANY
#define MASK_fmi2SetupExperiment ST_INSTANTIATED
#define MASK_fmi2EnterInitializationMode ST_INSTANTIATED
#define MASK_fmi2ExitInitializationMode ST_INIT
#define MASK_fmi2Terminate ST_STEP
#define MASK_fmi2Reset (ST_ALIVE | ST_ERROR)
#define MASK_fmi2GetReal (ST_INIT | ST_STEP | ST_TERMINATED | ST_ERROR)
#define MASK_fmi2GetInteger MASK_fmi2GetReal
#define MASK_fmi2GetBoolean MASK_fmi2GetReal
#define MASK_fmi2GetString MASK_fmi2GetReal
#define MASK_fmi2SetReal (ST_INSTANTIATED | ST_INIT | ST_STEP)
#define MASK_fmi2SetInteger MASK_fmi2SetReal
#define MASK_fmi2SetBoolean MASK_fmi2SetReal
#define MASK_fmi2SetString MASK_fmi2SetReal
#define MASK_fmi2DoStep ST_STEP
#define MASK_fmi2CancelStep ST_ANY
#define MASK_fmi2GetStatus (ST_STEP | ST_TERMINATED | ST_ERROR)
#define MASK_fmi2GetRealStatus MASK_fmi2GetStatus
#define MASK_fmi2GetIntegerStatus MASK_fmi2GetStatus
#define MASK_fmi2GetBooleanStatus MASK_fmi2GetStatus
#define MASK_fmi2GetStringStatus MASK_fmi2GetStatus
#define MASK_fmi2SetRealInputDerivatives ST_ANY
#define MASK_fmi2GetRealOutputDerivatives ST_ANY
#define MASK_fmi2GetDirectionalDerivative ST_ANY
#define MASK_fmi2GetFMUstate ST_ALIVE
#define MASK_fmi2SetFMUstate (ST_ALIVE | ST_ERROR)
#define MASK_fmi2FreeFMUstate ST_ANY
#define MASK_fmi2SerializedFMUstateSize (ST_ALIVE | ST_ERROR)
#define MASK_fmi2SerializeFMUstate (ST_ALIVE | ST_ERROR)
#define MASK_fmi2DeSerializeFMUstate (ST_ALIVE | ST_ERROR)

/* ------------------------------------------------------------------ lifecycle */
fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    LogSink sink = {functions ? functions->componentEnvironment : NULL,
                    functions ? (void (*)(void))functions->logger : NULL, instanceName};
    if (fmuType != fmi2CoSimulation) {
        adapter_log(&sink, CORE_ERROR, "logStatusError",
                    "this FMU supports co-simulation only (fmi2Instantiate with fmi2CoSimulation)");
        return NULL;
    }
    return core_instantiate("fmi2Instantiate", sink, loggingOn, "fmuGUID", fmuGUID,
                            "fmuResourceLocation", fmuResourceLocation, visible);
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *S = core_begin(c, "fmi2FreeInstance", MASK_fmi2FreeInstance);
    if (S) core_free(S);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories; (void)categories;
    BEGIN(fmi2SetDebugLogging);
    return (fmi2Status)core_set_logging(S, loggingOn);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    BEGIN(fmi2SetupExperiment);
    return (fmi2Status)core_setup(S, toleranceDefined, tolerance, startTime, stopTimeDefined,
                                  stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN(fmi2EnterInitializationMode);
    return (fmi2Status)core_enter_init(S);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN(fmi2ExitInitializationMode);
    return (fmi2Status)core_exit_init(S);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN(fmi2Terminate);
    return (fmi2Status)core_terminate(S);
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN(fmi2Reset);
    return (fmi2Status)core_reset(S);
}

/* ------------------------------------------------------------------ variables */
#define GETSET(Type, ctype, code)                                                             \
    fmi2Status fmi2Get##Type(fmi2Component c, const fmi2ValueReference vr[], size_t n,        \
                             ctype v[]) {                                                     \
        BEGIN(fmi2Get##Type);                                                                 \
        return (fmi2Status)core_get(S, code, vr, n, v);                                       \
    }                                                                                         \
    fmi2Status fmi2Set##Type(fmi2Component c, const fmi2ValueReference vr[], size_t n,        \
                             const ctype v[]) {                                               \
        BEGIN(fmi2Set##Type);                                                                 \
        return (fmi2Status)core_set(S, code, vr, n, v);                                       \
    }
GETSET(Real, fmi2Real, V_FLOAT64)
GETSET(Integer, fmi2Integer, V_INT32)
GETSET(Boolean, fmi2Boolean, V_BOOL_INT)
GETSET(String, fmi2String, V_STRING)
#undef GETSET

/* ------------------------------------------------------------------ stepping */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    (void)noSetPrior;
    BEGIN(fmi2DoStep);
    return (fmi2Status)core_do_step(S, t, h);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN(fmi2CancelStep);
    return (fmi2Status)core_fail(S, "steps are not asynchronous");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    BEGIN(fmi2GetStatus);
    return (fmi2Status)core_unsupported(S, "fmi2GetStatus");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN(fmi2GetRealStatus);
    if (s != fmi2LastSuccessfulTime)
        return (fmi2Status)core_unsupported(S, "fmi2GetRealStatus of this kind");
    if (!value) return (fmi2Status)core_fail(S, "the value argument is NULL");
    *value = core_time(S);
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    BEGIN(fmi2GetIntegerStatus);
    return (fmi2Status)core_unsupported(S, "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    BEGIN(fmi2GetBooleanStatus);
    if (s != fmi2Terminated)
        return (fmi2Status)core_unsupported(S, "fmi2GetBooleanStatus of this kind");
    if (!value) return (fmi2Status)core_fail(S, "the value argument is NULL");
    *value = core_terminated(S) ? fmi2True : fmi2False;
    return fmi2OK;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    BEGIN(fmi2GetStringStatus);
    return (fmi2Status)core_unsupported(S, "fmi2GetStringStatus");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    BEGIN(fmi2SetRealInputDerivatives);
    return (fmi2Status)core_unsupported(S, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    BEGIN(fmi2GetRealOutputDerivatives);
    return (fmi2Status)core_unsupported(S, "fmi2GetRealOutputDerivatives");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    BEGIN(fmi2GetDirectionalDerivative);
    return (fmi2Status)core_unsupported(S, "fmi2GetDirectionalDerivative");
}

/* ------------------------------------------------------------------ state */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    BEGIN(fmi2GetFMUstate);
    return (fmi2Status)core_get_state(S, state);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    BEGIN(fmi2SetFMUstate);
    return (fmi2Status)core_set_state(S, state);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    BEGIN(fmi2FreeFMUstate);
    return (fmi2Status)core_free_state(S, state);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    BEGIN(fmi2SerializedFMUstateSize);
    return (fmi2Status)core_state_size(S, state, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte out[],
                                 size_t size) {
    BEGIN(fmi2SerializeFMUstate);
    return (fmi2Status)core_serialize(S, state, (unsigned char *)out, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte in[], size_t size,
                                   fmi2FMUstate *state) {
    BEGIN(fmi2DeSerializeFMUstate);
    return (fmi2Status)core_deserialize(S, (const unsigned char *)in, size, state);
}
