/* Test FMU (FMI 2.0 co-simulation) in C that reads a file from its resources folder.
 *
 * fmi2ExitInitializationMode reads the numbers in resources/<file> (<file> is the String
 * parameter, default data.txt); each step moves to the next number (cyclically). A missing or
 * empty file is refused there with fmi2Error and a logged message naming it.
 *
 * Value references: Real 0 value (output: the current number), Integer 1 count (output: numbers
 * in the file), Integer 2 index (output: position of the current number), String 3 file
 * (parameter).
 */
#include <ctype.h>
#include "common.h"

#define MAX_VALUES 256

typedef struct {
    double values[MAX_VALUES];
    int count, index;
    char file[256], dir[1024];
    fmi2CallbackFunctions cb;
    char name[64];
} Resource;

static void say(Resource *r, const char *msg) {
    if (r->cb.logger) r->cb.logger(r->cb.componentEnvironment, r->name, fmi2Error, "logStatusError",
                                   msg);
}

/* file:///a/b%20c -> /a/b c (also file:/a/b) */
static void uri_to_path(const char *uri, char *out, size_t size) {
    const char *p = uri ? uri : "";
    if (strncmp(p, "file://", 7) == 0) p += 7;
    else if (strncmp(p, "file:", 5) == 0) p += 5;
    size_t k = 0;
    while (*p && k + 1 < size) {
        if (p[0] == '%' && isxdigit((unsigned char)p[1]) && isxdigit((unsigned char)p[2])) {
            char hex[3] = {p[1], p[2], 0};
            out[k++] = (char)strtol(hex, NULL, 16);
            p += 3;
        } else {
            out[k++] = *p++;
        }
    }
    out[k] = 0;
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                          fmi2String resources, const fmi2CallbackFunctions *cb,
                                          fmi2Boolean visible, fmi2Boolean logging) {
    (void)type; (void)guid; (void)visible; (void)logging;
    Resource *r = calloc(1, sizeof(Resource));
    if (!r) return NULL;
    r->cb = *cb;
    strncpy(r->name, name ? name : "resource", sizeof(r->name) - 1);
    strcpy(r->file, "data.txt");
    uri_to_path(resources, r->dir, sizeof r->dir);
    return r;
}
FMI2_Export void fmi2FreeInstance(fmi2Component c) { free(c); }
FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                                           fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)c; (void)tol_defined; (void)tol; (void)start; (void)stop_defined; (void)stop;
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Resource *r = c;
    char path[1400], msg[1500];
    snprintf(path, sizeof path, "%s/%s", r->dir, r->file);
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(msg, sizeof msg, "cannot open resource file '%s'", r->file);
        say(r, msg);
        return fmi2Error;
    }
    r->count = 0;
    while (r->count < MAX_VALUES && fscanf(f, "%lf", &r->values[r->count]) == 1) r->count++;
    fclose(f);
    if (r->count == 0) {
        snprintf(msg, sizeof msg, "resource file '%s' holds no numbers", r->file);
        say(r, msg);
        return fmi2Error;
    }
    r->index = 0;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   fmi2Real v[]) {
    Resource *r = c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 0) { say(r, "fmi2GetReal: not a Real value reference"); return fmi2Error; }
        v[k] = r->count ? r->values[r->index] : 0.0;
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      fmi2Integer v[]) {
    Resource *r = c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] == 1) v[k] = r->count;
        else if (vr[k] == 2) v[k] = r->index;
        else { say(r, "fmi2GetInteger: not an Integer value reference"); return fmi2Error; }
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     fmi2String v[]) {
    Resource *r = c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 3) { say(r, "fmi2GetString: not a String value reference"); return fmi2Error; }
        v[k] = r->file;
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     const fmi2String v[]) {
    Resource *r = c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 3 || !v[k] || strlen(v[k]) >= sizeof r->file) return fmi2Error;
        strcpy(r->file, v[k]);
    }
    return fmi2OK;
}
UNSUPPORTED_SET(fmi2Real, fmi2SetReal)
UNSUPPORTED_SET(fmi2Integer, fmi2SetInteger)
UNSUPPORTED_GET(fmi2Boolean, fmi2GetBoolean)
UNSUPPORTED_SET(fmi2Boolean, fmi2SetBoolean)

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)t; (void)no_prior;
    Resource *r = c;
    if (!(h > 0)) return fmi2Error;
    r->index = (r->index + 1) % r->count;
    return fmi2OK;
}
