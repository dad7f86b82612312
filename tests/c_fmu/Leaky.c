/* Test FMU (FMI 2.0 co-simulation) in C: y' = u integrated exactly under a held input,
 * y += h u. It answers a step longer than the parameter h_discard with fmi2Discard WITHOUT
 * terminating (fmi2GetBooleanStatus(fmi2Terminated) stays false), which no pythonfmu FMU can do,
 * so the adaptive master's restore-and-retry path can be tested. It saves and restores its whole
 * state (fmi2GetFMUstate / fmi2SetFMUstate) and refuses a step that does not start at its own
 * time, so a rollback that forgets anything shows up.
 *
 * Value references: 0 y0 (parameter), 1 h_discard (parameter, s), 2 u (input), 3 y (output),
 * 4 t (output, own time, s), 5 discards (output, steps refused so far).
 */
#include <stdlib.h>
#include <string.h>
#include <stdio.h>
#include "fmi2Functions.h"

typedef struct {
    double y0, h_discard, u, y, t, discards;
} State;

typedef struct {
    State s;
    fmi2CallbackFunctions cb;
    char name[64];
} Leaky;

static double *slot(State *s, fmi2ValueReference vr) {
    switch (vr) {
    case 0: return &s->y0;
    case 1: return &s->h_discard;
    case 2: return &s->u;
    case 3: return &s->y;
    case 4: return &s->t;
    case 5: return &s->discards;
    default: return NULL;
    }
}

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                          fmi2String resources, const fmi2CallbackFunctions *cb,
                                          fmi2Boolean visible, fmi2Boolean logging) {
    (void)type; (void)guid; (void)resources; (void)visible; (void)logging;
    Leaky *c = calloc(1, sizeof(Leaky));
    if (!c) return NULL;
    c->cb = *cb;
    strncpy(c->name, name ? name : "leaky", sizeof(c->name) - 1);
    c->s.y0 = 1.0; c->s.y = 1.0; c->s.h_discard = 1.0;
    return c;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c) { free(c); }
FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                           const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat; return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                                           fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tol_defined; (void)tol; (void)stop_defined; (void)stop;
    ((Leaky *)c)->s.t = start; return fmi2OK;
}
FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
FMI2_Export fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2Error; }

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   fmi2Real value[]) {
    Leaky *l = c;
    for (size_t i = 0; i < n; i++) {
        double *p = slot(&l->s, vr[i]);
        if (!p) return fmi2Error;
        value[i] = *p;
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   const fmi2Real value[]) {
    Leaky *l = c;
    for (size_t i = 0; i < n; i++) {
        double *p = slot(&l->s, vr[i]);
        if (!p || vr[i] > 2) return fmi2Error;
        *p = value[i];
        if (vr[i] == 0) l->s.y = value[i];
    }
    return fmi2OK;
}

#define UNSUPPORTED_GET(T, F) FMI2_Export fmi2Status F(fmi2Component c, const fmi2ValueReference vr[], \
    size_t n, T v[]) { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
#define UNSUPPORTED_SET(T, F) FMI2_Export fmi2Status F(fmi2Component c, const fmi2ValueReference vr[], \
    size_t n, const T v[]) { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
UNSUPPORTED_GET(fmi2Integer, fmi2GetInteger)
UNSUPPORTED_GET(fmi2Boolean, fmi2GetBoolean)
UNSUPPORTED_GET(fmi2String, fmi2GetString)
UNSUPPORTED_SET(fmi2Integer, fmi2SetInteger)
UNSUPPORTED_SET(fmi2Boolean, fmi2SetBoolean)
UNSUPPORTED_SET(fmi2String, fmi2SetString)

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    State *s = *state ? (State *)*state : malloc(sizeof(State));
    if (!s) return fmi2Error;
    *s = ((Leaky *)c)->s;
    *state = s;
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    if (!state) return fmi2Error;
    ((Leaky *)c)->s = *(State *)state;
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    (void)c;
    if (state && *state) { free(*state); *state = NULL; }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s; (void)n; return fmi2Error;
}
FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[],
                                             size_t n) {
    (void)c; (void)s; (void)b; (void)n; return fmi2Error;
}
FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                               fmi2FMUstate *s) {
    (void)c; (void)b; (void)n; (void)s; return fmi2Error;
}
FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[],
        size_t na, const fmi2ValueReference b[], size_t nb, const fmi2Real dv[], fmi2Real dd[]) {
    (void)c; (void)a; (void)na; (void)b; (void)nb; (void)dv; (void)dd; return fmi2Error;
}
FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
        size_t n, const fmi2Integer o[], const fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error;
}
FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
        size_t n, const fmi2Integer o[], fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error;
}

static void say(Leaky *l, fmi2Status st, const char *msg) {
    if (l->cb.logger) l->cb.logger(l->cb.componentEnvironment, l->name, st, "logStatusDiscard", msg);
}

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    Leaky *l = c;
    if (t != l->s.t) {
        say(l, fmi2Error, "step does not start at the FMU's own time");
        return fmi2Error;
    }
    if (h > l->s.h_discard) {
        l->s.discards += 1.0;
        say(l, fmi2Discard, "step longer than h_discard: try a shorter one");
        return fmi2Discard;
    }
    l->s.y += h * l->s.u;
    l->s.t = t + h;
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    (void)c; (void)s; (void)v; return fmi2Discard;
}
FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = ((Leaky *)c)->s.t; return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    (void)c; (void)s; (void)v; return fmi2Discard;
}
FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    (void)c;
    if (s != fmi2Terminated) return fmi2Discard;
    *v = fmi2False; return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    (void)c; (void)s; (void)v; return fmi2Discard;
}
