/* The FMI 3.0 co-simulation binary of robocosim's Python FMUs.
 *
 * The same Python side as the FMI 2.0 binary (fmi2.c, python_embed.h): no link-time Python, the
 * host's interpreter or one started here and never finalized, the FMU's code loaded by loader.py
 * from its resources under private module names. The slave object is the same pythonfmu slave
 * class as in the FMI 2.0 FMU, so both versions compute the same numbers; this file maps the
 * FMI 3.0 calls onto it:
 *
 *  - fmi3InstantiateCoSimulation checks the instantiation token (derived from the FMU's content at
 *    build time) and refuses model exchange and scheduled execution;
 *  - fmi3EnterInitializationMode carries the experiment (setup_experiment, then
 *    enter_initialization_mode);
 *  - Float64 <-> get_real/set_real, Int32 and Int64 <-> get_integer/set_integer, Boolean and
 *    String likewise; scalar variables only (nValues must equal nValueReferences); every other
 *    type is refused with a logged error;
 *  - fmi3DoStep: a do_step that returns False becomes fmi3Discard with terminateSimulation set; no
 *    callback raises into the host, a Python exception becomes fmi3Error with its traceback logged;
 *  - the FMU state is the slave's complete state (a Python object), serialized by the slave.
 *
 * Built by orchestration/fmi/build.py with the FMI 3.0 headers of FMPy's c-code folder.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#include "fmi3Functions.h"

#include ROBOCOSIM_CONFIG

#include "python_embed.h"

/* ------------------------------------------------------------------ the instance */
typedef struct {
    fmi3ValueReference *vrs;
    size_t n, cap;
    PyObject *list;          /* the same references as a Python list, reused while they repeat */
} VrCache;

typedef struct {
    char *name;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
    int logging_on;
    PyObject *factory, *slave, *log_queue, *get_real, *set_real, *do_step;
    VrCache get_cache, set_cache;
    PyObject *strings;       /* keeps the last fmi3GetString values alive */
    PyObject *serialized;    /* bytes of serialized_state */
    void *serialized_state;
    int terminated;
    double last_time;
} Instance;

/* The message goes to the host's logger as it is (FMI 3.0's logger takes no format). */
static void log_message(Instance *c, fmi3Status status, const char *category, const char *msg) {
    if (!c->logger || !(c->logging_on || status != fmi3OK)) return;
    c->logger(c->env, status, category, msg);
}

static void log_error(Instance *c, const char *call) {
    char buf[16384], msg[16500];
    exception_text(buf, sizeof buf);
    snprintf(msg, sizeof msg, "%s: %s", call, buf);
    log_message(c, fmi3Error, "logStatusError", msg);
}

/* Forward the slave's queued log messages (pythonfmu LogMsg: status, category, msg); pythonfmu's
 * status numbers are FMI 2.0's, which FMI 3.0 keeps (OK .. Fatal; FMI 2.0's Pending is not
 * used). */
static void drain_log(Instance *c) {
    if (!c->log_queue) return;
    ssize_t size = py.ListSize(c->log_queue);
    if (size <= 0) { if (size < 0) py.ErrClear(); return; }
    for (ssize_t i = 0; i < size; ++i) {
        PyObject *m = py.ListGetItem(c->log_queue, i);   /* borrowed */
        PyObject *st = py.GetAttrString(m, "status");
        PyObject *cat = py.GetAttrString(m, "category");
        PyObject *text = py.GetAttrString(m, "msg");
        long status = st ? py.LongAsLong(st) : fmi3OK;
        const char *cs = cat ? py.UnicodeAsUTF8(cat) : NULL;
        const char *ms = text ? py.UnicodeAsUTF8(text) : NULL;
        if (py.ErrOccurred()) py.ErrClear();
        if (status < fmi3OK || status > fmi3Fatal) status = fmi3Error;
        log_message(c, (fmi3Status)status, cs ? cs : "logAll", ms ? ms : "(unreadable message)");
        xdecref(st); xdecref(cat); xdecref(text);
    }
    py.ListSetSlice(c->log_queue, 0, size, NULL);
}

static void drop_slave(Instance *c) {
    xdecref(c->slave); xdecref(c->log_queue);
    xdecref(c->get_real); xdecref(c->set_real); xdecref(c->do_step);
    c->slave = c->log_queue = c->get_real = c->set_real = c->do_step = NULL;
}

