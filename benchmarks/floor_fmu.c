/* A do-nothing FMI 2.0 co-simulation binary: the floor of a macro step's cost through a host.
 * benchmarks/compiled_speed.py packs it with the model description of a paper FMU (the same
 * variables and value references); every call returns fmi2OK, outputs read as 0. */
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

typedef struct { int unused; } Floor;

#define GET(T, F) FMI2_Export fmi2Status F(fmi2Component c, const fmi2ValueReference vr[], \
    size_t n, T v[]) { (void)c; (void)vr; memset(v, 0, n * sizeof(T)); return fmi2OK; }
#define SET(T, F) FMI2_Export fmi2Status F(fmi2Component c, const fmi2ValueReference vr[], \
    size_t n, const T v[]) { (void)c; (void)vr; (void)n; (void)v; return fmi2OK; }
#define OK1(F, T1) FMI2_Export fmi2Status F(fmi2Component c, T1 a) { (void)c; (void)a; return fmi2OK; }

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }
FMI2_Export fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
        fmi2String resources, const fmi2CallbackFunctions *cb, fmi2Boolean visible,
        fmi2Boolean logging) {
    (void)name; (void)type; (void)guid; (void)resources; (void)cb; (void)visible; (void)logging;
    return calloc(1, sizeof(Floor));
}
FMI2_Export void fmi2FreeInstance(fmi2Component c) { free(c); }
FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                           const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat; return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol,
                                           fmi2Real start, fmi2Boolean sd, fmi2Real stop) {
    (void)c; (void)td; (void)tol; (void)start; (void)sd; (void)stop; return fmi2OK;
}
FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
FMI2_Export fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2OK; }
GET(fmi2Real, fmi2GetReal)
GET(fmi2Integer, fmi2GetInteger)
GET(fmi2Boolean, fmi2GetBoolean)
FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     fmi2String v[]) {
    (void)c; (void)vr; for (size_t i = 0; i < n; i++) v[i] = ""; return fmi2OK;
}
SET(fmi2Real, fmi2SetReal)
SET(fmi2Integer, fmi2SetInteger)
SET(fmi2Boolean, fmi2SetBoolean)
SET(fmi2String, fmi2SetString)
OK1(fmi2GetFMUstate, fmi2FMUstate *)
OK1(fmi2SetFMUstate, fmi2FMUstate)
OK1(fmi2FreeFMUstate, fmi2FMUstate *)
FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s; *n = 0; return fmi2OK;
}
FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[],
                                             size_t n) {
    (void)c; (void)s; (void)b; (void)n; return fmi2OK;
}
FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                               fmi2FMUstate *s) {
    (void)c; (void)b; (void)n; (void)s; return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[],
        size_t na, const fmi2ValueReference b[], size_t nb, const fmi2Real dv[], fmi2Real dd[]) {
    (void)c; (void)a; (void)na; (void)b; (void)nb; (void)dv; (void)dd; return fmi2Error;
}
FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
        size_t n, const fmi2Integer o[], const fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
        size_t n, const fmi2Integer o[], fmi2Real v[]) {
    (void)c; (void)vr; (void)o; memset(v, 0, n * sizeof(fmi2Real)); return fmi2OK;
}
FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean last) {
    (void)c; (void)t; (void)h; (void)last; return fmi2OK;
}
FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2OK; }
FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)c; (void)k; *v = fmi2OK; return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    (void)c; (void)k; *v = 0.0; return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k,
                                            fmi2Integer *v) {
    (void)c; (void)k; *v = 0; return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k,
                                            fmi2Boolean *v) {
    (void)c; (void)k; *v = fmi2False; return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k,
                                           fmi2String *v) {
    (void)c; (void)k; *v = ""; return fmi2OK;
}
