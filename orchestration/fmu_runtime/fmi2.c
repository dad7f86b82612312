/* The FMI 2.0 co-simulation binary of robocosim's Python FMUs.
 *
 * It runs the FMU's Python slave class (a pythonfmu Fmi2Slave) in the host's interpreter if the
 * host process has one, else in an interpreter it starts itself:
 *
 *  - No link-time dependency on Python: every Python C-API function is looked up at the first
 *    fmi2Instantiate, in the process (a Python host) or in libpython, which this binary then loads
 *    with RTLD_GLOBAL (the path recorded at build time, then the soname). A process without Python
 *    can load the binary and gets a clear message if no libpython 3.x of the build's version is
 *    found.
 *  - An interpreter started here gets the recorded installation prefix as its home (or one derived
 *    from libpython's location, or PYTHONHOME), installs no signal handlers, and is never
 *    finalized: the process may call the FMU again until it exits, and nothing runs at exit.
 *  - The FMU's code is loaded by loader.py (compiled into this binary as ROBOCOSIM_LOADER) from
 *    the FMU's resources/, under module names private to its content.
 *  - No callback raises into the host: a Python exception becomes fmi2Error with its traceback
 *    logged; a do_step that returns False becomes fmi2Discard and marks the instance terminated
 *    (fmi2GetBooleanStatus(fmi2Terminated)), as pythonfmu defines it.
 *  - Messages the slave logs with status OK reach the host's logger only with logging on;
 *    warnings and errors always do.
 *
 * Built by orchestration/fmu_build.py with
 *   gcc -shared -fPIC -O2 -fvisibility=hidden -I<FMI 2.0 headers> -DROBOCOSIM_CONFIG=<header>
 * where the header defines ROBOCOSIM_GUID, ROBOCOSIM_MODEL_IDENTIFIER, ROBOCOSIM_PY_VERSION
 * ("3.11"), ROBOCOSIM_LIBPYTHON (path), ROBOCOSIM_LIBPYTHON_SONAME, ROBOCOSIM_PYTHON_HOME and
 * ROBOCOSIM_LOADER (the loader's source).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#include "fmi2Functions.h"

#include ROBOCOSIM_CONFIG

#include "python_embed.h"

/* ------------------------------------------------------------------ the component */
typedef struct {
    fmi2ValueReference *vrs;
    size_t n, cap;
    PyObject *list;          /* the same references as a Python list, reused while they repeat */
} VrCache;

typedef struct {
    char *name;
    fmi2CallbackFunctions cb;
    int logging_on;
    PyObject *factory, *slave, *log_queue, *get_real, *set_real, *do_step;
    VrCache get_cache, set_cache;
    PyObject *strings;       /* keeps the last fmi2GetString values alive */
    PyObject *serialized;    /* bytes of serialized_state */
    void *serialized_state;
    int terminated;
    double last_time;
} Component;

/* FMI's logger takes a printf format; hosts such as FMPy print it as it is. So the message is
 * the format, with any '%' doubled: the same text either way unless it has a '%'. */
