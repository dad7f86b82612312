/* The Python side of robocosim's FMU binaries: the Python C-API looked up at run time, an
 * interpreter started if the host has none, and the loader (loader.py) executed once per process.
 * Included by the core (cosim_core.c) after its ROBOCOSIM_CONFIG header; see there for the rules
 * (no link-time Python, never finalized, no signal handlers). */
#ifndef ROBOCOSIM_PYTHON_EMBED_H
#define ROBOCOSIM_PYTHON_EMBED_H

typedef struct _object PyObject;   /* opaque: only pointers cross this file */

/* ------------------------------------------------------------------ the Python C-API used */
static struct {
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    void (*SetPythonHome)(const wchar_t *);
    wchar_t *(*DecodeLocale)(const char *, size_t *);
    const char *(*GetVersion)(void);
    void *(*SaveThread)(void);
    int (*GILEnsure)(void);
    void (*GILRelease)(int);
    PyObject *(*CompileString)(const char *, const char *, int);
    PyObject *(*EvalCode)(PyObject *, PyObject *, PyObject *);
    PyObject *(*AddModule)(const char *);
    PyObject *(*ModuleGetDict)(PyObject *);
    PyObject *(*GetBuiltins)(void);
    PyObject *(*DictGetItemString)(PyObject *, const char *);
    int (*DictSetItemString)(PyObject *, const char *, PyObject *);
    PyObject *(*GetAttrString)(PyObject *, const char *);
    PyObject *(*CallObjArgs)(PyObject *, ...);
    PyObject *(*CallMethod)(PyObject *, const char *, const char *, ...);
    PyObject *(*FloatFromDouble)(double);
    double (*FloatAsDouble)(PyObject *);
    PyObject *(*LongFromLong)(long);
    long (*LongAsLong)(PyObject *);
    PyObject *(*BoolFromLong)(long);
    int (*IsTrue)(PyObject *);
    PyObject *(*ListNew)(ssize_t);
    int (*ListSetItem)(PyObject *, ssize_t, PyObject *);
    PyObject *(*ListGetItem)(PyObject *, ssize_t);
    ssize_t (*ListSize)(PyObject *);
    int (*ListSetSlice)(PyObject *, ssize_t, ssize_t, PyObject *);
    PyObject *(*SequenceList)(PyObject *);
    PyObject *(*TupleGetItem)(PyObject *, ssize_t);
    ssize_t (*TupleSize)(PyObject *);
    void *(*LongAsVoidPtr)(PyObject *);
    int (*HasAttrString)(PyObject *, const char *);
    PyObject *(*UnicodeFromString)(const char *);
    PyObject *(*DecodeFSDefault)(const char *);
    const char *(*UnicodeAsUTF8)(PyObject *);
    PyObject *(*BytesFromStringAndSize)(const char *, ssize_t);
    int (*BytesAsStringAndSize)(PyObject *, char **, ssize_t *);
    PyObject *(*ErrOccurred)(void);
    void (*ErrFetch)(PyObject **, PyObject **, PyObject **);
    void (*ErrNormalize)(PyObject **, PyObject **, PyObject **);
    void (*ErrClear)(void);
    void (*IncRef)(PyObject *);
    void (*DecRef)(PyObject *);
    PyObject *None, *True, *False;
} py;

#define Py_file_input 257

static pthread_mutex_t init_lock = PTHREAD_MUTEX_INITIALIZER;
static int python_ready = 0;
static PyObject *loader = NULL;   /* the loader module (process-wide, see load_loader) */

static void xdecref(PyObject *o) { if (o) py.DecRef(o); }

