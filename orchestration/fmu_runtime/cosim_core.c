/* The version-independent core of robocosim's FMU binaries (see core.h); fmi2.c and fmi3.c map
 * the FMI 2.0 and 3.0 functions onto it.
 *
 * It runs the FMU's Python slave class (a pythonfmu Fmi2Slave) in the host's interpreter if the
 * host process has one, else in an interpreter it starts itself:
 *
 *  - No link-time dependency on Python: every Python C-API function is looked up at the first
 *    instantiation, in the process (a Python host) or in libpython, which this binary then loads
 *    with RTLD_GLOBAL (the path recorded at build time, then the soname). A process without Python
 *    can load the binary and gets a clear message if no libpython 3.x of the build's version is
 *    found.
 *  - An interpreter started here gets the recorded installation prefix as its home (or one derived
 *    from libpython's location, or PYTHONHOME), installs no signal handlers, and is never
 *    finalized: the process may call the FMU again until it exits, and nothing runs at exit.
 *  - The FMU's code is loaded by loader.py (compiled into this binary as ROBOCOSIM_LOADER) from
 *    the FMU's resources/, under module names private to its content.
 *  - No callback raises into the host: a Python exception becomes Error with its traceback
 *    logged; a do_step that returns False becomes Discard and marks the instance terminated, as
 *    pythonfmu defines it.
 *  - A slave that offers IO arrays (ModelSlave._robocosim_io: its real inputs and outputs as
 *    arrays of doubles, and a flag saying whether the outputs are current) has every get and set
 *    of only those variables served here, without entering Python; stale outputs are computed
 *    by one call (_current_outputs), and a step returns the new outputs: the core stores the
 *    outputs the slave gives it, in both cases the same way (take_outputs).
 *    Every other variable, and a slave without the arrays, goes through the slave's methods.
 *  - Messages the slave logs with status OK reach the host's logger only with logging on;
 *    warnings and errors always do.
 *  - Every call is checked before it reaches Python (core_begin): the instance pointer against the
 *    live instances of this binary (NULL, freed or foreign pointers are never dereferenced), the
 *    instance's state against the function's allowed states, and a step's start against the
 *    instance's time. A refused call returns Error with one logged line and changes nothing.
 *  - An FMU state carries the slave's state, the instance's state and time, and its own
 *    serialization once made: nothing is cached by address. The terminated flag (a step that
 *    returned Discard) is the instance's, kept until a reset.
 *
 * Built by orchestration/fmi/build.py (compile_binary) with an adapter:
 *   gcc -shared -fPIC -O2 -fvisibility=hidden -I<FMI headers> -DROBOCOSIM_CONFIG=<header>
 *       fmi2.c cosim_core.c
 * where the header defines ROBOCOSIM_GUID (the GUID or instantiation token),
 * ROBOCOSIM_MODEL_IDENTIFIER, ROBOCOSIM_PY_VERSION ("3.11"), ROBOCOSIM_LIBPYTHON (path),
 * ROBOCOSIM_LIBPYTHON_SONAME, ROBOCOSIM_PYTHON_HOME and ROBOCOSIM_LOADER (the loader's source).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#include "core.h"

#include ROBOCOSIM_CONFIG

#include "python_embed.h"

/* ------------------------------------------------------------------ the instance */
typedef struct {
    unsigned int *vrs;
    size_t n, cap;
    PyObject *list;          /* the same references as a Python list, reused while they repeat */
} VrCache;

/* The slave's real inputs and outputs as arrays of doubles the core reads and writes itself
 * (ModelSlave._robocosim_io, see slave.py): a get or set of only those variables never enters
 * Python, except to compute stale outputs once (the slave's _current_outputs). The arrays are the
 * slave's own (array.array), kept alive and unresizable by the memoryviews in keep. */
typedef struct {
    int on;
    unsigned in0, n_in, out0, n_out;  /* value references in0.. and out0.., each contiguous */
    double *in, *out;
    int *fresh;                       /* out holds the current outputs (the slave clears it) */
    int feedthrough;                  /* a set of inputs makes the outputs stale */
    PyObject *keep, *fill;
} FastIO;

struct Instance {
    Instance *next;          /* the live instances of this binary (registry below) */
    char *name;
    LogSink sink;
    int logging_on;
    unsigned state;          /* one ST_* bit */
    const char *call;        /* the FMI function being served, named in messages */
    const char *failed_in;   /* the call that put the instance into ST_ERROR or ST_FATAL */
    PyObject *factory, *slave, *log_queue, *get_real, *set_real, *do_step;
    VrCache get_cache, set_cache;
    FastIO io;
    PyObject *strings;       /* keeps the last string values read alive */
    int terminated;
    double time;
};

/* ------------------------------------------------------------------ registry */
static pthread_mutex_t registry_lock = PTHREAD_MUTEX_INITIALIZER;
static Instance *live = NULL;