/* (Re)create the slave from the factory. GIL held. */
static int make_slave(Instance *c) {
    drop_slave(c);
    c->slave = py.CallObjArgs(c->factory, NULL);
    if (!c->slave) { log_error(c, "fmi3InstantiateCoSimulation"); return 0; }
    c->log_queue = py.GetAttrString(c->slave, "log_queue");
    c->get_real = py.GetAttrString(c->slave, "get_real");
    c->set_real = py.GetAttrString(c->slave, "set_real");
    c->do_step = py.GetAttrString(c->slave, "do_step");
    if (!c->log_queue || !c->get_real || !c->set_real || !c->do_step) {
        log_error(c, "fmi3InstantiateCoSimulation");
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

static void free_instance(Instance *c) {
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

static Instance *new_instance(fmi3String instanceName, fmi3InstanceEnvironment env,
                              fmi3LogMessageCallback logger, fmi3Boolean loggingOn) {
    Instance *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->name = strdup(instanceName ? instanceName : "");
    c->env = env;
    c->logger = logger;
    c->logging_on = loggingOn;
    return c;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    Instance *c = new_instance(instanceName, instanceEnvironment, logMessage, loggingOn);
    if (!c) return NULL;
    char err[2048];
    if (eventModeUsed) {
        log_message(c, fmi3Error, "logStatusError",
                    "eventModeUsed: this FMU has no event mode (hasEventMode is false)");
        free_instance(c); return NULL;
    }
    if (!instantiationToken || strcmp(instantiationToken, ROBOCOSIM_GUID) != 0) {
        snprintf(err, sizeof err, "instantiationToken %s does not match this binary's %s (the "
                 "model description belongs to another build)",
                 instantiationToken ? instantiationToken : "(null)", ROBOCOSIM_GUID);
        log_message(c, fmi3Error, "logStatusError", err);
        free_instance(c); return NULL;
    }
    if (!resourcePath) {
        log_message(c, fmi3Error, "logStatusError", "resourcePath is missing");
        free_instance(c); return NULL;
    }
    pthread_mutex_lock(&init_lock);
    int ready = ensure_python(err, sizeof err);
    pthread_mutex_unlock(&init_lock);
    if (!ready) {
        log_message(c, fmi3Error, "logStatusError", err);
        free_instance(c); return NULL;
    }
    int g = py.GILEnsure();
    int ok = 0;
    PyObject *inst = py.GetAttrString(loader, "instantiate");
    PyObject *uri = py.UnicodeFromString(resourcePath);
    PyObject *name = py.UnicodeFromString(c->name);
    PyObject *model = py.UnicodeFromString(ROBOCOSIM_MODEL_IDENTIFIER);
    PyObject *vis = py.BoolFromLong(visible);
    if (inst && uri && name && model && vis)
        c->factory = py.CallObjArgs(inst, uri, name, model, vis, NULL);
    if (!c->factory) log_error(c, "fmi3InstantiateCoSimulation: loading the FMU's Python code");
    else ok = make_slave(c);
    xdecref(inst); xdecref(uri); xdecref(name); xdecref(model); xdecref(vis);
    py.GILRelease(g);
    if (!ok) { free_instance(c); return NULL; }
    return c;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "this FMU supports co-simulation only (fmi3InstantiateCoSimulation)");
    (void)instanceName;
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn; (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "this FMU supports co-simulation only (fmi3InstantiateCoSimulation)");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) { free_instance((Instance *)c); }

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories; (void)categories;
    ((Instance *)c)->logging_on = loggingOn;
    return fmi3OK;
}

/* Call a method of the slave with Python arguments (stolen), drop the result. */
static fmi3Status call_slave(Instance *c, const char *call, const char *method, PyObject *a,
                             PyObject *b, PyObject *d) {
    int g = py.GILEnsure();
    fmi3Status status = fmi3OK;
    PyObject *f = py.GetAttrString(c->slave, method);
    PyObject *r = f ? py.CallObjArgs(f, a, b, d, NULL) : NULL;
    if (!r) { log_error(c, call); status = fmi3Error; }
    xdecref(r); xdecref(f); xdecref(a); xdecref(b); xdecref(d);
    drain_log(c);
    py.GILRelease(g);
    return status;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Instance *k = c;
    int g = py.GILEnsure();
    PyObject *start = py.FloatFromDouble(startTime);
    if (!stopTimeDefined) py.IncRef(py.None);
    PyObject *stop = stopTimeDefined ? py.FloatFromDouble(stopTime) : py.None;
    if (!toleranceDefined) py.IncRef(py.None);
    PyObject *tol = toleranceDefined ? py.FloatFromDouble(tolerance) : py.None;
    k->last_time = startTime;
    py.GILRelease(g);
    fmi3Status s = call_slave(k, "fmi3EnterInitializationMode", "setup_experiment", start, stop,
                              tol);
    if (s != fmi3OK) return s;
    return call_slave(k, "fmi3EnterInitializationMode", "enter_initialization_mode", NULL, NULL,
                      NULL);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    return call_slave(c, "fmi3ExitInitializationMode", "exit_initialization_mode", NULL, NULL,
                      NULL);
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    return call_slave(c, "fmi3Terminate", "terminate", NULL, NULL, NULL);
}

fmi3Status fmi3Reset(fmi3Instance c) {
    Instance *k = c;
    int g = py.GILEnsure();
    int ok = make_slave(k);
    py.GILRelease(g);
    return ok ? fmi3OK : fmi3Error;
}

fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    (void)c;   /* only with eventModeUsed, which this FMU refuses: nothing to do */
    return fmi3OK;
}