static int resolve(void *lib, char *err, size_t n) {
#define SYM(field, name)                                                                    \
    if (!(*(void **)&py.field = dlsym(lib, name))) {                                        \
        snprintf(err, n, "the Python library has no function %s", name);                   \
        return 0;                                                                           \
    }
    SYM(IsInitialized, "Py_IsInitialized") SYM(InitializeEx, "Py_InitializeEx")
    SYM(SetPythonHome, "Py_SetPythonHome") SYM(DecodeLocale, "Py_DecodeLocale")
    SYM(GetVersion, "Py_GetVersion") SYM(SaveThread, "PyEval_SaveThread")
    SYM(GILEnsure, "PyGILState_Ensure") SYM(GILRelease, "PyGILState_Release")
    SYM(CompileString, "Py_CompileString") SYM(EvalCode, "PyEval_EvalCode")
    SYM(AddModule, "PyImport_AddModule") SYM(ModuleGetDict, "PyModule_GetDict")
    SYM(GetBuiltins, "PyEval_GetBuiltins") SYM(DictGetItemString, "PyDict_GetItemString")
    SYM(DictSetItemString, "PyDict_SetItemString") SYM(GetAttrString, "PyObject_GetAttrString")
    SYM(CallObjArgs, "PyObject_CallFunctionObjArgs") SYM(CallMethod, "PyObject_CallMethod")
    SYM(FloatFromDouble, "PyFloat_FromDouble") SYM(FloatAsDouble, "PyFloat_AsDouble")
    SYM(LongFromLong, "PyLong_FromLong") SYM(LongAsLong, "PyLong_AsLong")
    SYM(BoolFromLong, "PyBool_FromLong") SYM(IsTrue, "PyObject_IsTrue")
    SYM(ListNew, "PyList_New") SYM(ListSetItem, "PyList_SetItem")
    SYM(ListGetItem, "PyList_GetItem") SYM(ListSize, "PyList_Size")
    SYM(ListSetSlice, "PyList_SetSlice") SYM(SequenceList, "PySequence_List")
    SYM(TupleGetItem, "PyTuple_GetItem") SYM(TupleSize, "PyTuple_Size")
    SYM(LongAsVoidPtr, "PyLong_AsVoidPtr") SYM(HasAttrString, "PyObject_HasAttrString")
    SYM(UnicodeFromString, "PyUnicode_FromString") SYM(UnicodeAsUTF8, "PyUnicode_AsUTF8")
    SYM(DecodeFSDefault, "PyUnicode_DecodeFSDefault")
    SYM(BytesFromStringAndSize, "PyBytes_FromStringAndSize")
    SYM(BytesAsStringAndSize, "PyBytes_AsStringAndSize")
    SYM(ErrOccurred, "PyErr_Occurred") SYM(ErrFetch, "PyErr_Fetch")
    SYM(ErrNormalize, "PyErr_NormalizeException") SYM(ErrClear, "PyErr_Clear")
    SYM(IncRef, "Py_IncRef") SYM(DecRef, "Py_DecRef") SYM(None, "_Py_NoneStruct")
    SYM(True, "_Py_TrueStruct") SYM(False, "_Py_FalseStruct")
#undef SYM
    return 1;
}

static int is_stdlib_home(const char *home) {
    char path[4096];
    struct stat st;
    snprintf(path, sizeof path, "%s/lib/python%s/os.py", home, ROBOCOSIM_PY_VERSION);
    return stat(path, &st) == 0;
}

/* The home of an interpreter started here: PYTHONHOME if set (Python reads it itself, NULL is
 * returned), else the recorded prefix, else the first parent of libpython's folder that holds the
 * standard library. "" if none was found. */
static const char *choose_home(char *buf, size_t n) {
    if (getenv("PYTHONHOME")) return NULL;
    if (is_stdlib_home(ROBOCOSIM_PYTHON_HOME)) return ROBOCOSIM_PYTHON_HOME;
    Dl_info info;
    if (dladdr(*(void **)&py.IsInitialized, &info) && info.dli_fname) {
        snprintf(buf, n, "%s", info.dli_fname);
        for (int up = 0; up < 4; ++up) {
            char *slash = strrchr(buf, '/');
            if (!slash || slash == buf) break;
            *slash = '\0';
            if (is_stdlib_home(buf)) return buf;
        }
    }
    return "";
}

static int load_loader(char *err, size_t n);