static void register_instance(Instance *S) {
    pthread_mutex_lock(&registry_lock);
    S->next = live;
    live = S;
    pthread_mutex_unlock(&registry_lock);
}

/* Whether p is a live instance; with unlink, it is taken out of the registry. Only addresses
 * are compared: p is never dereferenced unless found. */
static int find_instance(const void *p, int unlink) {
    int found = 0;
    pthread_mutex_lock(&registry_lock);
    for (Instance **q = &live; *q; q = &(*q)->next) {
        if (*q == p) {
            found = 1;
            if (unlink) *q = (*q)->next;
            break;
        }
    }
    pthread_mutex_unlock(&registry_lock);
    return found;
}

/* ------------------------------------------------------------------ logging, the error path */
static void log_message(const Instance *S, CoreStatus status, const char *category,
                        const char *msg) {
    if (S->logging_on || status != CORE_OK) adapter_log(&S->sink, status, category, msg);
}

CoreStatus core_fail(Instance *S, const char *msg) {
    size_t n = strlen(S->call) + strlen(msg) + 3;
    char *text = malloc(n);
    if (!text) return CORE_ERROR;
    snprintf(text, n, "%s: %s", S->call, msg);
    log_message(S, CORE_ERROR, "logStatusError", text);
    free(text);
    return CORE_ERROR;
}

CoreStatus core_unsupported(Instance *S, const char *what) {
    char msg[300];
    snprintf(msg, sizeof msg, "%s is not supported by this FMU", what);
    log_message(S, CORE_ERROR, "logStatusError", msg);
    return CORE_ERROR;
}

/* The pending Python exception, logged with the call's name and cleared. GIL held. */
static CoreStatus fail_python(Instance *S) {
    char buf[16384];
    return core_fail(S, exception_text(buf, sizeof buf));
}

/* The model's state is unknown after this failure: only a state restore, a reset or freeing
 * help (ST_ERROR), or, without a slave, freeing alone (ST_FATAL). */
static CoreStatus broken(Instance *S, unsigned state, CoreStatus status) {
    S->state = state;
    S->failed_in = S->call;
    return status;
}

/* Forward the slave's queued log messages (pythonfmu LogMsg: status, category, msg); pythonfmu's
 * status numbers are FMI 2.0's, which FMI 3.0 keeps (OK .. Fatal). GIL held. */
static void drain_log(Instance *S) {
    if (!S->log_queue) return;
    ssize_t size = py.ListSize(S->log_queue);
    if (size <= 0) { if (size < 0) py.ErrClear(); return; }
    for (ssize_t i = 0; i < size; ++i) {
        PyObject *m = py.ListGetItem(S->log_queue, i);   /* borrowed */
        PyObject *st = py.GetAttrString(m, "status");
        PyObject *cat = py.GetAttrString(m, "category");
        PyObject *text = py.GetAttrString(m, "msg");
        long status = st ? py.LongAsLong(st) : CORE_OK;
        const char *cs = cat ? py.UnicodeAsUTF8(cat) : NULL;
        const char *ms = text ? py.UnicodeAsUTF8(text) : NULL;
        if (py.ErrOccurred()) py.ErrClear();
        if (status < CORE_OK || status > CORE_FATAL) status = CORE_ERROR;
        log_message(S, (CoreStatus)status, cs ? cs : "logAll", ms ? ms : "(unreadable message)");
        xdecref(st); xdecref(cat); xdecref(text);
    }
    py.ListSetSlice(S->log_queue, 0, size, NULL);
}

/* ------------------------------------------------------------------ the guard */
static const char *state_phrase(unsigned state) {
    switch (state) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INIT: return "in initialization mode";
    case ST_STEP: return "in step mode";
    case ST_TERMINATED: return "terminated";
    case ST_ERROR: return "in the error state";
    default: return "failed";
    }
}

static void refuse(Instance *S, unsigned allowed) {
    char msg[600];
    if (S->state == ST_FATAL) {
        snprintf(msg, sizeof msg, "the instance failed in %s and can only be freed "
                 "(%sFreeInstance)", S->failed_in, CORE_FMI);
        core_fail(S, msg);
        return;
    }
    int len = snprintf(msg, sizeof msg, "%s called out of order: the instance is %s", S->call,
                       state_phrase(S->state));
    if (S->state == ST_ERROR)
        len += snprintf(msg + len, sizeof msg - len, " after a failed %s", S->failed_in);
    len += snprintf(msg + len, sizeof msg - len, "; allowed only when it is ");
    int k = 0, count = __builtin_popcount(allowed & ST_ANY);
    for (unsigned bit = 1; bit & ST_ANY; bit <<= 1) {
        if (!(allowed & bit)) continue;
        const char *sep = k == 0 ? "" : (k == count - 1 ? " or " : ", ");
        len += snprintf(msg + len, sizeof msg - len, "%s%s", sep, state_phrase(bit));
        ++k;
    }
    log_message(S, CORE_ERROR, "logStatusError", msg);
}

