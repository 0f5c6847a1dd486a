/* Cost of fmi2GetReal / fmi2SetReal through an FMU's binary, without any host overhead
 * (fmu_src/binary/README.md): loads <dir>/binaries/linux64/<id>.so RTLD_LOCAL,
 * initializes an instance and times N calls, best of 5. Ends with _exit: it is also run
 * on pythonfmu's binary, which aborts at exit.
 *   time_calls UNZIPPED_FMU_DIR MODEL_IDENTIFIER GUID IN_VR OUT_VR OUT_VR OUT_VR */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <unistd.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String i, fmi2Status s, fmi2String c,
                   fmi2String m, ...) {
    (void)e; (void)i; (void)s; (void)c; (void)m;
}

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc < 8) { fprintf(stderr, "usage: see source\n"); return 2; }
    char path[4096], uri[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    fmi2InstantiateTYPE *Inst = (fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *Setup = (fmi2SetupExperimentTYPE *)dlsym(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *Enter =
        (fmi2EnterInitializationModeTYPE *)dlsym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *Exit =
        (fmi2ExitInitializationModeTYPE *)dlsym(lib, "fmi2ExitInitializationMode");
    fmi2GetRealTYPE *Get = (fmi2GetRealTYPE *)dlsym(lib, "fmi2GetReal");
    fmi2SetRealTYPE *Set = (fmi2SetRealTYPE *)dlsym(lib, "fmi2SetReal");
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Inst("t", fmi2CoSimulation, argv[3], uri, &cb, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }
    Setup(c, fmi2False, 0, 0, fmi2False, 0);
    Enter(c);
    Exit(c);
    fmi2ValueReference in = (fmi2ValueReference)atoi(argv[4]);
    fmi2ValueReference outs[3] = {(fmi2ValueReference)atoi(argv[5]),
                                  (fmi2ValueReference)atoi(argv[6]),
                                  (fmi2ValueReference)atoi(argv[7])};
    double y[3], u = 1e-3, best_g = 1e9, best_s = 1e9;
    const int N = 200000;
    for (int r = 0; r < 5; r++) {
        double t = now();
        for (int k = 0; k < N; k++) Get(c, outs, 3, y);
        double g = (now() - t) / N * 1e6;
        t = now();
        for (int k = 0; k < N; k++) Set(c, &in, 1, &u);
        double s = (now() - t) / N * 1e6;
        best_g = g < best_g ? g : best_g;
        best_s = s < best_s ? s : best_s;
    }
    printf("getReal(3) %.3f us, setReal(1) %.3f us\n", best_g, best_s);
    fflush(stdout);
    _exit(0);
}