/* ------------------------------------------------------------------ variables */
static PyObject *new_vr_list(const fmi3ValueReference vr[], size_t n) {
    PyObject *list = py.ListNew((ssize_t)n);
    if (!list) return NULL;
    for (size_t i = 0; i < n; ++i) {
        PyObject *v = py.LongFromLong((long)vr[i]);
        if (!v) { py.DecRef(list); return NULL; }
        py.ListSetItem(list, (ssize_t)i, v);
    }
    return list;
}

static PyObject *vr_list(VrCache *k, const fmi3ValueReference vr[], size_t n) {
    if (!(k->list && k->n == n && memcmp(k->vrs, vr, n * sizeof *vr) == 0)) {
        PyObject *list = new_vr_list(vr, n);
        if (!list) return NULL;
        if (n > k->cap) {
            fmi3ValueReference *p = realloc(k->vrs, n * sizeof *vr);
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

enum { T_FLOAT64, T_INT32, T_INT64, T_BOOLEAN, T_STRING };
static const char *getters[] = {"get_real", "get_integer", "get_integer", "get_boolean",
                                "get_string"};
static const char *setters[] = {"set_real", "set_integer", "set_integer", "set_boolean",
                                "set_string"};

/* Scalars only: one value per reference. */
static int scalar_count(Instance *c, const char *call, size_t nvr, size_t nvalues) {
    if (nvr == nvalues) return 1;
    char msg[256];
    snprintf(msg, sizeof msg, "%s: %zu values for %zu value references (this FMU has scalar "
             "variables only)", call, nvalues, nvr);
    log_message(c, fmi3Error, "logStatusError", msg);
    return 0;
}

static fmi3Status get_values(Instance *c, const char *call, int type,
                             const fmi3ValueReference vr[], size_t n, void *out, size_t nv) {
    if (!scalar_count(c, call, n, nv)) return fmi3Error;
    if (n == 0) return fmi3OK;
    int g = py.GILEnsure();
    fmi3Status status = fmi3Error;
    PyObject *vrs = NULL, *f = NULL, *r = NULL, *list = NULL;
    if (type == T_FLOAT64) {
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
        log_message(c, fmi3Error, "logStatusError", msg);
        goto done;
    }
    for (size_t i = 0; i < n; ++i) {
        PyObject *item = py.ListGetItem(list, (ssize_t)i);
        switch (type) {
        case T_FLOAT64: ((fmi3Float64 *)out)[i] = py.FloatAsDouble(item); break;
        case T_INT32: ((fmi3Int32 *)out)[i] = (fmi3Int32)py.LongAsLong(item); break;
        case T_INT64: ((fmi3Int64 *)out)[i] = (fmi3Int64)py.LongAsLong(item); break;
        case T_BOOLEAN: ((fmi3Boolean *)out)[i] = py.IsTrue(item) > 0; break;
        case T_STRING: ((fmi3String *)out)[i] = py.UnicodeAsUTF8(item); break;
        }
        if (py.ErrOccurred()) { log_error(c, call); goto done; }
    }
    if (type == T_STRING) {   /* the strings stay valid until the next fmi3GetString */
        xdecref(c->strings);
        c->strings = list;
        list = NULL;
    }
    status = fmi3OK;
done:
    xdecref(list); xdecref(r); xdecref(f); xdecref(vrs);
    drain_log(c);
    py.GILRelease(g);
    return status;
}

static fmi3Status set_values(Instance *c, const char *call, int type,
                             const fmi3ValueReference vr[], size_t n, const void *in,
                             size_t nv) {
    if (!scalar_count(c, call, n, nv)) return fmi3Error;
    if (n == 0) return fmi3OK;
    int g = py.GILEnsure();
    fmi3Status status = fmi3Error;
    PyObject *vrs = NULL, *f = NULL, *r = NULL, *values = py.ListNew((ssize_t)n);
    if (type == T_FLOAT64) {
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
        case T_FLOAT64: v = py.FloatFromDouble(((const fmi3Float64 *)in)[i]); break;
        case T_INT32: v = py.LongFromLong(((const fmi3Int32 *)in)[i]); break;
        case T_INT64: v = py.LongFromLong((long)((const fmi3Int64 *)in)[i]); break;
        case T_BOOLEAN: v = py.BoolFromLong(((const fmi3Boolean *)in)[i]); break;
        case T_STRING: {
            const char *s = ((const fmi3String *)in)[i];
            v = py.UnicodeFromString(s ? s : "");
            break;
        }
        }
        if (!v) { log_error(c, call); goto done; }
        py.ListSetItem(values, (ssize_t)i, v);
    }
    r = py.CallObjArgs(f, vrs, values, NULL);
    if (!r) { log_error(c, call); goto done; }
    status = fmi3OK;
done:
    xdecref(r); xdecref(f); xdecref(vrs); xdecref(values);
    drain_log(c);
    py.GILRelease(g);
    return status;
}

#define GETSET(Type, ctype, code)                                                             \
    fmi3Status fmi3Get##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t n,         \
                             ctype v[], size_t nv) {                                          \
        return get_values(c, "fmi3Get" #Type, code, vr, n, v, nv);                            \
    }                                                                                         \
    fmi3Status fmi3Set##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t n,         \
                             const ctype v[], size_t nv) {                                    \
        return set_values(c, "fmi3Set" #Type, code, vr, n, v, nv);                            \
    }
GETSET(Float64, fmi3Float64, T_FLOAT64)
GETSET(Int32, fmi3Int32, T_INT32)
GETSET(Int64, fmi3Int64, T_INT64)
GETSET(Boolean, fmi3Boolean, T_BOOLEAN)
GETSET(String, fmi3String, T_STRING)
#undef GETSET

static fmi3Status unsupported(fmi3Instance c, const char *call) {
    char msg[200];
    snprintf(msg, sizeof msg, "%s is not supported by this FMU", call);
    if (c) log_message(c, fmi3Error, "logStatusError", msg);
    return fmi3Error;
}

/* types this FMU has no variable of */
#define NOTYPE(Type, ctype)                                                                   \
    fmi3Status fmi3Get##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t n,         \
                             ctype v[], size_t nv) {                                          \
        (void)vr; (void)v; (void)nv;                                                          \
        return n ? unsupported(c, "fmi3Get" #Type " (no variable has this type)") : fmi3OK;   \
    }                                                                                         \
    fmi3Status fmi3Set##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t n,         \
                             const ctype v[], size_t nv) {                                    \
        (void)vr; (void)v; (void)nv;                                                          \
        return n ? unsupported(c, "fmi3Set" #Type " (no variable has this type)") : fmi3OK;   \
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
    return n ? unsupported(c, "fmi3GetBinary (no variable has this type)") : fmi3OK;
}
fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                         const size_t sizes[], const fmi3Binary v[], size_t nv) {
    (void)vr; (void)sizes; (void)v; (void)nv;
    return n ? unsupported(c, "fmi3SetBinary (no variable has this type)") : fmi3OK;
}
fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                        fmi3Clock v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "fmi3GetClock (this FMU has no clocks)") : fmi3OK;
}
fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                        const fmi3Clock v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "fmi3SetClock (this FMU has no clocks)") : fmi3OK;
}

