/* A minimal non-Python FMI 2.0 co-simulation master in C, loading the FMU as FMI
 * Library does (dlopen RTLD_NOW | RTLD_LOCAL) with a logger that treats the message as
 * a printf format (vfprintf), as FMI 2 hosts may. Meant to run with no environment set
 * up (env -i PATH=/usr/bin:/bin): the FMU finds its Python itself.
 *   fmi2_host UNZIPPED_FMU_DIR MODEL_IDENTIFIER GUID STEPS DT [VR=VALUE ...] -- OUT_VR ...
 * Prints one JSON object: {"status": [...], "out": {vr: value}, "log": n_messages},
 * then terminates and frees the instance and returns from main (a normal exit: atexit
 * handlers and library destructors run). */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

static int n_log = 0;
static void logger(fmi2ComponentEnvironment env, fmi2String inst, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s %s status %d] ", inst, category, (int)status);
    vfprintf(stderr, message, ap);   /* the message is a printf format (FMI 2) */
    fprintf(stderr, "\n");
    va_end(ap);
    n_log++;
}

#define LOAD(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name); \
    if (!name) { fprintf(stderr, "missing fmi2" #name "\n"); return 2; }

int main(int argc, char **argv) {
    if (argc < 6) { fprintf(stderr, "usage: see source\n"); return 2; }
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    int steps = atoi(argv[4]);
    double dt = atof(argv[5]);
    char path[4096], uri[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(Instantiate) LOAD(SetupExperiment) LOAD(EnterInitializationMode)
    LOAD(ExitInitializationMode) LOAD(SetReal) LOAD(GetReal) LOAD(DoStep)
    LOAD(Terminate) LOAD(FreeInstance)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("c_host", fmi2CoSimulation, guid, uri, &cb, fmi2False,
                                  fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }
    int st[4], k = 0, i = 6;
    st[k++] = SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    st[k++] = EnterInitializationMode(c);
    for (; i < argc && strcmp(argv[i], "--") != 0; i++) {
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[i]);
        fmi2Real x = atof(strchr(argv[i], '=') + 1);
        if (SetReal(c, &vr, 1, &x) != fmi2OK) { fprintf(stderr, "setReal failed\n"); return 4; }
    }
    st[k++] = ExitInitializationMode(c);
    int step_status = fmi2OK;
    for (int s = 0; s < steps && step_status == fmi2OK; s++)
        step_status = DoStep(c, s * dt, dt, fmi2True);
    st[k++] = step_status;
    printf("{\"status\": [%d, %d, %d, %d], \"out\": {", st[0], st[1], st[2], st[3]);
    const char *sep = "";
    for (i++; i < argc; i++) {
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[i]);
        fmi2Real y = 0;
        GetReal(c, &vr, 1, &y);
        printf("%s\"%u\": %.17g", sep, vr, y);
        sep = ", ";
    }
    printf("}, \"log\": %d}\n", n_log);
    fflush(stdout);
    Terminate(c);
    FreeInstance(c);
    return 0;
}
