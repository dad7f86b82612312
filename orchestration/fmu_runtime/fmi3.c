/* The FMI 3.0 co-simulation interface of robocosim's Python FMUs: a thin adapter of the FMI 3.0
 * functions onto the version-independent core (core.h, cosim_core.c), which runs the same Python
 * slave class as the FMI 2.0 FMU, so both versions compute the same numbers. Specific to FMI 3.0
 * here:
 *
 *  - fmi3InstantiateCoSimulation checks the instantiation token (derived from the FMU's content at
 *    build time) and refuses model exchange, scheduled execution and event mode;
 *  - fmi3EnterInitializationMode carries the experiment (setup_experiment, then
 *    enter_initialization_mode); fmi3ExitInitializationMode enters step mode;
 *  - Float64 <-> get_real/set_real, Int32 and Int64 <-> get_integer/set_integer, Boolean and
 *    String likewise; scalar variables only (nValues must equal nValueReferences); every other
 *    type, clocks and model exchange are refused with a logged error;
 *  - fmi3DoStep: a do_step that returns False becomes fmi3Discard with terminateSimulation set;
 *    lastSuccessfulTime is the instance's time;
 *  - the logger takes the message as it is (no format).
 *
 * Every function with an instance goes through BEGIN (see fmi2.c): a live instance of this binary
 * in one of the states the FMI 3.0 state machine allows the function in (the masks below), else
 * fmi3Error and one logged line.
 *
 * Built by orchestration/fmi/build.py together with cosim_core.c, with the FMI 3.0 headers of
 * FMPy's c-code folder.
 */
#include <stdint.h>
#include <stdio.h>

#include "fmi3Functions.h"

#include "core.h"

const char CORE_FMI[] = "fmi3";

_Static_assert(sizeof(fmi3ValueReference) == sizeof(unsigned int), "value references");

void adapter_log(const LogSink *sink, CoreStatus status, const char *category, const char *msg) {
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)sink->logger;
    if (logger) logger(sink->env, (fmi3Status)status, category, msg);
}