/* ------------------------------------------------------------------ stepping */
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    Instance *k = c;
    int g = py.GILEnsure();
    fmi3Status status = fmi3Error;
    PyObject *pt = py.FloatFromDouble(t), *ph = py.FloatFromDouble(h);
    PyObject *r = (pt && ph) ? py.CallObjArgs(k->do_step, pt, ph, NULL) : NULL;
    if (!r) {
        log_error(k, "fmi3DoStep");
    } else {
        int ok = py.IsTrue(r);
        if (ok > 0) {
            k->last_time = t + h;
            status = fmi3OK;
        } else if (ok == 0) {
            k->terminated = 1;
            status = fmi3Discard;
        } else {
            log_error(k, "fmi3DoStep");
        }
    }
    xdecref(r); xdecref(pt); xdecref(ph);
    drain_log(k);
    py.GILRelease(g);
    if (eventHandlingNeeded) *eventHandlingNeeded = false;
    if (terminateSimulation) *terminateSimulation = status == fmi3Discard;
    if (earlyReturn) *earlyReturn = false;
    if (lastSuccessfulTime) *lastSuccessfulTime = k->last_time;
    return status;
}

/* ------------------------------------------------------------------ state */
fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *state) {
    Instance *k = c;
    int g = py.GILEnsure();
    fmi3Status status = fmi3OK;
    PyObject *f = py.GetAttrString(k->slave, "_get_fmu_state");
    PyObject *s = f ? py.CallObjArgs(f, NULL) : NULL;
    if (!s) {
        log_error(k, "fmi3GetFMUState");
        status = fmi3Error;
    } else {
        xdecref((PyObject *)*state);   /* FMI: a given state is overwritten */
        *state = s;
    }
    xdecref(f);
    drain_log(k);
    py.GILRelease(g);
    return status;
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState state) {
    Instance *k = c;
    if (!state) return unsupported(c, "fmi3SetFMUState of a null state");
    int g = py.GILEnsure();
    py.IncRef(state);
    py.GILRelease(g);
    return call_slave(k, "fmi3SetFMUState", "_set_fmu_state", state, NULL, NULL);
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *state) {
    Instance *k = c;
    if (!state || !*state) return fmi3OK;
    int g = py.GILEnsure();
    if (k->serialized_state == *state) {
        xdecref(k->serialized);
        k->serialized = NULL;
        k->serialized_state = NULL;
    }
    py.DecRef(*state);
    *state = NULL;
    py.GILRelease(g);
    return fmi3OK;
}