Instance *core_begin(void *instance, const char *call, unsigned allowed) {
    if (!instance || !find_instance(instance, 0)) return NULL;
    Instance *S = instance;
    S->call = call;
    if (S->state & allowed) return S;
    refuse(S, allowed);
    return NULL;
}

/* ------------------------------------------------------------------ lifecycle */
static void drop_slave(Instance *S) {
    xdecref(S->slave); xdecref(S->log_queue);
    xdecref(S->get_real); xdecref(S->set_real); xdecref(S->do_step);
    xdecref(S->io.keep); xdecref(S->io.fill);
    S->slave = S->log_queue = S->get_real = S->set_real = S->do_step = NULL;
    memset(&S->io, 0, sizeof S->io);
}

/* An unsigned field of the slave's IO description, or -1 (exception pending). */
static long io_field(PyObject *io, ssize_t i) {
    PyObject *v = py.TupleGetItem(io, i);   /* borrowed */
    long x = v ? py.LongAsLong(v) : -1;
    return (x < 0 || x > 0x7fffffffL) ? -1 : x;
}

/* The slave's IO arrays (FastIO) if it offers them; 0 (logged) if its description is
 * malformed. A slave without _robocosim_io (a plain pythonfmu slave) is served through its
 * get/set methods alone. GIL held. */
static int take_io(Instance *S) {
    if (!py.HasAttrString(S->slave, "_robocosim_io")) return 1;
    PyObject *io = py.GetAttrString(S->slave, "_robocosim_io");
    FastIO f = {0};
    int ok = io && py.TupleSize(io) == 9;
    /* (in0, n_in, in address, out0, n_out, out address, feedthrough, fresh address, keep) */
    static const ssize_t at[5] = {0, 1, 3, 4, 6};
    long v[5] = {0};
    for (int i = 0; ok && i < 5; ++i) ok = (v[i] = io_field(io, at[i])) >= 0;
    if (ok) {
        f.in0 = (unsigned)v[0]; f.n_in = (unsigned)v[1];
        f.out0 = (unsigned)v[2]; f.n_out = (unsigned)v[3]; f.feedthrough = v[4] != 0;
        f.in = py.LongAsVoidPtr(py.TupleGetItem(io, 2));
        f.out = py.LongAsVoidPtr(py.TupleGetItem(io, 5));
        f.fresh = py.LongAsVoidPtr(py.TupleGetItem(io, 7));
        ok = !py.ErrOccurred() && f.in && f.out && f.fresh;
    }
    if (ok) {
        f.keep = py.TupleGetItem(io, 8);
        py.IncRef(f.keep);
        f.fill = py.GetAttrString(S->slave, "_current_outputs");
        ok = f.fill != NULL;
    }
    if (ok) {
        f.on = 1;
        S->io = f;
    } else {
        xdecref(f.keep);
        if (py.ErrOccurred()) fail_python(S);
        else core_fail(S, "the slave's _robocosim_io is malformed");
    }
    xdecref(io);
    return ok;
}

/* (Re)create the slave from the factory; 0 (logged) if that failed. GIL held. */
static int make_slave(Instance *S) {
    drop_slave(S);
    S->slave = py.CallObjArgs(S->factory, NULL);
    if (!S->slave) { fail_python(S); return 0; }
    S->log_queue = py.GetAttrString(S->slave, "log_queue");
    S->get_real = py.GetAttrString(S->slave, "get_real");
    S->set_real = py.GetAttrString(S->slave, "set_real");
    S->do_step = py.GetAttrString(S->slave, "do_step");
    if (!S->log_queue || !S->get_real || !S->set_real || !S->do_step) {
        fail_python(S);
        drop_slave(S);
        return 0;
    }
    if (!take_io(S)) { drop_slave(S); return 0; }
    S->terminated = 0;
    drain_log(S);
    return 1;
}

static void free_cache(VrCache *k) {
    free(k->vrs); xdecref(k->list);
    k->vrs = NULL; k->list = NULL; k->n = k->cap = 0;
}

/* Release what S holds, clear its pointers and free it (not registered any more). */
static void free_instance(Instance *S) {
    if (python_ready) {
        int g = py.GILEnsure();
        drop_slave(S);
        xdecref(S->factory); xdecref(S->strings);
        free_cache(&S->get_cache); free_cache(&S->set_cache);
        py.GILRelease(g);
    }
    S->factory = S->strings = NULL;
    free(S->name);
    S->name = NULL;
    S->sink.name = NULL;
    S->sink.logger = NULL;
    S->state = 0;
    free(S);
}

void core_free(void *instance) {
    if (instance && find_instance(instance, 1)) free_instance(instance);
}