static void log_message(Component *c, fmi2Status status, const char *category, const char *msg) {
    if (!c->cb.logger || !(c->logging_on || status != fmi2OK)) return;
    if (!strchr(msg, '%')) {
        c->cb.logger(c->cb.componentEnvironment, c->name, status, category, msg);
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
    c->cb.logger(c->cb.componentEnvironment, c->name, status, category, escaped);
    free(escaped);
}

static void log_error(Component *c, const char *call) {
    char buf[16384], msg[16500];
    exception_text(buf, sizeof buf);
    snprintf(msg, sizeof msg, "%s: %s", call, buf);
    log_message(c, fmi2Error, "logStatusError", msg);
}

/* Forward the slave's queued log messages (pythonfmu LogMsg: status, category, msg). */
static void drain_log(Component *c) {
    if (!c->log_queue) return;
    ssize_t size = py.ListSize(c->log_queue);
    if (size <= 0) { if (size < 0) py.ErrClear(); return; }
    for (ssize_t i = 0; i < size; ++i) {
        PyObject *m = py.ListGetItem(c->log_queue, i);   /* borrowed */
        PyObject *st = py.GetAttrString(m, "status");
        PyObject *cat = py.GetAttrString(m, "category");
        PyObject *text = py.GetAttrString(m, "msg");
        long status = st ? py.LongAsLong(st) : fmi2OK;
        const char *cs = cat ? py.UnicodeAsUTF8(cat) : NULL;
        const char *ms = text ? py.UnicodeAsUTF8(text) : NULL;
        if (py.ErrOccurred()) py.ErrClear();
        if (status < fmi2OK || status > fmi2Fatal) status = fmi2Error;
        log_message(c, (fmi2Status)status, cs ? cs : "logAll", ms ? ms : "(unreadable message)");
        xdecref(st); xdecref(cat); xdecref(text);
    }
    py.ListSetSlice(c->log_queue, 0, size, NULL);
}

static void drop_slave(Component *c) {
    xdecref(c->slave); xdecref(c->log_queue);
    xdecref(c->get_real); xdecref(c->set_real); xdecref(c->do_step);
    c->slave = c->log_queue = c->get_real = c->set_real = c->do_step = NULL;
}

/* (Re)create the slave from the factory. GIL held. */
static int make_slave(Component *c) {
    drop_slave(c);
    c->slave = py.CallObjArgs(c->factory, NULL);
    if (!c->slave) { log_error(c, "fmi2Instantiate"); return 0; }
    c->log_queue = py.GetAttrString(c->slave, "log_queue");
    c->get_real = py.GetAttrString(c->slave, "get_real");
    c->set_real = py.GetAttrString(c->slave, "set_real");
    c->do_step = py.GetAttrString(c->slave, "do_step");
    if (!c->log_queue || !c->get_real || !c->set_real || !c->do_step) {
        log_error(c, "fmi2Instantiate");
        return 0;
    }
    c->terminated = 0;
    drain_log(c);
    return 1;
}

static void free_cache(VrCache *k) {
    free(k->vrs); xdecref(k->list);
    k->vrs = NULL; k->list = NULL; k->n = k->cap = 0;
}

static void free_component(Component *c) {
    if (!c) return;
    if (python_ready) {
        int g = py.GILEnsure();
        drop_slave(c);
        xdecref(c->factory); xdecref(c->strings); xdecref(c->serialized);
        free_cache(&c->get_cache); free_cache(&c->set_cache);
        py.GILRelease(g);
    }
    free(c->name);
    free(c);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Component *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->name = strdup(instanceName ? instanceName : "");
    if (functions) c->cb = *functions;
    c->logging_on = loggingOn;
    char err[2048];
    if (fmuType != fmi2CoSimulation) {
        log_message(c, fmi2Error, "logStatusError",
                    "this FMU supports co-simulation only (fmi2Instantiate with fmi2CoSimulation)");
        free_component(c); return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, ROBOCOSIM_GUID) != 0) {
        snprintf(err, sizeof err, "fmuGUID %s does not match this binary's %s (the model "
                 "description belongs to another build)", fmuGUID ? fmuGUID : "(null)",
                 ROBOCOSIM_GUID);
        log_message(c, fmi2Error, "logStatusError", err);
        free_component(c); return NULL;
    }
    if (!fmuResourceLocation) {
        log_message(c, fmi2Error, "logStatusError", "fmuResourceLocation is missing");
        free_component(c); return NULL;
    }
    pthread_mutex_lock(&init_lock);
    int ready = ensure_python(err, sizeof err);
    pthread_mutex_unlock(&init_lock);
    if (!ready) {
        log_message(c, fmi2Error, "logStatusError", err);
        free_component(c); return NULL;
    }
    int g = py.GILEnsure();
    int ok = 0;
    PyObject *inst = py.GetAttrString(loader, "instantiate");
    PyObject *uri = py.UnicodeFromString(fmuResourceLocation);
    PyObject *name = py.UnicodeFromString(c->name);
    PyObject *model = py.UnicodeFromString(ROBOCOSIM_MODEL_IDENTIFIER);
    PyObject *vis = py.BoolFromLong(visible);
    if (inst && uri && name && model && vis)
        c->factory = py.CallObjArgs(inst, uri, name, model, vis, NULL);
    if (!c->factory) log_error(c, "fmi2Instantiate: loading the FMU's Python code");
    else ok = make_slave(c);
    xdecref(inst); xdecref(uri); xdecref(name); xdecref(model); xdecref(vis);
    py.GILRelease(g);
    if (!ok) { free_component(c); return NULL; }
    return c;
}

void fmi2FreeInstance(fmi2Component c) { free_component((Component *)c); }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories; (void)categories;
    ((Component *)c)->logging_on = loggingOn;
    return fmi2OK;
}