static PyObject *serialize(Instance *k, fmi3FMUState state) {
    if (k->serialized && k->serialized_state == state) return k->serialized;
    PyObject *b = py.CallMethod(k->slave, "_fmu_state_to_bytes", "(O)", state);
    if (!b) return NULL;
    xdecref(k->serialized);
    k->serialized = b;
    k->serialized_state = state;
    return b;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState state, size_t *size) {
    Instance *k = c;
    int g = py.GILEnsure();
    PyObject *b = serialize(k, state);
    char *p; ssize_t n = 0;
    fmi3Status status = (b && py.BytesAsStringAndSize(b, &p, &n) == 0) ? fmi3OK : fmi3Error;
    if (status == fmi3OK) *size = (size_t)n;
    else log_error(k, "fmi3SerializedFMUStateSize");
    drain_log(k);
    py.GILRelease(g);
    return status;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState state, fmi3Byte out[],
                                 size_t size) {
    Instance *k = c;
    int g = py.GILEnsure();
    PyObject *b = serialize(k, state);
    char *p; ssize_t n = 0;
    fmi3Status status = fmi3Error;
    if (!b || py.BytesAsStringAndSize(b, &p, &n) != 0) log_error(k, "fmi3SerializeFMUState");
    else if ((size_t)n > size) log_message(k, fmi3Error, "logStatusError",
                                           "fmi3SerializeFMUState: the buffer is too small");
    else { memcpy(out, p, (size_t)n); status = fmi3OK; }
    drain_log(k);
    py.GILRelease(g);
    return status;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte in[], size_t size,
                                   fmi3FMUState *state) {
    Instance *k = c;
    int g = py.GILEnsure();
    fmi3Status status = fmi3Error;
    PyObject *b = py.BytesFromStringAndSize((const char *)in, (ssize_t)size);
    PyObject *s = b ? py.CallMethod(k->slave, "_fmu_state_from_bytes", "(O)", b) : NULL;
    if (!s) log_error(k, "fmi3DeserializeFMUState");
    else { xdecref((PyObject *)*state); *state = s; status = fmi3OK; }
    xdecref(b);
    drain_log(k);
    py.GILRelease(g);
    return status;
}