/* The factory of the slave: the loader's instantiate for resource. GIL held; 0 if it failed. */
static int load_factory(Instance *S, const char *resource, int visible) {
    PyObject *inst = py.GetAttrString(loader, "instantiate");
    PyObject *uri = py.DecodeFSDefault(resource);   /* a path may hold any byte but NUL */
    PyObject *name = py.UnicodeFromString(S->name);
    PyObject *model = py.UnicodeFromString(ROBOCOSIM_MODEL_IDENTIFIER);
    PyObject *vis = py.BoolFromLong(visible);
    if (inst && uri && name && model && vis)
        S->factory = py.CallObjArgs(inst, uri, name, model, vis, NULL);
    xdecref(inst); xdecref(uri); xdecref(name); xdecref(model); xdecref(vis);
    if (!S->factory) {
        char buf[16384], msg[16500];
        snprintf(msg, sizeof msg, "loading the FMU's Python code: %s",
                 exception_text(buf, sizeof buf));
        core_fail(S, msg);
        return 0;
    }
    return 1;
}

/* Checks of the arguments, Python, the slave; 0 (logged) if one failed. */
static int start(Instance *S, const char *token_name, const char *token,
                 const char *resource_name, const char *resource, int visible) {
    char err[2048];
    if (!token || strcmp(token, ROBOCOSIM_GUID) != 0) {
        snprintf(err, sizeof err, "%s %s does not match this binary's %s (the model description "
                 "belongs to another build)", token_name, token ? token : "(null)",
                 ROBOCOSIM_GUID);
        log_message(S, CORE_ERROR, "logStatusError", err);
        return 0;
    }
    if (!resource) {
        snprintf(err, sizeof err, "%s is missing", resource_name);
        log_message(S, CORE_ERROR, "logStatusError", err);
        return 0;
    }
    pthread_mutex_lock(&init_lock);
    int ready = ensure_python(err, sizeof err);
    pthread_mutex_unlock(&init_lock);
    if (!ready) {
        log_message(S, CORE_ERROR, "logStatusError", err);
        return 0;
    }
    int g = py.GILEnsure();
    int ok = load_factory(S, resource, visible) && make_slave(S);
    py.GILRelease(g);
    return ok;
}

Instance *core_instantiate(const char *call, LogSink sink, int logging_on,
                           const char *token_name, const char *token, const char *resource_name,
                           const char *resource, int visible) {
    Instance *S = calloc(1, sizeof *S);
    if (!S) return NULL;
    S->name = strdup(sink.name ? sink.name : "");
    if (!S->name) { free(S); return NULL; }
    S->sink = sink;
    S->sink.name = S->name;
    S->logging_on = logging_on;
    S->call = call;
    if (!start(S, token_name, token, resource_name, resource, visible)) {
        free_instance(S);
        return NULL;
    }
    S->state = ST_INSTANTIATED;
    register_instance(S);
    return S;
}

CoreStatus core_set_logging(Instance *S, int on) {
    S->logging_on = on;
    return CORE_OK;
}

/* Call a method of the slave with Python arguments (stolen), drop the result. GIL held. */
static CoreStatus call_method(Instance *S, const char *method, PyObject *a, PyObject *b,
                              PyObject *d) {
    CoreStatus status = CORE_OK;
    PyObject *f = py.GetAttrString(S->slave, method);
    PyObject *r = f ? py.CallObjArgs(f, a, b, d, NULL) : NULL;
    if (!r) status = fail_python(S);
    xdecref(r); xdecref(f); xdecref(a); xdecref(b); xdecref(d);
    drain_log(S);
    return status;
}

static CoreStatus call_slave(Instance *S, const char *method) {
    int g = py.GILEnsure();
    CoreStatus status = call_method(S, method, NULL, NULL, NULL);
    py.GILRelease(g);
    return status;
}

/* A new reference to value as a Python float, or None if not defined. GIL held. */
static PyObject *optional_float(int defined, double value) {
    if (defined) return py.FloatFromDouble(value);
    py.IncRef(py.None);
    return py.None;
}

CoreStatus core_setup(Instance *S, int tol_defined, double tol, double start_time,
                      int stop_defined, double stop) {
    int g = py.GILEnsure();
    S->time = start_time;
    CoreStatus status = call_method(S, "setup_experiment", py.FloatFromDouble(start_time),
                                    optional_float(stop_defined, stop),
                                    optional_float(tol_defined, tol));
    py.GILRelease(g);
    return status;
}

CoreStatus core_enter_init(Instance *S) {
    CoreStatus status = call_slave(S, "enter_initialization_mode");
    if (status == CORE_OK) S->state = ST_INIT;
    return status;
}

CoreStatus core_exit_init(Instance *S) {
    CoreStatus status = call_slave(S, "exit_initialization_mode");
    if (status == CORE_OK) S->state = ST_STEP;
    return status;
}

