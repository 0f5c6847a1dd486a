/* An FMI 2.0 co-simulation host in C that makes the calls it is told, in order, and
 * prints their statuses: for adversarial sequences (tests/test_fmi_host_adversarial.py).
 * Loads the FMU as FMI Library does (dlopen RTLD_NOW | RTLD_LOCAL), logger as vfprintf.
 *   fmi2_calls UNZIPPED_FMU_DIR MODEL_IDENTIFIER GUID RESOURCE_URI CALL ...
 * RESOURCE_URI "-": file://DIR/resources. CALLs (numbers as strtod reads them: nan, inf):
 *   setup:START[:STOP]   fmi2SetupExperiment (STOP: stopTimeDefined)
 *   init                 fmi2EnterInitializationMode + fmi2ExitInitializationMode
 *   step:T:H             fmi2DoStep(T, H); T "now": fmi2LastSuccessfulTime
 *   steps:N:H            N steps of H from now; the worst status
 *   log:CAT[,CAT...]     fmi2SetDebugLogging(fmi2True, the categories)
 *   get:VR               fmi2GetReal of one value reference (printed in "values")
 *   set:VR=X             fmi2SetReal
 *   time                 fmi2GetRealStatus(fmi2LastSuccessfulTime) (printed in "values")
 * Prints {"instantiated": 0|1, "status": [...], "values": [...]} (one status per CALL;
 * init gives the exit's); messages go to stderr as "[status N] text".
 * PRELOAD_LOCAL=/path/lib.so: dlopen that library RTLD_LOCAL first (a host that loaded
 * its own Python privately). */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

static void logger_(fmi2ComponentEnvironment env, fmi2String inst, fmi2Status status,
                    fmi2String category, fmi2String message, ...) {
    (void)env; (void)inst; (void)category;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[status %d] ", (int)status);
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

#define LOAD(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name); \
    if (!name) { fprintf(stderr, "missing fmi2" #name "\n"); return 2; }

int main(int argc, char **argv) {
    if (argc < 5) { fprintf(stderr, "usage: see source\n"); return 2; }
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    char path[4096], uri[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    const char *res = strcmp(argv[4], "-") ? argv[4] : uri;
    const char *pre = getenv("PRELOAD_LOCAL");
    if (pre && !dlopen(pre, RTLD_NOW | RTLD_LOCAL)) {
        fprintf(stderr, "dlopen %s: %s\n", pre, dlerror());
        return 2;
    }
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(Instantiate) LOAD(SetupExperiment) LOAD(EnterInitializationMode)
    LOAD(ExitInitializationMode) LOAD(SetReal) LOAD(GetReal) LOAD(DoStep)
    LOAD(SetDebugLogging) LOAD(GetRealStatus) LOAD(FreeInstance)
    fmi2CallbackFunctions cb = {logger_, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("calls", fmi2CoSimulation, guid, res, &cb, fmi2False,
                                  fmi2False);
    printf("{\"instantiated\": %d, \"status\": [", c != NULL);
    const char *sep = "";
    char values[65536] = "";
    size_t nv = 0;
    for (int i = 5; c && i < argc; i++) {
        char *a = argv[i], *arg = strchr(a, ':');
        arg = arg ? arg + 1 : a + strlen(a);
        int st = -1;
        double now = 0;
        if (!strncmp(a, "setup:", 6)) {
            char *colon = strchr(arg, ':');
            st = SetupExperiment(c, fmi2False, 0, strtod(arg, NULL), colon != NULL,
                                 colon ? strtod(colon + 1, NULL) : 0);
        } else if (!strcmp(a, "init")) {
            st = EnterInitializationMode(c);
            if (st == fmi2OK) st = ExitInitializationMode(c);
        } else if (!strncmp(a, "step:", 5)) {
            char *colon = strchr(arg, ':');
            if (!strncmp(arg, "now", 3)) GetRealStatus(c, fmi2LastSuccessfulTime, &now);
            else now = strtod(arg, NULL);
            st = DoStep(c, now, colon ? strtod(colon + 1, NULL) : 0, fmi2True);
        } else if (!strncmp(a, "steps:", 6)) {
            char *colon = strchr(arg, ':');
            long n = strtol(arg, NULL, 10);
            double h = colon ? strtod(colon + 1, NULL) : 0;
            st = fmi2OK;
            for (long k = 0; k < n; k++) {
                GetRealStatus(c, fmi2LastSuccessfulTime, &now);
                int s = DoStep(c, now, h, fmi2True);
                st = s > st ? s : st;
            }
        } else if (!strncmp(a, "log:", 4)) {
            const char *cats[64];
            size_t n = 0;
            for (char *tok = strtok(arg, ","); tok && n < 64; tok = strtok(NULL, ","))
                cats[n++] = tok;
            st = SetDebugLogging(c, fmi2True, n, cats);
        } else if (!strncmp(a, "get:", 4) || !strcmp(a, "time")) {
            fmi2Real y = 0;
            if (a[0] == 't') {
                st = GetRealStatus(c, fmi2LastSuccessfulTime, &y);
            } else {
                fmi2ValueReference vr = (fmi2ValueReference)atoi(arg);
                st = GetReal(c, &vr, 1, &y);
            }
            /* JSON as Python reads it: NaN, Infinity */
            if (isfinite(y))
                nv += snprintf(values + nv, sizeof values - nv, "%s%.17g", nv ? ", " : "", y);
            else
                nv += snprintf(values + nv, sizeof values - nv, "%s%s", nv ? ", " : "",
                               isnan(y) ? "NaN" : y > 0 ? "Infinity" : "-Infinity");
        } else if (!strncmp(a, "set:", 4)) {
            fmi2ValueReference vr = (fmi2ValueReference)atoi(arg);
            fmi2Real x = strtod(strchr(arg, '=') + 1, NULL);
            st = SetReal(c, &vr, 1, &x);
        }
        printf("%s%d", sep, st);
        sep = ", ";
        fflush(stdout);
    }
    printf("], \"values\": [%s]}\n", values);
    fflush(stdout);
    if (c) FreeInstance(c);
    return 0;
}
