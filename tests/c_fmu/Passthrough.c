/* Test FMU (FMI 2.0 co-simulation) in C: one input and one output of each FMI 2.0 type, every
 * output equal to its input at once (direct feedthrough), so a master's typed transfer, start
 * values and recording can be checked value by value.
 *
 * Value references (unique over all types; each getter and setter accepts only its own type's
 * references, as the standard asks): Real 1 real_in, 2 real_out; Integer 3 int_in, 4 int_out;
 * Enumeration (through fmi2GetInteger/fmi2SetInteger) 5 enum_in, 6 enum_out; Boolean 7 bool_in,
 * 8 bool_out; String 9 string_in, 10 string_out. The inputs start at the model description's start
 * values: 1.5, 7, 2, true and the text  say "hi", twice  (a comma and quotes, for CSV quoting).
 * It saves and restores its values (fmi2GetFMUstate / fmi2SetFMUstate), so it can take part in
 * an adaptive run with rollback.
 */
#define TEST_FMU_HAS_STATE
#include "common.h"

#define START_TEXT "say \"hi\", twice"

typedef struct {
    double r;
    int i, e;
    fmi2Boolean b;
    char *s;
    fmi2CallbackFunctions cb;
    char name[64];
} Pass;

static void say(Pass *p, const char *call, fmi2ValueReference vr) {
    char msg[96];
    snprintf(msg, sizeof msg, "%s: value reference %u is not of that type", call, vr);
    if (p->cb.logger) p->cb.logger(p->cb.componentEnvironment, p->name, fmi2Error, "logStatusError",
                                   msg);
}

static char *copy(const char *s) {
    size_t n = strlen(s ? s : "") + 1;
    char *d = malloc(n);
    if (d) memcpy(d, s ? s : "", n);
    return d;
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                          fmi2String resources, const fmi2CallbackFunctions *cb,
                                          fmi2Boolean visible, fmi2Boolean logging) {
    (void)type; (void)guid; (void)resources; (void)visible; (void)logging;
    Pass *p = calloc(1, sizeof(Pass));
    if (!p) return NULL;
    p->cb = *cb;
    strncpy(p->name, name ? name : "pass", sizeof(p->name) - 1);
    p->r = 1.5; p->i = 7; p->e = 2; p->b = fmi2True;
    p->s = copy(START_TEXT);
    return p;
}
FMI2_Export void fmi2FreeInstance(fmi2Component c) {
    Pass *p = c;
    if (p) free(p->s);
    free(p);
}
FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                                           fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)c; (void)tol_defined; (void)tol; (void)start; (void)stop_defined; (void)stop;
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   fmi2Real v[]) {
    Pass *p = c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 1 && vr[k] != 2) { say(p, "fmi2GetReal", vr[k]); return fmi2Error; }
        v[k] = p->r;
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   const fmi2Real v[]) {
    Pass *p = c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 1) { say(p, "fmi2SetReal", vr[k]); return fmi2Error; }
        p->r = v[k];
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      fmi2Integer v[]) {
    Pass *p = c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] == 3 || vr[k] == 4) v[k] = p->i;
        else if (vr[k] == 5 || vr[k] == 6) v[k] = p->e;
        else { say(p, "fmi2GetInteger", vr[k]); return fmi2Error; }
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer v[]) {
    Pass *p = c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] == 3) p->i = v[k];
        else if (vr[k] == 5) {
            if (v[k] < 1 || v[k] > 3) {
                if (p->cb.logger) p->cb.logger(p->cb.componentEnvironment, p->name, fmi2Error,
                                               "logStatusError", "enum_in: no such item");
                return fmi2Error;
            }
            p->e = v[k];
        }
        else { say(p, "fmi2SetInteger", vr[k]); return fmi2Error; }
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      fmi2Boolean v[]) {
    Pass *p = c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 7 && vr[k] != 8) { say(p, "fmi2GetBoolean", vr[k]); return fmi2Error; }
        v[k] = p->b;
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Boolean v[]) {
    Pass *p = c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 7) { say(p, "fmi2SetBoolean", vr[k]); return fmi2Error; }
        p->b = v[k] ? fmi2True : fmi2False;
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     fmi2String v[]) {
    Pass *p = c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 9 && vr[k] != 10) { say(p, "fmi2GetString", vr[k]); return fmi2Error; }
        v[k] = p->s;   /* valid until the next call that changes it, as the standard allows */
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     const fmi2String v[]) {
    Pass *p = c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 9) { say(p, "fmi2SetString", vr[k]); return fmi2Error; }
        char *s = copy(v[k]);   /* the caller's string need not outlive the call */
        if (!s) return fmi2Error;
        free(p->s);
        p->s = s;
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)c; (void)t; (void)no_prior;
    return h > 0 ? fmi2OK : fmi2Error;
}

typedef struct {
    double r;
    int i, e;
    fmi2Boolean b;
    char *s;
} PassState;

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Pass *p = c;
    PassState *st = *state ? (PassState *)*state : calloc(1, sizeof(PassState));
    if (!st) return fmi2Error;
    char *s = copy(p->s);
    if (!s) return fmi2Error;
    free(st->s);
    st->r = p->r; st->i = p->i; st->e = p->e; st->b = p->b; st->s = s;
    *state = st;
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Pass *p = c;
    PassState *st = state;
    if (!st) return fmi2Error;
    char *s = copy(st->s);
    if (!s) return fmi2Error;
    free(p->s);
    p->r = st->r; p->i = st->i; p->e = st->e; p->b = st->b; p->s = s;
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    (void)c;
    if (state && *state) {
        free(((PassState *)*state)->s);
        free(*state);
        *state = NULL;
    }
    return fmi2OK;
}