CoreStatus core_terminate(Instance *S) {
    CoreStatus status = call_slave(S, "terminate");
    if (status == CORE_OK) S->state = ST_TERMINATED;
    return status;
}

CoreStatus core_reset(Instance *S) {
    int g = py.GILEnsure();
    int ok = make_slave(S);
    py.GILRelease(g);
    if (!ok) return broken(S, ST_FATAL, CORE_ERROR);
    S->state = ST_INSTANTIATED;
    S->time = 0.0;
    return CORE_OK;
}

/* ------------------------------------------------------------------ variables */
/* A new Python list of vr[0..n). GIL held. */
static PyObject *new_vr_list(const unsigned int vr[], size_t n) {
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
static PyObject *vr_list(VrCache *k, const unsigned int vr[], size_t n) {
    if (!(k->list && k->n == n && memcmp(k->vrs, vr, n * sizeof *vr) == 0)) {
        PyObject *list = new_vr_list(vr, n);
        if (!list) return NULL;
        if (n > k->cap) {
            unsigned int *p = realloc(k->vrs, n * sizeof *vr);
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

static const char *method_of(ValueType type, int set) {
    switch (type) {
    case V_FLOAT64: return set ? "set_real" : "get_real";
    case V_INT32: case V_INT64: return set ? "set_integer" : "get_integer";
    case V_BOOL_INT: case V_BOOL_BYTE: return set ? "set_boolean" : "get_boolean";
    default: return set ? "set_string" : "get_string";
    }
}

/* The slave's method for type and the Python list of the references (new references). Reals
 * go through the cached bound methods and reference lists. GIL held. */
static void access_plan(Instance *S, ValueType type, int set, const unsigned int vr[], size_t n,
                        PyObject **f, PyObject **vrs) {
    if (type == V_FLOAT64) {
        *vrs = vr_list(set ? &S->set_cache : &S->get_cache, vr, n);
        *f = set ? S->set_real : S->get_real;
        py.IncRef(*f);
    } else {
        *vrs = new_vr_list(vr, n);
        *f = py.GetAttrString(S->slave, method_of(type, set));
    }
}

/* item stored as out[i] of type; 0 if it could not be converted (exception pending). */
static int store(ValueType type, void *out, size_t i, PyObject *item) {
    switch (type) {
    case V_FLOAT64: ((double *)out)[i] = py.FloatAsDouble(item); break;
    case V_INT32: ((int32_t *)out)[i] = (int32_t)py.LongAsLong(item); break;
    case V_INT64: ((int64_t *)out)[i] = (int64_t)py.LongAsLong(item); break;
    case V_BOOL_INT: ((int *)out)[i] = py.IsTrue(item) > 0; break;
    case V_BOOL_BYTE: ((bool *)out)[i] = py.IsTrue(item) > 0; break;
    case V_STRING: ((const char **)out)[i] = py.UnicodeAsUTF8(item); break;
    }
    return !py.ErrOccurred();
}

/* in[i] of type as a new Python object. GIL held. */
static PyObject *load(ValueType type, const void *in, size_t i) {
    switch (type) {
    case V_FLOAT64: return py.FloatFromDouble(((const double *)in)[i]);
    case V_INT32: return py.LongFromLong(((const int32_t *)in)[i]);
    case V_INT64: return py.LongFromLong((long)((const int64_t *)in)[i]);
    case V_BOOL_INT: return py.BoolFromLong(((const int *)in)[i]);
    case V_BOOL_BYTE: return py.BoolFromLong(((const bool *)in)[i]);
    default: {
        const char *s = ((const char *const *)in)[i];
        return py.UnicodeFromString(s ? s : "");
    }
    }
}

static CoreStatus get_locked(Instance *S, ValueType type, const unsigned int vr[], size_t n,
                             void *out) {
    CoreStatus status = CORE_ERROR;
    PyObject *vrs, *f, *r = NULL, *list = NULL;
    access_plan(S, type, 0, vr, n, &f, &vrs);
    if (vrs && f) r = py.CallObjArgs(f, vrs, NULL);
    if (r) list = py.SequenceList(r);
    if (!list) { fail_python(S); goto done; }
    if (py.ListSize(list) != (ssize_t)n) {
        char msg[256];
        snprintf(msg, sizeof msg, "the slave returned %zd values for %zu references",
                 py.ListSize(list), n);
        core_fail(S, msg);
        goto done;
    }
    for (size_t i = 0; i < n; ++i)
        if (!store(type, out, i, py.ListGetItem(list, (ssize_t)i))) { fail_python(S); goto done; }
    if (type == V_STRING) {   /* the strings stay valid until the next string read */
        xdecref(S->strings);
        S->strings = list;
        list = NULL;
    }
    status = CORE_OK;
done:
    xdecref(list); xdecref(r); xdecref(f); xdecref(vrs);
    return status;
}

/* Whether every reference is one of the slave's real inputs (or, with outputs, its real
 * outputs); *reads_outputs tells whether an output is among them. */
static int io_covers(const FastIO *io, const unsigned int vr[], size_t n, int outputs,
                     int *reads_outputs) {
    if (!io->on) return 0;
    int any = 0;
    for (size_t i = 0; i < n; ++i) {
        unsigned v = vr[i];
        if (v - io->in0 < io->n_in) continue;
        if (!(outputs && v - io->out0 < io->n_out)) return 0;
        any = 1;
    }
    *reads_outputs = any;
    return 1;
}

/* The outputs values (a tuple of n_out numbers the slave computed) into the IO array, marked
 * fresh; 0 (exception pending) if values is no such tuple. GIL held. */
static int take_outputs(Instance *S, PyObject *values) {
    FastIO *io = &S->io;
    if (py.TupleSize(values) != (ssize_t)io->n_out) {
        if (!py.ErrOccurred()) core_fail(S, "the slave returned outputs of another length");
        return 0;
    }
    for (unsigned i = 0; i < io->n_out; ++i) {
        double v = py.FloatAsDouble(py.TupleGetItem(values, i));
        if (v == -1.0 && py.ErrOccurred()) return 0;
        io->out[i] = v;
    }
    *io->fresh = 1;
    return 1;
}

/* Reals read from the IO arrays: the outputs computed first if stale (one call into Python). */
static CoreStatus fast_get(Instance *S, const unsigned int vr[], size_t n, double out[],
                           int reads_outputs) {
    const FastIO *io = &S->io;
    if (reads_outputs && !*io->fresh) {
        int g = py.GILEnsure();
        PyObject *r = py.CallObjArgs(io->fill, NULL);
        CoreStatus status = CORE_OK;
        if (!(r && take_outputs(S, r)))
            status = py.ErrOccurred() ? fail_python(S) : CORE_ERROR;   /* (a length: logged) */
        xdecref(r);
        drain_log(S);
        py.GILRelease(g);
        if (status != CORE_OK) return status;
    }
    for (size_t i = 0; i < n; ++i) {
        unsigned v = vr[i];
        out[i] = v - io->in0 < io->n_in ? io->in[v - io->in0] : io->out[v - io->out0];
    }
    return CORE_OK;
}

CoreStatus core_get(Instance *S, ValueType type, const unsigned int vr[], size_t n, void *out) {
    if (n == 0) return CORE_OK;
    if (!vr || !out) return core_fail(S, "the value reference or value array is NULL");
    int reads_outputs;
    if (type == V_FLOAT64 && io_covers(&S->io, vr, n, 1, &reads_outputs))
        return fast_get(S, vr, n, out, reads_outputs);
    int g = py.GILEnsure();
    CoreStatus status = get_locked(S, type, vr, n, out);
    drain_log(S);
    py.GILRelease(g);
    return status;
}

static CoreStatus set_locked(Instance *S, ValueType type, const unsigned int vr[], size_t n,
                             const void *in) {
    CoreStatus status = CORE_ERROR;
    PyObject *vrs, *f, *r = NULL, *values = py.ListNew((ssize_t)n);
    access_plan(S, type, 1, vr, n, &f, &vrs);
    if (!values || !vrs || !f) { fail_python(S); goto done; }
    for (size_t i = 0; i < n; ++i) {
        PyObject *v = load(type, in, i);
        if (!v) { fail_python(S); goto done; }
        py.ListSetItem(values, (ssize_t)i, v);
    }
    r = py.CallObjArgs(f, vrs, values, NULL);
    if (!r) { fail_python(S); goto done; }
    status = CORE_OK;
done:
    xdecref(r); xdecref(f); xdecref(vrs); xdecref(values);
    return status;
}

CoreStatus core_set(Instance *S, ValueType type, const unsigned int vr[], size_t n,
                    const void *in) {
    if (n == 0) return CORE_OK;
    if (!vr || !in) return core_fail(S, "the value reference or value array is NULL");
    int reads_outputs;
    if (type == V_FLOAT64 && io_covers(&S->io, vr, n, 0, &reads_outputs)) {
        const double *x = in;   /* real inputs into the slave's array, as its setters store them */
        for (size_t i = 0; i < n; ++i) S->io.in[vr[i] - S->io.in0] = x[i];
        if (S->io.feedthrough) *S->io.fresh = 0;
        return CORE_OK;
    }
    int g = py.GILEnsure();
    CoreStatus status = set_locked(S, type, vr, n, in);
    drain_log(S);
    py.GILRelease(g);
    return status;
}

/* ------------------------------------------------------------------ stepping */
/* How far a step's start may be from the instance's time: a millionth of the step, or what the
 * rounding of a time computed another way (k * h against a sum of steps) can give. */
static double start_tolerance(double t, double now, double h) {
    double scale = fabs(t) > fabs(now) ? fabs(t) : fabs(now);
    double tol = 1e-12 * scale;
    if (isfinite(h) && h > 0.0 && 1e-6 * h > tol) tol = 1e-6 * h;
    return tol;
}

CoreStatus core_do_step(Instance *S, double t, double h) {
    double now = S->time;
    if (!(t == now || fabs(t - now) <= start_tolerance(t, now, h))) {
        char msg[400];
        snprintf(msg, sizeof msg, "currentCommunicationPoint = %.16g s is not the instance's time "
                 "%.16g s (a step starts where the last one ended; to go back, restore a saved "
                 "FMU state)", t, now);
        return core_fail(S, msg);
    }
    int g = py.GILEnsure();
    CoreStatus status = CORE_ERROR;
    PyObject *pt = py.FloatFromDouble(t), *ph = py.FloatFromDouble(h);
    PyObject *r = (pt && ph) ? py.CallObjArgs(S->do_step, pt, ph, NULL) : NULL;
    int ok;   /* 1: stepped, 0: refused (Discard), -1: failed */
    if (!r) ok = -1;
    else if (S->io.on && r != py.True && r != py.False)
        ok = take_outputs(S, r) ? 1 : -1;   /* a slave with IO arrays returns its new outputs */
    else ok = py.IsTrue(r);
    if (ok > 0) {
        S->time = t + h;
        status = CORE_OK;
    } else if (ok == 0) {
        S->terminated = 1;
        status = CORE_DISCARD;
    } else {
        if (py.ErrOccurred()) fail_python(S);   /* (malformed outputs are logged as such) */
        broken(S, ST_ERROR, CORE_ERROR);
    }
    xdecref(r); xdecref(pt); xdecref(ph);
    drain_log(S);
    py.GILRelease(g);
    return status;
}

double core_time(const Instance *S) { return S->time; }
int core_terminated(const Instance *S) { return S->terminated; }

/* ------------------------------------------------------------------ FMU states */
#define STATE_MAGIC 0x52435354u   /* "RCST" */

typedef struct {
    unsigned magic;
    PyObject *slave_state;
    unsigned char *bytes;    /* its serialization, made on demand and kept with the state */
    size_t size;
    unsigned mode;           /* the instance's state and time when saved (the terminated flag is
                                not restored: a slave that asked to end stays so until a reset) */
    double time;
} SavedState;

/* The serialization: a header (tag, this build's GUID, mode, time), then the slave's bytes. */
#define TAG "RCSTATE1"
enum { TAG_SIZE = 8, GUID_SIZE = 40, HEADER_SIZE = TAG_SIZE + GUID_SIZE + 4 + 8 };

static int is_state(const void *p) { return p && ((const SavedState *)p)->magic == STATE_MAGIC; }

static void clear_bytes(SavedState *st) {
    free(st->bytes);
    st->bytes = NULL;
    st->size = 0;
}

/* *state made to hold slave_state (stolen) and the instance's mode and time: the given state
 * overwritten in place (its old serialization dropped), or a new one. GIL held; 0 if no memory. */
static int keep_state(void **state, PyObject *slave_state, unsigned mode, double time) {
    SavedState *st = *state;
    if (!st) {
        st = calloc(1, sizeof *st);
        if (!st) { py.DecRef(slave_state); return 0; }
        st->magic = STATE_MAGIC;
    }
    xdecref(st->slave_state);
    clear_bytes(st);
    st->slave_state = slave_state;
    st->mode = mode;
    st->time = time;
    *state = st;
    return 1;
}

static CoreStatus check_state_arg(Instance *S, void *const *state) {
    if (!state) return core_fail(S, "the state argument is NULL");
    if (*state && !is_state(*state)) return core_fail(S, "the given state is not one of this FMU");
    return CORE_OK;
}

CoreStatus core_get_state(Instance *S, void **state) {
    if (check_state_arg(S, state) != CORE_OK) return CORE_ERROR;
    int g = py.GILEnsure();
    CoreStatus status = CORE_OK;
    PyObject *f = py.GetAttrString(S->slave, "_get_fmu_state");
    PyObject *s = f ? py.CallObjArgs(f, NULL) : NULL;
    if (!s) status = fail_python(S);
    else if (!keep_state(state, s, S->state, S->time))
        status = core_fail(S, "out of memory");
    xdecref(f);
    drain_log(S);
    py.GILRelease(g);
    return status;
}

CoreStatus core_set_state(Instance *S, void *state) {
    if (!state) return core_fail(S, "the state is NULL");
    if (!is_state(state)) return core_fail(S, "the given state is not one of this FMU");
    SavedState *st = state;
    int g = py.GILEnsure();
    py.IncRef(st->slave_state);
    CoreStatus status = call_method(S, "_set_fmu_state", st->slave_state, NULL, NULL);
    py.GILRelease(g);
    if (status != CORE_OK) return broken(S, ST_ERROR, status);
    S->state = st->mode;
    S->time = st->time;
    return CORE_OK;
}

CoreStatus core_free_state(Instance *S, void **state) {
    if (!state || !*state) return CORE_OK;
    if (!is_state(*state)) return core_fail(S, "the given state is not one of this FMU");
    SavedState *st = *state;
    int g = py.GILEnsure();
    xdecref(st->slave_state);
    py.GILRelease(g);
    clear_bytes(st);
    st->slave_state = NULL;
    st->magic = 0;
    free(st);
    *state = NULL;
    return CORE_OK;
}

/* The serialization of st, made once and kept with it; 0 (logged) if it failed. */
static int serialized(Instance *S, SavedState *st) {
    if (st->bytes) return 1;
    int g = py.GILEnsure();
    PyObject *b = py.CallMethod(S->slave, "_fmu_state_to_bytes", "(O)", st->slave_state);
    char *p = NULL;
    ssize_t n = 0;
    int ok = b && py.BytesAsStringAndSize(b, &p, &n) == 0;
    if (!ok) fail_python(S);
    else if (!(st->bytes = calloc(1, HEADER_SIZE + (size_t)n))) {
        core_fail(S, "out of memory");
        ok = 0;
    }
    if (ok) {
        uint32_t mode = st->mode;
        memcpy(st->bytes, TAG, TAG_SIZE);
        strncpy((char *)st->bytes + TAG_SIZE, ROBOCOSIM_GUID, GUID_SIZE);
        memcpy(st->bytes + TAG_SIZE + GUID_SIZE, &mode, 4);
        memcpy(st->bytes + TAG_SIZE + GUID_SIZE + 4, &st->time, 8);
        memcpy(st->bytes + HEADER_SIZE, p, (size_t)n);
        st->size = HEADER_SIZE + (size_t)n;
    }
    xdecref(b);
    drain_log(S);
    py.GILRelease(g);
    return ok;
}

CoreStatus core_state_size(Instance *S, void *state, size_t *size) {
    if (!is_state(state)) return core_fail(S, "the given state is not one of this FMU");
    if (!size) return core_fail(S, "the size argument is NULL");
    if (!serialized(S, state)) return CORE_ERROR;
    *size = ((SavedState *)state)->size;
    return CORE_OK;
}

CoreStatus core_serialize(Instance *S, void *state, unsigned char out[], size_t size) {
    if (!is_state(state)) return core_fail(S, "the given state is not one of this FMU");
    if (!serialized(S, state)) return CORE_ERROR;
    SavedState *st = state;
    if (st->size > size) return core_fail(S, "the buffer is too small");
    if (!out) return core_fail(S, "the buffer is NULL");
    memcpy(out, st->bytes, st->size);
    return CORE_OK;
}

/* The header of serialized bytes read into mode and time; 0 if they are not a serialized state
 * of this build. */
static int read_header(const unsigned char in[], size_t size, unsigned *mode, double *time) {
    char guid[GUID_SIZE] = {0};
    strncpy(guid, ROBOCOSIM_GUID, GUID_SIZE);
    if (!in || size < HEADER_SIZE || memcmp(in, TAG, TAG_SIZE) != 0 ||
        memcmp(in + TAG_SIZE, guid, GUID_SIZE) != 0)
        return 0;
    uint32_t m;
    memcpy(&m, in + TAG_SIZE + GUID_SIZE, 4);
    memcpy(time, in + TAG_SIZE + GUID_SIZE + 4, 8);
    if (m == 0 || (m & ~(unsigned)ST_ALIVE) || (m & (m - 1))) return 0;   /* one live state */
    *mode = m;
    return 1;
}

CoreStatus core_deserialize(Instance *S, const unsigned char in[], size_t size, void **state) {
    if (check_state_arg(S, state) != CORE_OK) return CORE_ERROR;
    unsigned mode;
    double time;
    if (!read_header(in, size, &mode, &time))
        return core_fail(S, "the bytes are not a serialized FMU state of this FMU (another FMU "
                            "or another build of it)");
    int g = py.GILEnsure();
    CoreStatus status = CORE_OK;
    PyObject *b = py.BytesFromStringAndSize((const char *)in + HEADER_SIZE,
                                            (ssize_t)(size - HEADER_SIZE));
    PyObject *s = b ? py.CallMethod(S->slave, "_fmu_state_from_bytes", "(O)", b) : NULL;
    if (!s) status = fail_python(S);
    else if (!keep_state(state, s, mode, time))
        status = core_fail(S, "out of memory");
    xdecref(b);
    drain_log(S);
    py.GILRelease(g);
    return status;
}