/* ------------------------------------------------------------------ not offered */
fmi3Status fmi3EnterEventMode(fmi3Instance c) { return unsupported(c, "fmi3EnterEventMode"); }
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr,
                                               size_t *n) {
    (void)vr; (void)n;
    return unsupported(c, "fmi3GetNumberOfVariableDependencies (see the model description)");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return unsupported(c, "fmi3GetVariableDependencies (see the model description)");
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                        const fmi3ValueReference k[], size_t nk,
                                        const fmi3Float64 seed[], size_t ns,
                                        fmi3Float64 sens[], size_t nsens) {
    (void)u; (void)nu; (void)k; (void)nk; (void)seed; (void)ns; (void)sens; (void)nsens;
    return unsupported(c, "fmi3GetDirectionalDerivative");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk,
                                    const fmi3Float64 seed[], size_t ns, fmi3Float64 sens[],
                                    size_t nsens) {
    (void)u; (void)nu; (void)k; (void)nk; (void)seed; (void)ns; (void)sens; (void)nsens;
    return unsupported(c, "fmi3GetAdjointDerivative");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterConfigurationMode (no structural parameters)");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3ExitConfigurationMode (no structural parameters)");
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)intervals; (void)q;
    return unsupported(c, "fmi3GetIntervalDecimal (no clocks)");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions; (void)q;
    return unsupported(c, "fmi3GetIntervalFraction (no clocks)");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                               fmi3Float64 shifts[]) {
    (void)vr; (void)n; (void)shifts;
    return unsupported(c, "fmi3GetShiftDecimal (no clocks)");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions;
    return unsupported(c, "fmi3GetShiftFraction (no clocks)");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                  const fmi3Float64 intervals[]) {
    (void)vr; (void)n; (void)intervals;
    return unsupported(c, "fmi3SetIntervalDecimal (no clocks)");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions;
    return unsupported(c, "fmi3SetIntervalFraction (no clocks)");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                               const fmi3Float64 shifts[]) {
    (void)vr; (void)n; (void)shifts;
    return unsupported(c, "fmi3SetShiftDecimal (no clocks)");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions;
    return unsupported(c, "fmi3SetShiftFraction (no clocks)");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    return unsupported(c, "fmi3EvaluateDiscreteStates (no event mode)");
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *a, fmi3Boolean *b,
                                    fmi3Boolean *d, fmi3Boolean *e, fmi3Boolean *f,
                                    fmi3Float64 *t) {
    (void)a; (void)b; (void)d; (void)e; (void)f; (void)t;
    return unsupported(c, "fmi3UpdateDiscreteStates (no event mode)");
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                    const fmi3Int32 orders[], fmi3Float64 v[], size_t nv) {
    (void)vr; (void)n; (void)orders; (void)v; (void)nv;
    return unsupported(c, "fmi3GetOutputDerivatives");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clock,
                                      fmi3Float64 activationTime) {
    (void)clock; (void)activationTime;
    return unsupported(c, "fmi3ActivateModelPartition (co-simulation only)");
}
/* model exchange: never instantiated (fmi3InstantiateModelExchange refuses) */
#define ME0(name) fmi3Status name(fmi3Instance c) { return unsupported(c, #name); }
ME0(fmi3EnterContinuousTimeMode)
#undef ME0
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSet, fmi3Boolean *event,
                                       fmi3Boolean *term) {
    (void)noSet; (void)event; (void)term;
    return unsupported(c, "fmi3CompletedIntegratorStep");
}
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    (void)time;
    return unsupported(c, "fmi3SetTime");
}
#define MEARRAY(name, qual)                                                                   \
    fmi3Status name(fmi3Instance c, qual fmi3Float64 x[], size_t n) {                         \
        (void)x; (void)n;                                                                     \
        return unsupported(c, #name);                                                         \
    }
MEARRAY(fmi3SetContinuousStates, const)
MEARRAY(fmi3GetContinuousStateDerivatives, )
MEARRAY(fmi3GetEventIndicators, )
MEARRAY(fmi3GetContinuousStates, )
MEARRAY(fmi3GetNominalsOfContinuousStates, )
#undef MEARRAY
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    (void)n;
    return unsupported(c, "fmi3GetNumberOfEventIndicators");
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    (void)n;
    return unsupported(c, "fmi3GetNumberOfContinuousStates");
}
