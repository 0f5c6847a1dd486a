/* FMI 2.0 calls from two threads at once (tests/test_fmi_host_adversarial.py), loading
 * each FMU as FMI Library does (dlopen RTLD_NOW | RTLD_LOCAL: each build's library its
 * own copy of the layer), meant for a fresh process (env -i) with no Python loaded:
 *
 *   two_threads start DIR1 ID1 GUID1 DIR2 ID2 GUID2 STEPS DT
 *     The process's first fmi2Instantiate, one per build, from two threads released at
 *     the same moment (a barrier); then each thread sets up, initializes and takes STEPS
 *     steps of DT. Prints {"status": [[inst, setup, enter, exit, worst step], [...]]}
 *     (inst 0: fmi2Instantiate returned NULL).
 *   two_threads share DIR ID GUID STEPS DT
 *     One instance stepped by two threads at once (FMI forbids it): each thread STEPS
 *     times reads fmi2LastSuccessfulTime t and calls fmi2DoStep(t, DT). Prints
 *     {"ok": n, "error": n, "other": n, "time": t_last, "expected": t} where expected is
 *     0 + DT + ... + DT (n_ok additions: what the layer computes if the calls were
 *     one after the other). */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String inst, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)category;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s status %d] ", inst, (int)status);
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

typedef struct {
    const char *dir, *id, *guid;
    void *lib;
    fmi2Component c;       /* share: the instance both threads step */
    int steps;
    double dt;
    int status[5];
    int ok, error, other;
} Job;

static pthread_barrier_t barrier;

static void *sym(Job *j, const char *name) {
    void *p = dlsym(j->lib, name);
    if (!p) { fprintf(stderr, "missing %s\n", name); exit(2); }
    return p;
}

static void *run_start(void *arg) {
    Job *j = arg;
    fmi2InstantiateTYPE *Instantiate = sym(j, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *Setup = sym(j, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *Enter = sym(j, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *Exit = sym(j, "fmi2ExitInitializationMode");
    fmi2DoStepTYPE *DoStep = sym(j, "fmi2DoStep");
    fmi2FreeInstanceTYPE *Free = sym(j, "fmi2FreeInstance");
    char uri[4200];
    snprintf(uri, sizeof uri, "file://%s/resources", j->dir);
    static const fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    pthread_barrier_wait(&barrier);
    fmi2Component c = Instantiate(j->id, fmi2CoSimulation, j->guid, uri, &cb, fmi2False,
                                  fmi2False);
    j->status[0] = c != NULL;
    if (!c) return NULL;
    j->status[1] = Setup(c, fmi2False, 0, 0, fmi2False, 0);
    j->status[2] = Enter(c);
    j->status[3] = Exit(c);
    j->status[4] = fmi2OK;
    for (int k = 0; k < j->steps; k++) {
        int st = DoStep(c, k * j->dt, j->dt, fmi2True);
        j->status[4] = st > j->status[4] ? st : j->status[4];
    }
    Free(c);
    return NULL;
}

static void *run_share(void *arg) {
    Job *j = arg;
    fmi2DoStepTYPE *DoStep = sym(j, "fmi2DoStep");
    fmi2GetRealStatusTYPE *GetRealStatus = sym(j, "fmi2GetRealStatus");
    pthread_barrier_wait(&barrier);
    for (int k = 0; k < j->steps; k++) {
        double t = 0;
        GetRealStatus(j->c, fmi2LastSuccessfulTime, &t);
        int st = DoStep(j->c, t, j->dt, fmi2True);
        if (st == fmi2OK) j->ok++;
        else if (st == fmi2Error) j->error++;
        else j->other++;
    }
    return NULL;
}

static void *load(const char *dir, const char *id) {
    char path[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); exit(2); }
    return lib;
}

int main(int argc, char **argv) {
    pthread_t th[2];
    Job jobs[2];
    memset(jobs, 0, sizeof jobs);
    pthread_barrier_init(&barrier, NULL, 2);
    if (argc == 10 && !strcmp(argv[1], "start")) {
        for (int k = 0; k < 2; k++) {
            jobs[k] = (Job){argv[2 + 3 * k], argv[3 + 3 * k], argv[4 + 3 * k]};
            jobs[k].lib = load(jobs[k].dir, jobs[k].id);
            jobs[k].steps = atoi(argv[8]);
            jobs[k].dt = atof(argv[9]);
        }
        for (int k = 0; k < 2; k++) pthread_create(&th[k], NULL, run_start, &jobs[k]);
        for (int k = 0; k < 2; k++) pthread_join(th[k], NULL);
        printf("{\"status\": [");
        for (int k = 0; k < 2; k++) {
            int *s = jobs[k].status;
            printf("%s[%d, %d, %d, %d, %d]", k ? ", " : "", s[0], s[1], s[2], s[3], s[4]);
        }
        printf("]}\n");
        return 0;
    }
    if (argc == 7 && !strcmp(argv[1], "share")) {
        Job j = {argv[2], argv[3], argv[4]};
        j.lib = load(j.dir, j.id);
        j.steps = atoi(argv[5]);
        j.dt = atof(argv[6]);
        char uri[4200];
        snprintf(uri, sizeof uri, "file://%s/resources", j.dir);
        static const fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
        fmi2Component c = ((fmi2InstantiateTYPE *)sym(&j, "fmi2Instantiate"))(
            "shared", fmi2CoSimulation, j.guid, uri, &cb, fmi2False, fmi2False);
        if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }
        ((fmi2SetupExperimentTYPE *)sym(&j, "fmi2SetupExperiment"))(c, fmi2False, 0, 0, fmi2False, 0);
        ((fmi2EnterInitializationModeTYPE *)sym(&j, "fmi2EnterInitializationMode"))(c);
        ((fmi2ExitInitializationModeTYPE *)sym(&j, "fmi2ExitInitializationMode"))(c);
        j.c = c;
        jobs[0] = jobs[1] = j;
        for (int k = 0; k < 2; k++) pthread_create(&th[k], NULL, run_share, &jobs[k]);
        for (int k = 0; k < 2; k++) pthread_join(th[k], NULL);
        double t = 0, expected = 0;
        ((fmi2GetRealStatusTYPE *)sym(&j, "fmi2GetRealStatus"))(c, fmi2LastSuccessfulTime, &t);
        int ok = jobs[0].ok + jobs[1].ok;
        for (int k = 0; k < ok; k++) expected += j.dt;
        printf("{\"ok\": %d, \"error\": %d, \"other\": %d, \"time\": %.17g, \"expected\": %.17g}\n",
               ok, jobs[0].error + jobs[1].error, jobs[0].other + jobs[1].other, t, expected);
        ((fmi2FreeInstanceTYPE *)sym(&j, "fmi2FreeInstance"))(c);
        return 0;
    }
    fprintf(stderr, "usage: see source\n");
    return 2;
}