/* ------------------------------------------------------------------ the guard, the masks */
#define BEGIN(F)                                                                              \
    Instance *S = core_begin(c, #F, MASK_##F);                                                \
    if (!S) return fmi3Error
/* functions this FMU refuses in every state: only the instance is checked */
#define BEGIN_ANY(F)                                                                          \
    Instance *S = core_begin(c, #F, ST_ANY);                                                  \
    if (!S) return fmi3Error

#define MASK_fmi3SetDebugLogging ST_ANY
#define MASK_fmi3FreeInstance ST_ANY
#define MASK_fmi3EnterInitializationMode ST_INSTANTIATED
#define MASK_fmi3ExitInitializationMode ST_INIT
#define MASK_fmi3EnterStepMode ST_STEP   /* no event mode: already in step mode, nothing to do */
#define MASK_fmi3Terminate ST_STEP
#define MASK_fmi3Reset (ST_ALIVE | ST_ERROR)
#define MASK_GET (ST_ALIVE | ST_ERROR)
#define MASK_SET ST_ALIVE
#define MASK_fmi3DoStep ST_STEP
#define MASK_fmi3GetFMUState ST_ALIVE
#define MASK_fmi3SetFMUState (ST_ALIVE | ST_ERROR)
#define MASK_fmi3FreeFMUState ST_ANY
#define MASK_fmi3SerializedFMUStateSize (ST_ALIVE | ST_ERROR)
#define MASK_fmi3SerializeFMUState (ST_ALIVE | ST_ERROR)
#define MASK_fmi3DeserializeFMUState (ST_ALIVE | ST_ERROR)

/* ------------------------------------------------------------------ lifecycle */
fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    LogSink sink = {instanceEnvironment, (void (*)(void))logMessage, instanceName};
    if (eventModeUsed) {
        adapter_log(&sink, CORE_ERROR, "logStatusError",
                    "eventModeUsed: this FMU has no event mode (hasEventMode is false)");
        return NULL;
    }
    return core_instantiate("fmi3InstantiateCoSimulation", sink, loggingOn, "instantiationToken",
                            instantiationToken, "resourcePath", resourcePath, visible);
}

static fmi3Instance co_simulation_only(fmi3InstanceEnvironment env, fmi3String name,
                                       fmi3LogMessageCallback logMessage) {
    LogSink sink = {env, (void (*)(void))logMessage, name};
    adapter_log(&sink, CORE_ERROR, "logStatusError",
                "this FMU supports co-simulation only (fmi3InstantiateCoSimulation)");
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    return co_simulation_only(instanceEnvironment, instanceName, logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    return co_simulation_only(instanceEnvironment, instanceName, logMessage);
}

void fmi3FreeInstance(fmi3Instance c) {
    Instance *S = core_begin(c, "fmi3FreeInstance", MASK_fmi3FreeInstance);
    if (S) core_free(S);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories; (void)categories;
    BEGIN(fmi3SetDebugLogging);
    return (fmi3Status)core_set_logging(S, loggingOn);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    BEGIN(fmi3EnterInitializationMode);
    CoreStatus s = core_setup(S, toleranceDefined, tolerance, startTime, stopTimeDefined,
                              stopTime);
    return (fmi3Status)(s == CORE_OK ? core_enter_init(S) : s);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    BEGIN(fmi3ExitInitializationMode);
    return (fmi3Status)core_exit_init(S);
}

fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    BEGIN(fmi3EnterStepMode);
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    BEGIN(fmi3Terminate);
    return (fmi3Status)core_terminate(S);
}

fmi3Status fmi3Reset(fmi3Instance c) {
    BEGIN(fmi3Reset);
    return (fmi3Status)core_reset(S);
}

/* ------------------------------------------------------------------ variables */
/* Scalars only: one value per reference. */
static int scalar_count(Instance *S, size_t nvr, size_t nvalues) {
    if (nvr == nvalues) return 1;
    char msg[256];
    snprintf(msg, sizeof msg, "%zu values for %zu value references (this FMU has scalar "
             "variables only)", nvalues, nvr);
    core_fail(S, msg);
    return 0;
}

#define GETSET(Type, ctype, code)                                                             \
    fmi3Status fmi3Get##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t n,         \
                             ctype v[], size_t nv) {                                          \
        Instance *S = core_begin(c, "fmi3Get" #Type, MASK_GET);                               \
        if (!S || !scalar_count(S, n, nv)) return fmi3Error;                                  \
        return (fmi3Status)core_get(S, code, vr, n, v);                                       \
    }                                                                                         \
    fmi3Status fmi3Set##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t n,         \
                             const ctype v[], size_t nv) {                                    \
        Instance *S = core_begin(c, "fmi3Set" #Type, MASK_SET);                               \
        if (!S || !scalar_count(S, n, nv)) return fmi3Error;                                  \
        return (fmi3Status)core_set(S, code, vr, n, v);                                       \
    }
GETSET(Float64, fmi3Float64, V_FLOAT64)
GETSET(Int32, fmi3Int32, V_INT32)
GETSET(Int64, fmi3Int64, V_INT64)
GETSET(Boolean, fmi3Boolean, V_BOOL_BYTE)
GETSET(String, fmi3String, V_STRING)
#undef GETSET

/* types this FMU has no variable of */
#define NOTYPE(Type, ctype)                                                                   \
    fmi3Status fmi3Get##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t n,         \
                             ctype v[], size_t nv) {                                          \
        (void)vr; (void)v; (void)nv;                                                          \
        BEGIN_ANY(fmi3Get##Type);                                                             \
        return n ? (fmi3Status)core_unsupported(S, "fmi3Get" #Type " (no variable has this "  \
                                                   "type)") : fmi3OK;                         \
    }                                                                                         \
    fmi3Status fmi3Set##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t n,         \
                             const ctype v[], size_t nv) {                                    \
        (void)vr; (void)v; (void)nv;                                                          \
        BEGIN_ANY(fmi3Set##Type);                                                             \
        return n ? (fmi3Status)core_unsupported(S, "fmi3Set" #Type " (no variable has this "  \
                                                   "type)") : fmi3OK;                         \
    }
NOTYPE(Float32, fmi3Float32)
NOTYPE(Int8, fmi3Int8)
NOTYPE(UInt8, fmi3UInt8)
NOTYPE(Int16, fmi3Int16)
NOTYPE(UInt16, fmi3UInt16)
NOTYPE(UInt32, fmi3UInt32)
NOTYPE(UInt64, fmi3UInt64)
#undef NOTYPE

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                         size_t sizes[], fmi3Binary v[], size_t nv) {
    (void)vr; (void)sizes; (void)v; (void)nv;
    BEGIN_ANY(fmi3GetBinary);
    return n ? (fmi3Status)core_unsupported(S, "fmi3GetBinary (no variable has this type)")
             : fmi3OK;
}
fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                         const size_t sizes[], const fmi3Binary v[], size_t nv) {
    (void)vr; (void)sizes; (void)v; (void)nv;
    BEGIN_ANY(fmi3SetBinary);
    return n ? (fmi3Status)core_unsupported(S, "fmi3SetBinary (no variable has this type)")
             : fmi3OK;
}
fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                        fmi3Clock v[]) {
    (void)vr; (void)v;
    BEGIN_ANY(fmi3GetClock);
    return n ? (fmi3Status)core_unsupported(S, "fmi3GetClock (this FMU has no clocks)") : fmi3OK;
}
fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                        const fmi3Clock v[]) {
    (void)vr; (void)v;
    BEGIN_ANY(fmi3SetClock);
    return n ? (fmi3Status)core_unsupported(S, "fmi3SetClock (this FMU has no clocks)") : fmi3OK;
}

