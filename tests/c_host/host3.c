/* A minimal non-Python FMI 3.0 co-simulation importer (for tests/test_fmi3_hosts.py), written
 * against the standard's headers (fmi3FunctionTypes.h).
 *
 * Loads the FMI 3.0 RobotPlant and CooperativeController from their unzipped folders, runs N
 * Gauss-Seidel steps of H = 1/DEN seconds (plant first; t_k = k/DEN, as the Python side) and prints
 * the plant outputs after every step, one line each, as %.17g. Value references come from the
 * command line (the test reads them from the model descriptions):
 *
 *   host3 PLANT_DIR PLANT_TOKEN CTRL_DIR CTRL_TOKEN N DEN
 *         PLANT_OUT_VRS(18, comma) MEAS_POS(10, comma: index into the plant outputs)
 *         CTRL_IN_VRS(10) CTRL_U_VRS(3) PLANT_U_VRS(3)
 *
 * With N = 0 and the plant's token replaced, it checks the refusal: exit 5 if instantiation was
 * refused (and logged), 0 otherwise.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

typedef struct {
    void *lib;
    fmi3Instance c;
    fmi3EnterInitializationModeTYPE *enter;
    fmi3ExitInitializationModeTYPE *exit_;
    fmi3TerminateTYPE *terminate;
    fmi3GetFloat64TYPE *get;
    fmi3SetFloat64TYPE *set;
    fmi3DoStepTYPE *step;
    fmi3FreeInstanceTYPE *free_;
} Fmu;

static int logged = 0;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String cat,
                   fmi3String msg) {
    fprintf(stderr, "[%s %d %s] %s\n", (const char *)env, status, cat, msg);
    logged++;
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) { fprintf(stderr, "missing symbol %s\n", name); exit(3); }
    return p;
}

static Fmu load(const char *dir, const char *id, const char *token, const char *instance) {
    Fmu f;
    char path[4096], res[4200];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", dir, id);
    f.lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f.lib) { fprintf(stderr, "dlopen %s: %s\n", path, dlerror()); exit(3); }
    fmi3InstantiateCoSimulationTYPE *inst = sym(f.lib, "fmi3InstantiateCoSimulation");
    f.enter = sym(f.lib, "fmi3EnterInitializationMode");
    f.exit_ = sym(f.lib, "fmi3ExitInitializationMode");
    f.terminate = sym(f.lib, "fmi3Terminate");
    f.get = sym(f.lib, "fmi3GetFloat64");
    f.set = sym(f.lib, "fmi3SetFloat64");
    f.step = sym(f.lib, "fmi3DoStep");
    f.free_ = sym(f.lib, "fmi3FreeInstance");
    snprintf(res, sizeof res, "%s/resources/", dir);
    f.c = inst(instance, token, res, fmi3False, fmi3True, fmi3False, fmi3False, NULL, 0,
               (fmi3InstanceEnvironment)instance, logger, NULL);
    return f;
}

static size_t parse(const char *s, unsigned int *out, size_t max) {
    size_t n = 0;
    char *copy = strdup(s), *tok = strtok(copy, ",");
    while (tok && n < max) { out[n++] = (unsigned int)strtoul(tok, NULL, 10); tok = strtok(NULL, ","); }
    free(copy);
    return n;
}

#define CHECK(call) do { fmi3Status s_ = (call); if (s_ != fmi3OK) { \
    fprintf(stderr, "%s returned %d\n", #call, s_); return 4; } } while (0)

int main(int argc, char **argv) {
    if (argc != 12) { fprintf(stderr, "usage: see host3.c\n"); return 2; }
    unsigned int pout[18], meas[10], cin[10], cu[3], pu[3];
    if (parse(argv[7], pout, 18) != 18 || parse(argv[8], meas, 10) != 10 ||
        parse(argv[9], cin, 10) != 10 || parse(argv[10], cu, 3) != 3 || parse(argv[11], pu, 3) != 3) {
        fprintf(stderr, "bad value reference lists\n");
        return 2;
    }
    long n = atol(argv[5]);
    double den = atof(argv[6]);
    Fmu p = load(argv[1], "RobotPlant", argv[2], "plant");
    if (!p.c) { fprintf(stderr, "plant refused (%d messages)\n", logged); return logged ? 5 : 6; }
    Fmu c = load(argv[3], "CooperativeController", argv[4], "controller");
    if (!c.c) { fprintf(stderr, "controller refused\n"); return 6; }
    double yp[18], m[10], u[3];
    fmi3Boolean event, term, early;
    fmi3Float64 last;
    CHECK(p.enter(p.c, fmi3False, 0.0, 0.0, fmi3True, n / den));
    CHECK(c.enter(c.c, fmi3False, 0.0, 0.0, fmi3True, n / den));
    CHECK(p.get(p.c, pout, 18, yp, 18));
    for (int i = 0; i < 10; i++) m[i] = yp[meas[i]];
    CHECK(c.set(c.c, cin, 10, m, 10));
    CHECK(c.get(c.c, cu, 3, u, 3));
    CHECK(p.set(p.c, pu, 3, u, 3));
    CHECK(p.exit_(p.c));
    CHECK(c.exit_(c.c));
    for (long k = 0; k < n; k++) {
        double t = k / den, h = (k + 1) / den - t;
        CHECK(p.step(p.c, t, h, fmi3True, &event, &term, &early, &last));
        CHECK(p.get(p.c, pout, 18, yp, 18));
        for (int i = 0; i < 10; i++) m[i] = yp[meas[i]];
        CHECK(c.set(c.c, cin, 10, m, 10));
        CHECK(c.step(c.c, t, h, fmi3True, &event, &term, &early, &last));
        CHECK(c.get(c.c, cu, 3, u, 3));
        CHECK(p.set(p.c, pu, 3, u, 3));
        for (int i = 0; i < 18; i++) printf(i ? ",%.17g" : "%.17g", yp[i]);
        printf("\n");
    }
    CHECK(p.terminate(p.c));
    CHECK(c.terminate(c.c));
    p.free_(p.c);
    c.free_(c.c);
    return 0;
}