/* Call a method of the slave with Python arguments (stolen), drop the result. */
static fmi2Status call_slave(Component *c, const char *call, const char *method, PyObject *a,
                             PyObject *b, PyObject *d) {
    int g = py.GILEnsure();
    fmi2Status status = fmi2OK;
    PyObject *f = py.GetAttrString(c->slave, method);
    PyObject *r = f ? py.CallObjArgs(f, a, b, d, NULL) : NULL;
    if (!r) { log_error(c, call); status = fmi2Error; }
    xdecref(r); xdecref(f); xdecref(a); xdecref(b); xdecref(d);
    drain_log(c);
    py.GILRelease(g);
    return status;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    Component *k = c;
    int g = py.GILEnsure();
    PyObject *start = py.FloatFromDouble(startTime);
    if (!stopTimeDefined) py.IncRef(py.None);
    PyObject *stop = stopTimeDefined ? py.FloatFromDouble(stopTime) : py.None;
    if (!toleranceDefined) py.IncRef(py.None);
    PyObject *tol = toleranceDefined ? py.FloatFromDouble(tolerance) : py.None;
    k->last_time = startTime;
    py.GILRelease(g);
    return call_slave(k, "fmi2SetupExperiment", "setup_experiment", start, stop, tol);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return call_slave(c, "fmi2EnterInitializationMode", "enter_initialization_mode", NULL, NULL,
                      NULL);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return call_slave(c, "fmi2ExitInitializationMode", "exit_initialization_mode", NULL, NULL,
                      NULL);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    return call_slave(c, "fmi2Terminate", "terminate", NULL, NULL, NULL);
}

fmi2Status fmi2Reset(fmi2Component c) {
    Component *k = c;
    int g = py.GILEnsure();
    int ok = make_slave(k);
    py.GILRelease(g);
    return ok ? fmi2OK : fmi2Error;
}

/* ------------------------------------------------------------------ variables */
/* A new Python list of vr[0..n). GIL held. */
static PyObject *new_vr_list(const fmi2ValueReference vr[], size_t n) {
    PyObject *list = py.ListNew((ssize_t)n);
    if (!list) return NULL;
    for (size_t i = 0; i < n; ++i) {
        PyObject *v = py.LongFromLong((long)vr[i]);
        if (!v) { py.DecRef(list); return NULL; }
        py.ListSetItem(list, (ssize_t)i, v);
    }
    return list;
}

/* The Python list of vr[0..n) (a new reference), reused while a caller repeats the same
 * references. GIL held. */
static PyObject *vr_list(VrCache *k, const fmi2ValueReference vr[], size_t n) {
    if (!(k->list && k->n == n && memcmp(k->vrs, vr, n * sizeof *vr) == 0)) {
        PyObject *list = new_vr_list(vr, n);
        if (!list) return NULL;
        if (n > k->cap) {
            fmi2ValueReference *p = realloc(k->vrs, n * sizeof *vr);
            if (!p) { py.DecRef(list); return NULL; }
            k->vrs = p; k->cap = n;
        }
        memcpy(k->vrs, vr, n * sizeof *vr);
        k->n = n;
        xdecref(k->list);
        k->list = list;
    }
    py.IncRef(k->list);
    return k->list;
}

enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING };
static const char *getters[] = {"get_real", "get_integer", "get_boolean", "get_string"};
static const char *setters[] = {"set_real", "set_integer", "set_boolean", "set_string"};

