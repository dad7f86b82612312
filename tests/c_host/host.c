/* A minimal non-Python FMI 2.0 co-simulation importer (for tests/test_fmu_c_host.py).
 *
 * Loads RobotPlant and CooperativeController from their unzipped folders, runs N Gauss-Seidel
 * steps of H = 1/DEN seconds (plant first; t_k = k/DEN, correctly rounded, as the Python side) and prints the plant outputs after every step, one line each,
 * as %.17g. Value references come from the command line (the test reads them from the model
 * descriptions):
 *
 *   host PLANT_DIR PLANT_GUID CTRL_DIR CTRL_GUID N DEN
 *        PLANT_OUT_VRS(18, comma) MEAS_POS(10, comma: index into the plant outputs)
 *        CTRL_IN_VRS(10) CTRL_U_VRS(3) PLANT_U_VRS(3)
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef int fmi2Status;
typedef void (*fmi2Logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
typedef struct {
    fmi2Logger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*Instantiate_t)(const char *, int, const char *, const char *,
                                       const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*Setup_t)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
typedef fmi2Status (*Plain_t)(fmi2Component);
typedef fmi2Status (*Real_t)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
typedef fmi2Status (*SetReal_t)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *);
typedef fmi2Status (*DoStep_t)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef void (*Free_t)(fmi2Component);

typedef struct {
    void *lib;
    fmi2Component c;
    Setup_t setup;
    Plain_t enter, exit_, terminate;
    Real_t get;
    SetReal_t set;
    DoStep_t step;
    Free_t free_;
} Fmu;

static void logger(void *env, const char *name, fmi2Status status, const char *cat,
                   const char *msg, ...) {
    (void)env;
    fprintf(stderr, "[%s %d %s] %s\n", name, status, cat, msg);
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) { fprintf(stderr, "missing symbol %s\n", name); exit(3); }
    return p;
}

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static Fmu load(const char *dir, const char *id, const char *guid, const char *instance) {
    Fmu f;
    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    f.lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f.lib) { fprintf(stderr, "dlopen %s: %s\n", path, dlerror()); exit(3); }
    Instantiate_t inst = (Instantiate_t)sym(f.lib, "fmi2Instantiate");
    f.setup = (Setup_t)sym(f.lib, "fmi2SetupExperiment");
    f.enter = (Plain_t)sym(f.lib, "fmi2EnterInitializationMode");
    f.exit_ = (Plain_t)sym(f.lib, "fmi2ExitInitializationMode");
    f.terminate = (Plain_t)sym(f.lib, "fmi2Terminate");
    f.get = (Real_t)sym(f.lib, "fmi2GetReal");
    f.set = (SetReal_t)sym(f.lib, "fmi2SetReal");
    f.step = (DoStep_t)sym(f.lib, "fmi2DoStep");
    f.free_ = (Free_t)sym(f.lib, "fmi2FreeInstance");
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    f.c = inst(instance, 1 /* fmi2CoSimulation */, guid, uri, &callbacks, 0, 1);
    if (!f.c) { fprintf(stderr, "fmi2Instantiate %s failed\n", id); exit(3); }
    return f;
}

static size_t parse(const char *s, unsigned int *out, size_t max) {
    size_t n = 0;
    char *copy = strdup(s), *tok = strtok(copy, ",");
    while (tok && n < max) { out[n++] = (unsigned int)strtoul(tok, NULL, 10); tok = strtok(NULL, ","); }
    free(copy);
    return n;
}

#define CHECK(call) do { fmi2Status s_ = (call); if (s_ != 0) { \
    fprintf(stderr, "%s returned %d\n", #call, s_); return 4; } } while (0)

int main(int argc, char **argv) {
    if (argc != 12) { fprintf(stderr, "usage: see host.c\n"); return 2; }
    unsigned int pout[18], meas[10], cin[10], cu[3], pu[3];
    if (parse(argv[7], pout, 18) != 18 || parse(argv[8], meas, 10) != 10 ||
        parse(argv[9], cin, 10) != 10 || parse(argv[10], cu, 3) != 3 || parse(argv[11], pu, 3) != 3) {
        fprintf(stderr, "bad value reference lists\n");
        return 2;
    }
    long n = atol(argv[5]);
    double den = atof(argv[6]);
    Fmu p = load(argv[1], "RobotPlant", argv[2], "plant");
    Fmu c = load(argv[3], "CooperativeController", argv[4], "controller");
    double yp[18], m[10], u[3];
    CHECK(p.setup(p.c, 0, 0.0, 0.0, 1, n / den));
    CHECK(c.setup(c.c, 0, 0.0, 0.0, 1, n / den));
    CHECK(p.enter(p.c));
    CHECK(c.enter(c.c));
    CHECK(p.get(p.c, pout, 18, yp));
    for (int i = 0; i < 10; i++) m[i] = yp[meas[i]];
    CHECK(c.set(c.c, cin, 10, m));
    CHECK(c.get(c.c, cu, 3, u));
    CHECK(p.set(p.c, pu, 3, u));
    CHECK(p.exit_(p.c));
    CHECK(c.exit_(c.c));
    for (long k = 0; k < n; k++) {
        double t = k / den, h = (k + 1) / den - t;
        CHECK(p.step(p.c, t, h, 1));
        CHECK(p.get(p.c, pout, 18, yp));
        for (int i = 0; i < 10; i++) m[i] = yp[meas[i]];
        CHECK(c.set(c.c, cin, 10, m));
        CHECK(c.step(c.c, t, h, 1));
        CHECK(c.get(c.c, cu, 3, u));
        CHECK(p.set(p.c, pu, 3, u));
        for (int i = 0; i < 18; i++) printf(i ? ",%.17g" : "%.17g", yp[i]);
        printf("\n");
    }
    CHECK(p.terminate(p.c));
    CHECK(c.terminate(c.c));
    p.free_(p.c);
    c.free_(c.c);
    return 0;
}