/* ------------------------------------------------------------------ stepping */
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN(fmi3DoStep);
    CoreStatus status = core_do_step(S, t, h);
    if (eventHandlingNeeded) *eventHandlingNeeded = false;
    if (terminateSimulation) *terminateSimulation = status == CORE_DISCARD;
    if (earlyReturn) *earlyReturn = false;
    if (lastSuccessfulTime) *lastSuccessfulTime = core_time(S);
    return (fmi3Status)status;
}

/* ------------------------------------------------------------------ state */
fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *state) {
    BEGIN(fmi3GetFMUState);
    return (fmi3Status)core_get_state(S, state);
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState state) {
    BEGIN(fmi3SetFMUState);
    return (fmi3Status)core_set_state(S, state);
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *state) {
    BEGIN(fmi3FreeFMUState);
    return (fmi3Status)core_free_state(S, state);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState state, size_t *size) {
    BEGIN(fmi3SerializedFMUStateSize);
    return (fmi3Status)core_state_size(S, state, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState state, fmi3Byte out[],
                                 size_t size) {
    BEGIN(fmi3SerializeFMUState);
    return (fmi3Status)core_serialize(S, state, out, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte in[], size_t size,
                                   fmi3FMUState *state) {
    BEGIN(fmi3DeserializeFMUState);
    return (fmi3Status)core_deserialize(S, in, size, state);
}

/* ------------------------------------------------------------------ not offered */
/* Refuse the function with a logged error (the instance checked first). */
#define REFUSE(what)                                                                          \
    do {                                                                                      \
        Instance *S = core_begin(c, __func__, ST_ANY);                                        \
        return S ? (fmi3Status)core_unsupported(S, what) : fmi3Error;                         \
    } while (0)

fmi3Status fmi3EnterEventMode(fmi3Instance c) { REFUSE("fmi3EnterEventMode"); }
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr,
                                               size_t *n) {
    (void)vr; (void)n;
    REFUSE("fmi3GetNumberOfVariableDependencies (see the model description)");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    REFUSE("fmi3GetVariableDependencies (see the model description)");
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                        const fmi3ValueReference k[], size_t nk,
                                        const fmi3Float64 seed[], size_t ns,
                                        fmi3Float64 sens[], size_t nsens) {
    (void)u; (void)nu; (void)k; (void)nk; (void)seed; (void)ns; (void)sens; (void)nsens;
    REFUSE("fmi3GetDirectionalDerivative");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk,
                                    const fmi3Float64 seed[], size_t ns, fmi3Float64 sens[],
                                    size_t nsens) {
    (void)u; (void)nu; (void)k; (void)nk; (void)seed; (void)ns; (void)sens; (void)nsens;
    REFUSE("fmi3GetAdjointDerivative");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    REFUSE("fmi3EnterConfigurationMode (no structural parameters)");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    REFUSE("fmi3ExitConfigurationMode (no structural parameters)");
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)intervals; (void)q;
    REFUSE("fmi3GetIntervalDecimal (no clocks)");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions; (void)q;
    REFUSE("fmi3GetIntervalFraction (no clocks)");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                               fmi3Float64 shifts[]) {
    (void)vr; (void)n; (void)shifts;
    REFUSE("fmi3GetShiftDecimal (no clocks)");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions;
    REFUSE("fmi3GetShiftFraction (no clocks)");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                  const fmi3Float64 intervals[]) {
    (void)vr; (void)n; (void)intervals;
    REFUSE("fmi3SetIntervalDecimal (no clocks)");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions;
    REFUSE("fmi3SetIntervalFraction (no clocks)");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                               const fmi3Float64 shifts[]) {
    (void)vr; (void)n; (void)shifts;
    REFUSE("fmi3SetShiftDecimal (no clocks)");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions;
    REFUSE("fmi3SetShiftFraction (no clocks)");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    REFUSE("fmi3EvaluateDiscreteStates (no event mode)");
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *a, fmi3Boolean *b,
                                    fmi3Boolean *d, fmi3Boolean *e, fmi3Boolean *f,
                                    fmi3Float64 *t) {
    (void)a; (void)b; (void)d; (void)e; (void)f; (void)t;
    REFUSE("fmi3UpdateDiscreteStates (no event mode)");
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                    const fmi3Int32 orders[], fmi3Float64 v[], size_t nv) {
    (void)vr; (void)n; (void)orders; (void)v; (void)nv;
    REFUSE("fmi3GetOutputDerivatives");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clock,
                                      fmi3Float64 activationTime) {
    (void)clock; (void)activationTime;
    REFUSE("fmi3ActivateModelPartition (co-simulation only)");
}
/* model exchange: never instantiated (fmi3InstantiateModelExchange refuses) */
#define ME0(name) fmi3Status name(fmi3Instance c) { REFUSE(#name); }
ME0(fmi3EnterContinuousTimeMode)
#undef ME0
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSet, fmi3Boolean *event,
                                       fmi3Boolean *term) {
    (void)noSet; (void)event; (void)term;
    REFUSE("fmi3CompletedIntegratorStep");
}
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    (void)time;
    REFUSE("fmi3SetTime");
}
#define MEARRAY(name, qual)                                                                   \
    fmi3Status name(fmi3Instance c, qual fmi3Float64 x[], size_t n) {                         \
        (void)x; (void)n;                                                                     \
        REFUSE(#name);                                                                        \
    }
MEARRAY(fmi3SetContinuousStates, const)
MEARRAY(fmi3GetContinuousStateDerivatives, )
MEARRAY(fmi3GetEventIndicators, )
MEARRAY(fmi3GetContinuousStates, )
MEARRAY(fmi3GetNominalsOfContinuousStates, )
#undef MEARRAY
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    (void)n;
    REFUSE("fmi3GetNumberOfEventIndicators");
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    (void)n;
    REFUSE("fmi3GetNumberOfContinuousStates");
}