/* Make Python usable from this library; on failure err says why. Called under init_lock. */
static int ensure_python(char *err, size_t n) {
    if (python_ready) return 1;
    void *lib = RTLD_DEFAULT;
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {   /* no Python in this process yet */
        char first[1024] = "";
        lib = dlopen(ROBOCOSIM_LIBPYTHON, RTLD_NOW | RTLD_GLOBAL);
        if (!lib) {
            snprintf(first, sizeof first, "%s", dlerror());
            lib = dlopen(ROBOCOSIM_LIBPYTHON_SONAME, RTLD_NOW | RTLD_GLOBAL);
        }
        if (!lib) {
            snprintf(err, n, "this FMU needs the shared library of Python %s and found none "
                     "(%s; %s); install Python %s with its shared library (libpython)",
                     ROBOCOSIM_PY_VERSION, first, dlerror(), ROBOCOSIM_PY_VERSION);
            return 0;
        }
    }
    if (!resolve(lib, err, n)) return 0;
    const char *version = py.GetVersion();
    size_t len = strlen(ROBOCOSIM_PY_VERSION);
    if (strncmp(version, ROBOCOSIM_PY_VERSION, len) != 0 || version[len] != '.') {
        snprintf(err, n, "this FMU was built for Python %s, the host process runs Python %.20s",
                 ROBOCOSIM_PY_VERSION, version);
        return 0;
    }
    if (!py.IsInitialized()) {
        char buf[4096];
        const char *home = choose_home(buf, sizeof buf);
        if (home && !*home) {
            snprintf(err, n, "no standard library of Python %s found (looked in %s and above "
                     "libpython); set PYTHONHOME to the installation's prefix",
                     ROBOCOSIM_PY_VERSION, ROBOCOSIM_PYTHON_HOME);
            return 0;
        }
        if (home) {
            static wchar_t *whome;   /* Python keeps the pointer */
            whome = py.DecodeLocale(home, NULL);
            py.SetPythonHome(whome);
        }
        py.InitializeEx(0);       /* no signal handlers: they belong to the host */
        if (!py.IsInitialized()) {
            snprintf(err, n, "Python %s could not be initialized", ROBOCOSIM_PY_VERSION);
            return 0;
        }
        py.SaveThread();          /* release the GIL; never finalized (see the top) */
    }
    if (!load_loader(err, n)) return 0;
    python_ready = 1;
    return 1;
}

/* The text of the pending Python exception, cleared; into buf. */
static const char *exception_text(char *buf, size_t n) {
    PyObject *t = NULL, *v = NULL, *tb = NULL;
    py.ErrFetch(&t, &v, &tb);
    if (!t) { snprintf(buf, n, "unknown error"); return buf; }
    py.ErrNormalize(&t, &v, &tb);
    PyObject *describe = loader ? py.GetAttrString(loader, "describe") : NULL;
    PyObject *text = describe ? py.CallObjArgs(describe, t, v ? v : t, tb ? tb : t, NULL) : NULL;
    const char *s = text ? py.UnicodeAsUTF8(text) : NULL;
    snprintf(buf, n, "%s", s ? s : "Python error (no description)");
    if (!text) py.ErrClear();
    xdecref(text); xdecref(describe); xdecref(t); xdecref(v); xdecref(tb);
    return buf;
}

/* Execute the loader once per process: its module is kept in sys.modules under a name of this
 * loader's version, so every copy of this binary (each unzip folder) shares it. GIL held. */
static int load_loader_locked(char *err, size_t n) {
    PyObject *module = py.AddModule(ROBOCOSIM_LOADER_MODULE);   /* borrowed */
    if (!module) { exception_text(err, n); return 0; }
    PyObject *dict = py.ModuleGetDict(module);                 /* borrowed */
    if (!py.DictGetItemString(dict, "instantiate")) {
        py.DictSetItemString(dict, "__builtins__", py.GetBuiltins());
        PyObject *code = py.CompileString(ROBOCOSIM_LOADER, "robocosim_fmu_loader.py",
                                          Py_file_input);
        PyObject *r = code ? py.EvalCode(code, dict, dict) : NULL;
        xdecref(code);
        if (!r) { exception_text(err, n); return 0; }
        py.DecRef(r);
    }
    py.IncRef(module);
    loader = module;
    return 1;
}

static int load_loader(char *err, size_t n) {
    int g = py.GILEnsure();
    int ok = load_loader_locked(err, n);
    py.GILRelease(g);
    return ok;
}

#endif
