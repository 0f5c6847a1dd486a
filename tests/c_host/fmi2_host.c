/* A minimal non-Python FMI 2.0 co-simulation master (C, dlopen): proves that the
 * pythonfmu-based FMU runs in a host without Python when libpython is preloaded
 * (docs/using_fmu.md). Usage:
 *   fmi2_host UNZIPPED_FMU_DIR MODEL_IDENTIFIER STEPS DT [VR=VALUE ...] -- OUT_VR ...
 * Prints one JSON object: {"status": [...], "out": {vr: value}, "log": n_messages}. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "fmi2Functions.h"

static int n_log = 0;
static void logger(fmi2ComponentEnvironment env, fmi2String inst, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)category;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s status %d] ", inst, (int)status);
    vfprintf(stderr, message, ap);   /* the message is a printf format (FMI 2) */
    fprintf(stderr, "\n");
    va_end(ap);
    n_log++;
}

#define LOAD(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name); \
    if (!name) { fprintf(stderr, "missing fmi2" #name "\n"); _exit(2); }

int main(int argc, char **argv) {
    if (argc < 5) { fprintf(stderr, "usage: see source\n"); return 2; }
    const char *dir = argv[1], *id = argv[2];
    int steps = atoi(argv[3]);
    double dt = atof(argv[4]);
    char path[4096], uri[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(Instantiate) LOAD(SetupExperiment) LOAD(EnterInitializationMode)
    LOAD(ExitInitializationMode) LOAD(SetReal) LOAD(GetReal) LOAD(DoStep)
    LOAD(Terminate) LOAD(FreeInstance)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("c_host", fmi2CoSimulation, "", uri, &cb, fmi2False, fmi2True);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }
    int st[5], k = 0, i = 5;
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
    for (i++; i < argc; i++) {
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[i]);
        fmi2Real y = 0;
        GetReal(c, &vr, 1, &y);
        printf("%s\"%u\": %.17g", i > 0 && argv[i - 1][0] != '-' ? ", " : "", vr, y);
    }
    printf("}, \"log\": %d}\n", n_log);
    fflush(stdout);
    Terminate(c);
    FreeInstance(c);
    _exit(0);  /* no teardown: see SPEC 8 (exit abort of numpy pythonfmu FMUs) */
}
