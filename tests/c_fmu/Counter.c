/* Test FMU (FMI 2.0 co-simulation) in C: a counter with an Integer output, no inputs.
 *
 * count = start + the number of whole periods elapsed since the start time (it steps once a
 * period, once a second by default). Only fmi2GetReal/fmi2SetReal of the Real variables and
 * fmi2GetInteger/fmi2SetInteger of the Integer ones are accepted: reading the Integer output with
 * fmi2GetReal is an error, as the standard asks.
 *
 * Value references: Real 0 period (parameter, s), Integer 0 start (parameter), Integer 1 count
 * (output). A non-positive period is refused by fmi2ExitInitializationMode.
 */
#include "common.h"

typedef struct {
    double period, t0, t;
    int start, count;
    long steps;
    fmi2CallbackFunctions cb;
    char name[64];
} Counter;

static void say(Counter *c, fmi2Status st, const char *msg) {
    if (c->cb.logger) c->cb.logger(c->cb.componentEnvironment, c->name, st, "logStatusError", msg);
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                          fmi2String resources, const fmi2CallbackFunctions *cb,
                                          fmi2Boolean visible, fmi2Boolean logging) {
    (void)type; (void)guid; (void)resources; (void)visible; (void)logging;
    Counter *c = calloc(1, sizeof(Counter));
    if (!c) return NULL;
    c->cb = *cb;
    strncpy(c->name, name ? name : "counter", sizeof(c->name) - 1);
    c->period = 1.0;
    return c;
}
FMI2_Export void fmi2FreeInstance(fmi2Component c) { free(c); }
FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                                           fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tol_defined; (void)tol; (void)stop_defined; (void)stop;
    ((Counter *)c)->t0 = ((Counter *)c)->t = start; return fmi2OK;
}
FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Counter *k = c;
    if (!(k->period > 0)) {
        say(k, fmi2Error, "period must be > 0");
        return fmi2Error;
    }
    k->count = k->start;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   fmi2Real value[]) {
    Counter *k = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 0) {
            char msg[80];
            snprintf(msg, sizeof msg, "fmi2GetReal: no Real variable has value reference %u", vr[i]);
            say(k, fmi2Error, msg);
            return fmi2Error;
        }
        value[i] = k->period;
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   const fmi2Real value[]) {
    Counter *k = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 0) return fmi2Error;
        k->period = value[i];
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      fmi2Integer value[]) {
    Counter *k = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 0) value[i] = k->start;
        else if (vr[i] == 1) value[i] = k->count;
        else return fmi2Error;
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer value[]) {
    Counter *k = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 0) return fmi2Error;
        k->start = k->count = value[i];
    }
    return fmi2OK;
}
UNSUPPORTED_GET(fmi2Boolean, fmi2GetBoolean)
UNSUPPORTED_GET(fmi2String, fmi2GetString)
UNSUPPORTED_SET(fmi2Boolean, fmi2SetBoolean)
UNSUPPORTED_SET(fmi2String, fmi2SetString)

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    Counter *k = c;
    if (!(h > 0)) return fmi2Error;
    k->t = t + h;
    k->steps++;
    /* whole periods elapsed; the small margin makes t = 3 * 0.1 count as three periods */
    double periods = (k->t - k->t0) / k->period;
    k->count = k->start + (int)(periods + 1e-9 * (periods > 1.0 ? periods : 1.0));
    return fmi2OK;
}