static fmi2Status get_values(Component *c, const char *call, int type,
                             const fmi2ValueReference vr[], size_t n, void *out) {
    if (n == 0) return fmi2OK;
    int g = py.GILEnsure();
    fmi2Status status = fmi2Error;
    PyObject *vrs = NULL, *f = NULL, *r = NULL, *list = NULL;
    if (type == T_REAL) {
        vrs = vr_list(&c->get_cache, vr, n);
        f = c->get_real; py.IncRef(f);
    } else {
        vrs = new_vr_list(vr, n);
        f = py.GetAttrString(c->slave, getters[type]);
    }
    if (vrs && f) r = py.CallObjArgs(f, vrs, NULL);
    if (r) list = py.SequenceList(r);
    if (!list) { log_error(c, call); goto done; }
    if (py.ListSize(list) != (ssize_t)n) {
        char msg[256];
        snprintf(msg, sizeof msg, "%s: the slave returned %zd values for %zu references", call,
                 py.ListSize(list), n);
        log_message(c, fmi2Error, "logStatusError", msg);
        goto done;
    }
    for (size_t i = 0; i < n; ++i) {
        PyObject *item = py.ListGetItem(list, (ssize_t)i);
        switch (type) {
        case T_REAL: ((fmi2Real *)out)[i] = py.FloatAsDouble(item); break;
        case T_INTEGER: ((fmi2Integer *)out)[i] = (fmi2Integer)py.LongAsLong(item); break;
        case T_BOOLEAN: ((fmi2Boolean *)out)[i] = py.IsTrue(item) > 0 ? fmi2True : fmi2False;
            break;
        case T_STRING: ((fmi2String *)out)[i] = py.UnicodeAsUTF8(item); break;
        }
        if (py.ErrOccurred()) { log_error(c, call); goto done; }
    }
    if (type == T_STRING) {   /* the strings stay valid until the next fmi2GetString */
        xdecref(c->strings);
        c->strings = list;
        list = NULL;
    }
    status = fmi2OK;
done:
    xdecref(list); xdecref(r); xdecref(f); xdecref(vrs);
    drain_log(c);
    py.GILRelease(g);
    return status;
}

static fmi2Status set_values(Component *c, const char *call, int type,
                             const fmi2ValueReference vr[], size_t n, const void *in) {
    if (n == 0) return fmi2OK;
    int g = py.GILEnsure();
    fmi2Status status = fmi2Error;
    PyObject *vrs = NULL, *f = NULL, *r = NULL, *values = py.ListNew((ssize_t)n);
    if (type == T_REAL) {
        vrs = vr_list(&c->set_cache, vr, n);
        f = c->set_real; py.IncRef(f);
    } else {
        vrs = new_vr_list(vr, n);
        f = py.GetAttrString(c->slave, setters[type]);
    }
    if (!values || !vrs || !f) { log_error(c, call); goto done; }
    for (size_t i = 0; i < n; ++i) {
        PyObject *v = NULL;
        switch (type) {
        case T_REAL: v = py.FloatFromDouble(((const fmi2Real *)in)[i]); break;
        case T_INTEGER: v = py.LongFromLong(((const fmi2Integer *)in)[i]); break;
        case T_BOOLEAN: v = py.BoolFromLong(((const fmi2Boolean *)in)[i]); break;
        case T_STRING: {
            const char *s = ((const fmi2String *)in)[i];
            v = py.UnicodeFromString(s ? s : "");
            break;
        }
        }
        if (!v) { log_error(c, call); goto done; }
        py.ListSetItem(values, (ssize_t)i, v);
    }
    r = py.CallObjArgs(f, vrs, values, NULL);
    if (!r) { log_error(c, call); goto done; }
    status = fmi2OK;
done:
    xdecref(r); xdecref(f); xdecref(vrs); xdecref(values);
    drain_log(c);
    py.GILRelease(g);
    return status;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    return get_values(c, "fmi2GetReal", T_REAL, vr, n, v);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[]) {
    return get_values(c, "fmi2GetInteger", T_INTEGER, vr, n, v);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[]) {
    return get_values(c, "fmi2GetBoolean", T_BOOLEAN, vr, n, v);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[]) {
    return get_values(c, "fmi2GetString", T_STRING, vr, n, v);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
    return set_values(c, "fmi2SetReal", T_REAL, vr, n, v);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[]) {
    return set_values(c, "fmi2SetInteger", T_INTEGER, vr, n, v);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[]) {
    return set_values(c, "fmi2SetBoolean", T_BOOLEAN, vr, n, v);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[]) {
    return set_values(c, "fmi2SetString", T_STRING, vr, n, v);
}

/* ------------------------------------------------------------------ stepping */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    (void)noSetPrior;
    Component *k = c;
    int g = py.GILEnsure();
    fmi2Status status = fmi2Error;
    PyObject *pt = py.FloatFromDouble(t), *ph = py.FloatFromDouble(h);
    PyObject *r = (pt && ph) ? py.CallObjArgs(k->do_step, pt, ph, NULL) : NULL;
    if (!r) {
        log_error(k, "fmi2DoStep");
    } else {
        int ok = py.IsTrue(r);
        if (ok > 0) {
            k->last_time = t + h;
            status = fmi2OK;
        } else if (ok == 0) {
            k->terminated = 1;
            status = fmi2Discard;
        } else {
            log_error(k, "fmi2DoStep");
        }
    }
    xdecref(r); xdecref(pt); xdecref(ph);
    drain_log(k);
    py.GILRelease(g);
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    log_message(c, fmi2Error, "logStatusError", "fmi2CancelStep: steps are not asynchronous");
    return fmi2Error;
}

static fmi2Status unsupported(fmi2Component c, const char *call) {
    char msg[200];
    snprintf(msg, sizeof msg, "%s is not supported by this FMU", call);
    log_message(c, fmi2Error, "logStatusError", msg);
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStatus");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (s != fmi2LastSuccessfulTime) return unsupported(c, "fmi2GetRealStatus of this kind");
    *value = ((Component *)c)->last_time;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (s != fmi2Terminated) return unsupported(c, "fmi2GetBooleanStatus of this kind");
    *value = ((Component *)c)->terminated ? fmi2True : fmi2False;
    return fmi2OK;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

/* ------------------------------------------------------------------ state */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Component *k = c;
    int g = py.GILEnsure();
    fmi2Status status = fmi2OK;
    PyObject *f = py.GetAttrString(k->slave, "_get_fmu_state");
    PyObject *s = f ? py.CallObjArgs(f, NULL) : NULL;
    if (!s) {
        log_error(k, "fmi2GetFMUstate");
        status = fmi2Error;
    } else {
        xdecref((PyObject *)*state);   /* FMI: a given state is overwritten */
        *state = s;
    }
    xdecref(f);
    drain_log(k);
    py.GILRelease(g);
    return status;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Component *k = c;
    if (!state) return unsupported(c, "fmi2SetFMUstate of a null state");
    int g = py.GILEnsure();
    py.IncRef(state);
    py.GILRelease(g);
    return call_slave(k, "fmi2SetFMUstate", "_set_fmu_state", state, NULL, NULL);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Component *k = c;
    if (!state || !*state) return fmi2OK;
    int g = py.GILEnsure();
    if (k->serialized_state == *state) {
        xdecref(k->serialized);
        k->serialized = NULL;
        k->serialized_state = NULL;
    }
    py.DecRef(*state);
    *state = NULL;
    py.GILRelease(g);
    return fmi2OK;
}

/* The serialized bytes of state, kept for the size and the copy calls that follow. GIL held. */
static PyObject *serialize(Component *k, fmi2FMUstate state) {
    if (k->serialized && k->serialized_state == state) return k->serialized;
    PyObject *b = py.CallMethod(k->slave, "_fmu_state_to_bytes", "(O)", state);
    if (!b) return NULL;
    xdecref(k->serialized);
    k->serialized = b;
    k->serialized_state = state;
    return b;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    Component *k = c;
    int g = py.GILEnsure();
    PyObject *b = serialize(k, state);
    char *p; ssize_t n = 0;
    fmi2Status status = (b && py.BytesAsStringAndSize(b, &p, &n) == 0) ? fmi2OK : fmi2Error;
    if (status == fmi2OK) *size = (size_t)n;
    else log_error(k, "fmi2SerializedFMUstateSize");
    drain_log(k);
    py.GILRelease(g);
    return status;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte out[],
                                 size_t size) {
    Component *k = c;
    int g = py.GILEnsure();
    PyObject *b = serialize(k, state);
    char *p; ssize_t n = 0;
    fmi2Status status = fmi2Error;
    if (!b || py.BytesAsStringAndSize(b, &p, &n) != 0) log_error(k, "fmi2SerializeFMUstate");
    else if ((size_t)n > size) log_message(k, fmi2Error, "logStatusError",
                                           "fmi2SerializeFMUstate: the buffer is too small");
    else { memcpy(out, p, (size_t)n); status = fmi2OK; }
    drain_log(k);
    py.GILRelease(g);
    return status;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte in[], size_t size,
                                   fmi2FMUstate *state) {
    Component *k = c;
    int g = py.GILEnsure();
    fmi2Status status = fmi2Error;
    PyObject *b = py.BytesFromStringAndSize(in, (ssize_t)size);
    PyObject *s = b ? py.CallMethod(k->slave, "_fmu_state_from_bytes", "(O)", b) : NULL;
    if (!s) log_error(k, "fmi2DeSerializeFMUstate");
    else { xdecref((PyObject *)*state); *state = s; status = fmi2OK; }
    xdecref(b);
    drain_log(k);
    py.GILRelease(g);
    return status;
}
