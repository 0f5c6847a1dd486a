/* The FMU's binary: generic FMI 2.0 co-simulation glue in front of a Python slave
 * (README.md beside this file). No Python symbol is referenced here, so the library
 * loads in any host, also with RTLD_LOCAL and no libpython in the process. On the first
 * fmi2Instantiate it makes a Python available (the host's, or the one recorded at build
 * time, loaded RTLD_GLOBAL so that extension modules find its symbols) and loads
 * <id>_py.so, the Python side (python_bridge.c).
 *
 * Here: the state table (which call is allowed when, FMI 2.0 section 4.2.4), argument
 * checks against the variable table of this build (model_table.h, written by
 * build_fmu.py from the modelDescription), log text passed to the host as data, FMU
 * state bookkeeping, the FMU's time (checked and advanced here, for native and Python
 * steps alike). Finding and starting Python: python_start.c. The bridge calls Python;
 * nothing here knows the model. */
#define _GNU_SOURCE
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

#include "fmi2Functions.h"
#include "bridge.h"
#include "model.h"
#include "python_start.h"

static const Bridge *bridge = NULL;   /* python_ready's, from the first fmi2Instantiate */

/* The largest communicationStepSize one fmi2DoStep takes, s: the models sub-step at
 * 1 ms or less, so a longer call is refused rather than run for hours (or, past 2^63
 * sub-steps, taken as one giant step). Declared in docs/model.md section 7. */
#define MAX_STEP_SIZE 10.0
/* A communication point (or stop time) within this relative tolerance is the FMU's. */
#define TIME_TOL 1e-9

/* ---- the state table ---------------------------------------------------------------- */
enum {
    S_INSTANTIATED = 1 << 0, S_INIT = 1 << 1, S_STEP_COMPLETE = 1 << 2,
    S_STEP_FAILED = 1 << 3, S_TERMINATED = 1 << 4,
};
#define S_ANY (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)
#define S_GET (S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)

static const char *state_name(int s) {
    switch (s) {
    case S_INSTANTIATED: return "Instantiated";
    case S_INIT: return "InitializationMode";
    case S_STEP_COMPLETE: return "StepComplete";
    case S_STEP_FAILED: return "StepFailed";
    default: return "Terminated";
    }
}

#define STATE_MAGIC 0x53544154u
#define INSTANCE_MAGIC 0x43415448u

typedef struct FmuState {
    uint32_t magic;
    void *py;                   /* the slave's state object */
    void *blob;                 /* its bytes (cached by fmi2SerializedFMUstateSize) */
    const char *data;
    size_t n;
    struct FmuState *next;
} FmuState;

typedef struct {
    uint32_t magic;
    pthread_mutex_t lock;       /* one call at a time (hosts calling from two threads) */
    char *name;
    fmi2CallbackFunctions cb;
    int logging_on;
    int state;
    void *slave;
    BridgeBuffers buf;
    BridgeNative nat;           /* the slave's native step, as of generation nat_gen */
    int native_off;             /* CATHETER_FMU_NATIVE=0: every step through Python */
    int64_t nat_gen;
    long nat_steps;             /* native steps Python has not been told of */
    /* The FMU's time, owned here: checked and advanced by fmi2DoStep for native and Python
     * steps alike. *time is the face's "Time" buffer when it offers one (the face reads
     * it there and keeps no copy; it writes it only when restoring an FMU state), else
     * own_time. */
    double *time, own_time;
    int stop_defined;
    double stop_time;
    int restored;               /* an FMU state set before initialization: it holds over
                                 * fmi2SetupExperiment's startTime (as in the face) */
    FmuState *states;
} Instance;

/* ---- logging: text to the host as data ("%s"), never as its format ------------------ */
static void host_log(Instance *c, fmi2Status status, const char *category, const char *msg) {
    if (!c->cb.logger || (status == fmi2OK && !c->logging_on))
        return;
    /* a text without '%' is its own format (loggers that ignore the varargs, e.g. a
     * ctypes callback without fmpy's logger proxy, still read it); with one: "%s" */
    if (strchr(msg, '%'))
        c->cb.logger(c->cb.componentEnvironment, c->name, status, category, "%s", msg);
    else
        c->cb.logger(c->cb.componentEnvironment, c->name, status, category, msg);
}

static void logf_(Instance *c, fmi2Status status, const char *fmt, ...) {
    char *msg = NULL;   /* the whole text, however long (paths, versions) */
    va_list ap;
    va_start(ap, fmt);
    int n = vasprintf(&msg, fmt, ap);
    va_end(ap);
    host_log(c, status, status >= fmi2Error ? "logStatusError" : status == fmi2Warning
             ? "logStatusWarning" : "logAll", n >= 0 ? msg : fmt);
    if (n >= 0) free(msg);
}

static void bridge_logger(void *env, int status, const char *category, const char *msg) {
    host_log((Instance *)env, (fmi2Status)status, category, msg);
}

/* ---- entry checks ------------------------------------------------------------------- */
static int valid(fmi2Component c) {
    return c && ((Instance *)c)->magic == INSTANCE_MAGIC;
}

/* The instance, locked until the calling function returns (cleanup attribute): a host
 * calling one instance from two threads at once (FMI 2.0 forbids it) gets its calls
 * one after the other. Recursive: a logger may call back into the instance. */
static Instance *lock_(fmi2Component c) {
    pthread_mutex_lock(&((Instance *)c)->lock);
    return (Instance *)c;
}

static void unlock_(Instance **S) {
    pthread_mutex_unlock(&(*S)->lock);
}

#define ENTER(fn, allowed)                                                                  \
    if (!valid(c)) return fmi2Error;                                                       \
    Instance *S __attribute__((cleanup(unlock_))) = lock_(c);                              \
    if (!(S->state & (allowed))) {                                                         \
        logf_(S, fmi2Error, "%s: not allowed in state %s (FMI 2.0 co-simulation state "    \
              "machine); nothing was done", fn, state_name(S->state));                     \
        return fmi2Error;                                                                  \
    }

#define NOT_NULL(fn, p)                                                                    \
    if (!(p)) {                                                                            \
        logf_(S, fmi2Error, "%s: argument %s must not be NULL", fn, #p);                   \
        return fmi2Error;                                                                  \
    }

static const char *KIND_NAMES[] = {"Real", "Integer", "Boolean", "String"};

/* 0 if every value reference is a variable of this kind; else logs and -1 */
static int check_vrs(Instance *S, const char *fn, int kind, const fmi2ValueReference *vr,
                     size_t nvr) {
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= N_VR || VARS[vr[i]].kind < 0) {
            logf_(S, fmi2Error, "%s: no variable has value reference %u", fn, vr[i]);
            return -1;
        }
        if (VARS[vr[i]].kind != kind) {
            logf_(S, fmi2Error, "%s: value reference %u is %s, a %s", fn, vr[i],
                  VARS[vr[i]].name, KIND_NAMES[VARS[vr[i]].kind]);
            return -1;
        }
    }
    return 0;
}

/* FMI 2.0 section 4.2.4: which variables a set may change in which state. */
static int check_settable(Instance *S, const char *fn, const fmi2ValueReference *vr,
                          size_t nvr) {
    for (size_t i = 0; i < nvr; i++) {
        const Var *v = &VARS[vr[i]];
        const char *why = NULL;
        if (v->variability == V_CONSTANT)
            why = "a constant: it cannot be set";
        else if (v->causality != C_PARAMETER && v->causality != C_INPUT)
            why = "not an input or parameter: it cannot be set";
        else if (S->state == S_STEP_COMPLETE && v->causality == C_PARAMETER &&
                 v->variability != V_TUNABLE)
            why = "a fixed parameter: it can be set only before fmi2ExitInitializationMode "
                  "(or after fmi2Reset)";
        else if (!(S->state & (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)))
            why = "not settable in this state";
        if (why) {
            logf_(S, fmi2Error, "%s: value reference %u (%s) is %s; state %s, nothing was "
                  "set", fn, vr[i], v->name, why, state_name(S->state));
            return -1;
        }
    }
    return 0;
}

/* ---- resource locations ------------------------------------------------------------- */
static int hexval(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* A resource location as a directory path: a file URI (RFC 8089, its scheme and host
 * case-insensitive: file:///p, file:/p, file://localhost/p; percent-decoded), or a plain
 * absolute path (taken as it is, '%' included); NULL or "": ../../resources beside this
 * library. Refused: another host, a decoded NUL byte, a path longer than `n`. 0, or -1
 * with err set. */
static int resource_path(const char *uri, char *out, size_t n, char *err, size_t n_err) {
    if (!uri || !*uri) {
        char tmp[4096];
        snprintf(tmp, sizeof tmp, "%s", layer_path());
        for (int k = 0; k < 3; k++) {   /* .../binaries/linux64/<id>.so -> ... */
            char *slash = strrchr(tmp, '/');
            if (!slash) break;
            *slash = 0;
        }
        snprintf(out, n, "%s/resources", tmp);
        return 0;
    }
    const char *p = uri;
    int decode = 0;
    if (!strncasecmp(uri, "file:", 5)) {
        p = uri + 5;
        decode = 1;
        if (!strncmp(p, "//", 2)) {   /* an authority: empty or localhost */
            const char *host = p + 2, *end = strchr(host, '/');
            size_t len = end ? (size_t)(end - host) : strlen(host);
            if (!end || (len && !(len == 9 && !strncasecmp(host, "localhost", 9)))) {
                snprintf(err, n_err, "resource location %.300s%s: a file URI with a host "
                         "other than localhost (or no path) is not a local folder", uri,
                         strlen(uri) > 300 ? "..." : "");
                return -1;
            }
            p = end;
        }
    }
    if (p[0] != '/') {
        snprintf(err, n_err, "resource location %.300s%s: not a file URI or an absolute path",
                 uri, strlen(uri) > 300 ? "..." : "");
        return -1;
    }
    size_t k = 0;
    for (; *p; p++) {
        int hi, lo;
        char ch = *p;
        if (decode && ch == '%' && (hi = hexval(p[1])) >= 0 && (lo = hexval(p[2])) >= 0) {
            ch = (char)(hi * 16 + lo);
            p += 2;
            if (!ch) {
                snprintf(err, n_err, "resource location %.300s%s: %%00 (a NUL byte) cannot be "
                         "in a path", uri, strlen(uri) > 300 ? "..." : "");
                return -1;
            }
        }
        if (k + 1 >= n) {
            snprintf(err, n_err, "resource location of %zu bytes: a path longer than %zu "
                     "bytes is refused (%.200s...)", strlen(uri), n - 1, uri);
            return -1;
        }
        out[k++] = ch;
    }
    out[k] = 0;
    while (k > 1 && out[k - 1] == '/')
        out[--k] = 0;
    return 0;
}

/* The GUID the resources were built for (resources/fmu_guid.txt, written by
 * build_fmu.py): another build's resources would run another model behind this
 * binary's variable table. 0, or -1 with err set. */
static int check_resources_guid(const char *res, char *err, size_t n_err) {
    char file[4200], guid[256] = "";
    snprintf(file, sizeof file, "%s/fmu_guid.txt", res);
    FILE *f = fopen(file, "r");
    if (!f || !fgets(guid, sizeof guid, f)) {
        snprintf(err, n_err, "the resource folder %s is not this FMU's (GUID %s): it has no "
                 "fmu_guid.txt", res, MODEL_GUID);
        if (f) fclose(f);
        return -1;
    }
    fclose(f);
    guid[strcspn(guid, "\r\n")] = 0;
    if (strcmp(guid, MODEL_GUID) != 0) {
        snprintf(err, n_err, "the resource folder %s was built for GUID %s, this binary is "
                 "GUID %s: another build's resources (pass this FMU's resources folder)",
                 res, guid, MODEL_GUID);
        return -1;
    }
    return 0;
}

/* ---- instances ---------------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    if (!functions || !functions->logger)
        return NULL;   /* nobody to tell why: FMI 2 requires a logger */
    Instance tmp = {0};
    tmp.cb = *functions;
    tmp.name = (char *)(instanceName ? instanceName : "(null)");
    tmp.logging_on = loggingOn != fmi2False;
    char err[8192] = "", res[4096];
    if (!instanceName || !*instanceName) {
        logf_(&tmp, fmi2Error, "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        logf_(&tmp, fmi2Error, "fmi2Instantiate: this FMU is for co-simulation only "
              "(fmuType %d)", (int)fmuType);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        logf_(&tmp, fmi2Error, "fmi2Instantiate: GUID %s does not match this FMU's %s (a "
              "modelDescription of another build?)", fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    if (resource_path(fmuResourceLocation, res, sizeof res, err, sizeof err) != 0) {
        logf_(&tmp, fmi2Error, "fmi2Instantiate: %s", err);
        return NULL;
    }
    struct stat st;
    if (stat(res, &st) != 0 || !S_ISDIR(st.st_mode)) {
        logf_(&tmp, fmi2Error, "fmi2Instantiate: resource folder %s (from %s) does not exist",
              res, fmuResourceLocation ? fmuResourceLocation : "(none: beside the binary)");
        return NULL;
    }
    if (check_resources_guid(res, err, sizeof err) != 0) {
        logf_(&tmp, fmi2Error, "fmi2Instantiate: %s", err);
        return NULL;
    }
    char warn[8192];
    const Bridge *b = python_ready(res, err, sizeof err, warn, sizeof warn);
    if (warn[0])
        logf_(&tmp, fmi2Warning, "%s", warn);
    if (!b) {
        logf_(&tmp, fmi2Error, "fmi2Instantiate: %s", err);
        return NULL;
    }
    bridge = b;
    Instance *c = calloc(1, sizeof *c);
    pthread_mutexattr_t attr;
    pthread_mutexattr_init(&attr);
    pthread_mutexattr_settype(&attr, PTHREAD_MUTEX_RECURSIVE);
    if (!c || pthread_mutex_init(&c->lock, &attr) != 0 || !(c->name = strdup(instanceName))) {
        free(c);
        pthread_mutexattr_destroy(&attr);
        logf_(&tmp, fmi2Error, "fmi2Instantiate: out of memory");
        return NULL;
    }
    pthread_mutexattr_destroy(&attr);
    c->magic = INSTANCE_MAGIC;
    c->cb = *functions;
    c->logging_on = tmp.logging_on;
    c->state = S_INSTANTIATED;
    c->nat_gen = -1;
    const char *nat = getenv("CATHETER_FMU_NATIVE");
    c->native_off = nat && !strcmp(nat, "0");
    int import_error = 0;
    c->slave = bridge->create(res, PY_MODULE, PY_CLASS, instanceName, visible != fmi2False,
                              bridge_logger, c, &c->buf, &import_error);
    if (!c->slave) {   /* the bridge logged the Python error; say where it ran */
        const char *origin = python_origin();
        if (import_error)
            logf_(&tmp, fmi2Error, "fmi2Instantiate: the model runs on %s, which lacks a "
                  "package of resources/requirements.txt (the ImportError above): %s",
                  origin, strcmp(origin, "the host's Python") == 0
                  ? "install it into the host's Python"
                  : "install it there, or set CATHETER_FMU_PYTHON=/path/to/python3 to a "
                    "Python that has them");
        else
            logf_(&tmp, fmi2Error, "fmi2Instantiate: the model %s could not be made on %s "
                  "(the error above)", PY_CLASS, origin);
        pthread_mutex_destroy(&c->lock);
        free(c->name);
        free(c);
        return NULL;
    }
    if (c->buf.real && c->buf.n < N_VR)
        memset(&c->buf, 0, sizeof c->buf);   /* too short for this table: use the methods */
    c->time = c->buf.time ? c->buf.time : &c->own_time;
    *c->time = 0.0;
    return c;
}

static void free_states(Instance *S) {
    for (FmuState *s = S->states, *next; s; s = next) {
        next = s->next;
        bridge->state_free(s->py);
        bridge->state_free(s->blob);
        s->magic = 0;
        free(s);
    }
    S->states = NULL;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!valid(c)) return;
    Instance *S = lock_(c);
    S->magic = 0;             /* a call waiting on the lock, or after, is refused */
    free_states(S);
    bridge->destroy(S->slave);
    pthread_mutex_unlock(&S->lock);
    pthread_mutex_destroy(&S->lock);
    free(S->name);
    free(S);
}

/* The log categories the modelDescription declares (pythonfmu's: FMI 2.0's standard
 * status categories but logStatusPending, and logAll). */
static const char *const LOG_CATEGORIES[] = {
    "logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal", "logAll",
};

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ENTER("fmi2SetDebugLogging", S_ANY)
    if (nCategories > 0)
        NOT_NULL("fmi2SetDebugLogging", categories)
    for (size_t i = 0; i < nCategories; i++) {
        size_t k = 0, n = sizeof LOG_CATEGORIES / sizeof *LOG_CATEGORIES;
        while (k < n && !(categories[i] && !strcmp(categories[i], LOG_CATEGORIES[k])))
            k++;
        if (k == n) {
            logf_(S, fmi2Error, "fmi2SetDebugLogging: unknown log category %s (this FMU "
                  "declares logStatusWarning, logStatusDiscard, logStatusError, "
                  "logStatusFatal, logAll); logging unchanged",
                  categories[i] ? categories[i] : "(null)");
            return fmi2Error;
        }
    }
    S->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

/* ---- the native step ----------------------------------------------------------------- */
/* Before any call into Python: tell the slave of the steps taken natively since. */
static void sync_(Instance *S) {
    if (S->nat_steps) {
        bridge->native_done(S->slave, S->nat_steps);
        S->nat_steps = 0;
    }
}

/* Take the step (t, h) (checked by fmi2DoStep) with the slave's native step, without
 * Python: only where the face armed it (nothing is pending on its side) and every value
 * set since the last step is an input of the
 * native step within its declared range; the native function itself declines a step
 * that needs a message (a refused input, a failed step, a warning), changing nothing.
 * 1: taken (outputs in the buffers, the inputs' Changed flags cleared); 0: the Python
 * path takes it (fmi_face.do_step), with the Changed flags as they were. */
static int native_step(Instance *S, double t, double h) {
    const int64_t *sw = S->buf.native;
    if (!sw || !sw[0] || S->native_off)
        return 0;
    if (sw[1] != S->nat_gen) {   /* a new native entry (a new model): its arrays, once */
        sync_(S);
        if (bridge->native(S->slave, &S->nat) != 0)
            memset(&S->nat, 0, sizeof S->nat);
        S->nat_gen = sw[1];
    }
    const BridgeNative *N = &S->nat;
    if (!N->fn)
        return 0;
    const uint8_t *changed = S->buf.changed, *end = changed + S->buf.n, *p = changed;
    int64_t inputs_changed = 0;
    while ((p = memchr(p, 1, (size_t)(end - p)))) {
        size_t vr = (size_t)(p - changed);
        double x = S->buf.real[vr];
        if (N->input_index[vr] < 0 || !(N->bounds[2 * vr] <= x && x <= N->bounds[2 * vr + 1]))
            return 0;   /* not a native input, or outside its declaration: Python says why */
        inputs_changed = 1;
        p++;
    }
    if (inputs_changed)   /* all of them: the buffer holds the inputs in force and the new */
        for (size_t i = 0; i < N->n_inputs; i++)
            N->inputs[i] = S->buf.real[N->input_vr[i]];
    if (N->fn(N->ctx, h, inputs_changed) != 0)
        return 0;
    if (inputs_changed)
        memset(S->buf.changed, 0, S->buf.n);
    for (size_t j = 0; j < N->n_outputs; j++) {
        int32_t vr = N->output_map[2 * j];
        if (vr < 0) continue;
        if (N->output_map[2 * j + 1] == K_REAL)
            S->buf.real[vr] = N->outputs[j];
        else
            S->buf.integer[vr] = (int32_t)N->outputs[j];
    }
    *S->time = t + h;
    S->nat_steps++;
    return 1;
}

/* ---- the lifecycle ------------------------------------------------------------------ */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined; (void)tolerance;
    ENTER("fmi2SetupExperiment", S_INSTANTIATED)
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        logf_(S, fmi2Error, "fmi2SetupExperiment: bad times startTime = %.17g, stopTime = "
              "%.17g: need a finite start and stop >= start", startTime, stopTime);
        return fmi2Error;
    }
    int st = bridge->call(S->slave, M_SETUP_EXPERIMENT, startTime, stopTime,
                          stopTimeDefined != fmi2False);
    if (st <= fmi2Warning) {
        if (!S->restored)
            *S->time = startTime;
        S->stop_defined = stopTimeDefined != fmi2False;
        S->stop_time = stopTime;
    }
    return (fmi2Status)st;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER("fmi2EnterInitializationMode", S_INSTANTIATED)
    int st = bridge->call(S->slave, M_ENTER_INIT, 0, 0, 0);
    if (st <= fmi2Warning)
        S->state = S_INIT;
    return (fmi2Status)st;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER("fmi2ExitInitializationMode", S_INIT)
    int st = bridge->call(S->slave, M_EXIT_INIT, 0, 0, 0);
    if (st <= fmi2Warning) {
        S->state = S_STEP_COMPLETE;
        S->restored = 0;
    } else {   /* refused (bad parameters: logged); fix them and call again */
        st = fmi2Error;
    }
    return (fmi2Status)st;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER("fmi2Terminate", S_STEP_COMPLETE | S_STEP_FAILED)
    sync_(S);
    int st = bridge->call(S->slave, M_TERMINATE, 0, 0, 0);
    S->state = S_TERMINATED;
    return st <= fmi2Warning ? (fmi2Status)st : fmi2Error;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER("fmi2Reset", S_ANY)
    BridgeBuffers nb;
    int st = bridge->reset(S->slave, &nb);
    if (st > fmi2Warning)
        return fmi2Error;    /* the old slave object stays */
    S->buf = (nb.real && nb.n >= N_VR) ? nb : (BridgeBuffers){0};
    memset(&S->nat, 0, sizeof S->nat);   /* the old slave's: gone with it */
    S->nat_gen = -1;
    S->nat_steps = 0;
    S->state = S_INSTANTIATED;
    S->time = S->buf.time ? S->buf.time : &S->own_time;
    *S->time = 0.0;
    S->stop_defined = 0;
    S->restored = 0;
    return fmi2OK;
}

/* A step the FMU can take from its time: 0, or -1 (logged, fmi2Error, nothing done). */
static int check_step(Instance *S, double t, double h) {
    double now = *S->time;
    const char *why = NULL;
    if (!(h > 0) || !isfinite(h))
        why = "communicationStepSize must be a finite number > 0";
    else if (h > MAX_STEP_SIZE)
        why = "communicationStepSize is more than one fmi2DoStep takes (MAX_STEP_SIZE, "
              "docs/model.md section 7): make several calls";
    else if (!(fabs(t - now) <= TIME_TOL * fmax(1.0, fabs(now))))
        why = "currentCommunicationPoint must be the FMU's time (the end of the last step, "
              "FMI 2.0 section 4.2.4)";
    else if (t + h == t)
        why = "communicationStepSize is too small to advance the time";
    else if (S->stop_defined && t + h > S->stop_time + TIME_TOL * fmax(1.0, fabs(S->stop_time)))
        why = "the step ends past stopTime (fmi2SetupExperiment; FMI 2.0 section 2.1.6)";
    if (!why)
        return 0;
    char stop[64] = "";
    if (S->stop_defined)
        snprintf(stop, sizeof stop, ", stopTime = %.17g", S->stop_time);
    logf_(S, fmi2Error, "fmi2DoStep(currentCommunicationPoint = %.17g, communicationStepSize "
          "= %.17g): %s; the FMU is at t = %.17g%s, steps at most %g s; nothing was done", t,
          h, why, now, stop, MAX_STEP_SIZE);
    return -1;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint) {
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    ENTER("fmi2DoStep", S_STEP_COMPLETE)
    double t = currentCommunicationPoint, h = communicationStepSize;
    if (check_step(S, t, h) != 0)
        return fmi2Error;   /* logged; nothing was done */
    if (native_step(S, t, h))
        return fmi2OK;
    sync_(S);
    int st = bridge->call(S->slave, M_DO_STEP, t, h, 0);
    if (st <= fmi2Warning)
        *S->time = t + h;
    else if (st != fmi2Discard)
        S->state = S_STEP_FAILED;
    /* Discard: refused before anything changed (logged): the instance is still at its
     * communication point and may step again, fmi2Terminated stays false */
    return (fmi2Status)st;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ENTER("fmi2CancelStep", S_ANY)
    logf_(S, fmi2Error, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending here");
    return fmi2Error;
}

/* ---- getters and setters ------------------------------------------------------------ */
#define GET_BODY(fn, KIND, T, FIELD)                                                       \
    ENTER(fn, S_GET)                                                                       \
    if (nvr == 0) return fmi2OK;                                                           \
    NOT_NULL(fn, vr) NOT_NULL(fn, value)                                                   \
    if (check_vrs(S, fn, KIND, vr, nvr) != 0) return fmi2Error;                            \
    if (S->buf.real && S->state != S_INIT) {   /* the face's buffers hold the values */    \
        for (size_t i = 0; i < nvr; i++) value[i] = (T)S->buf.FIELD[vr[i]];                \
        return fmi2OK;                                                                     \
    }                                                                                      \
    return (fmi2Status)bridge->get(S->slave, KIND, vr, nvr, value);

#define SET_BODY(fn, KIND, FIELD, CONV)                                                    \
    ENTER(fn, S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)                                   \
    if (nvr == 0) return fmi2OK;                                                           \
    NOT_NULL(fn, vr) NOT_NULL(fn, value)                                                   \
    if (check_vrs(S, fn, KIND, vr, nvr) != 0) return fmi2Error;                            \
    if (check_settable(S, fn, vr, nvr) != 0) return fmi2Error;                             \
    if (S->buf.real) {                                                                     \
        for (size_t i = 0; i < nvr; i++) {                                                 \
            S->buf.FIELD[vr[i]] = CONV(value[i]);                                          \
            S->buf.changed[vr[i]] = 1;                                                     \
        }                                                                                  \
        return fmi2OK;                                                                     \
    }                                                                                      \
    return (fmi2Status)bridge->set(S->slave, KIND, vr, nvr, value);

#define AS_IS(x) (x)
#define AS_BOOL(x) ((x) != fmi2False)

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    GET_BODY("fmi2GetReal", K_REAL, fmi2Real, real)
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    GET_BODY("fmi2GetInteger", K_INTEGER, fmi2Integer, integer)
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    GET_BODY("fmi2GetBoolean", K_BOOLEAN, fmi2Boolean, boolean)
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    ENTER("fmi2GetString", S_GET)
    if (nvr == 0) return fmi2OK;
    NOT_NULL("fmi2GetString", vr) NOT_NULL("fmi2GetString", value)
    if (check_vrs(S, "fmi2GetString", K_STRING, vr, nvr) != 0) return fmi2Error;
    sync_(S);
    return (fmi2Status)bridge->get(S->slave, K_STRING, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    SET_BODY("fmi2SetReal", K_REAL, real, AS_IS)
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    SET_BODY("fmi2SetInteger", K_INTEGER, integer, AS_IS)
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    SET_BODY("fmi2SetBoolean", K_BOOLEAN, boolean, AS_BOOL)
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    ENTER("fmi2SetString", S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
    if (nvr == 0) return fmi2OK;
    NOT_NULL("fmi2SetString", vr) NOT_NULL("fmi2SetString", value)
    if (check_vrs(S, "fmi2SetString", K_STRING, vr, nvr) != 0) return fmi2Error;
    if (check_settable(S, "fmi2SetString", vr, nvr) != 0) return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        NOT_NULL("fmi2SetString", value[i])
    sync_(S);
    return (fmi2Status)bridge->set(S->slave, K_STRING, vr, nvr, value);
}

/* ---- status ------------------------------------------------------------------------- */
#define STATUS_STATES (S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    ENTER("fmi2GetStatus", STATUS_STATES)
    NOT_NULL("fmi2GetStatus", value)
    logf_(S, fmi2Discard, "fmi2GetStatus(%d): only for fmi2DoStep returning fmi2Pending, "
          "which it never does here", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ENTER("fmi2GetRealStatus", STATUS_STATES)
    NOT_NULL("fmi2GetRealStatus", value)
    if (s != fmi2LastSuccessfulTime) {
        logf_(S, fmi2Discard, "fmi2GetRealStatus: kind %d is not a Real status", (int)s);
        return fmi2Discard;
    }
    *value = *S->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    ENTER("fmi2GetIntegerStatus", STATUS_STATES)
    NOT_NULL("fmi2GetIntegerStatus", value)
    logf_(S, fmi2Discard, "fmi2GetIntegerStatus: there is no Integer status (kind %d)", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    ENTER("fmi2GetBooleanStatus", STATUS_STATES)
    NOT_NULL("fmi2GetBooleanStatus", value)
    if (s != fmi2Terminated) {
        logf_(S, fmi2Discard, "fmi2GetBooleanStatus: kind %d is not a Boolean status", (int)s);
        return fmi2Discard;
    }
    *value = fmi2False;   /* a refused step is recoverable: the FMU never asks to stop */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    ENTER("fmi2GetStringStatus", STATUS_STATES)
    NOT_NULL("fmi2GetStringStatus", value)
    logf_(S, fmi2Discard, "fmi2GetStringStatus: only for fmi2Pending (kind %d)", (int)s);
    return fmi2Discard;
}

/* ---- FMU states --------------------------------------------------------------------- */
static FmuState *find_state(Instance *S, fmi2FMUstate p) {
    for (FmuState *s = S->states; s; s = s->next)
        if ((void *)s == p)
            return s;
    return NULL;
}

/* The state p if it is one of this instance's; else logs and NULL (never dereferenced). */
static FmuState *owned_state(Instance *S, const char *fn, fmi2FMUstate p) {
    FmuState *s = find_state(S, p);
    if (!s)
        logf_(S, fmi2Error, "%s: %p is not an FMU state of this instance", fn, p);
    return s;
}

static void drop_blob(FmuState *s) {
    if (s->blob) bridge->state_free(s->blob);
    s->blob = NULL;
    s->data = NULL;
    s->n = 0;
}

/* The state *p if it is one of this instance's, a new one if *p is NULL; else NULL. */
static FmuState *state_slot(Instance *S, const char *fn, fmi2FMUstate *p) {
    if (*p)
        return owned_state(S, fn, *p);
    FmuState *s = calloc(1, sizeof *s);
    if (!s) {
        logf_(S, fmi2Error, "%s: out of memory", fn);
        return NULL;
    }
    s->magic = STATE_MAGIC;
    s->next = S->states;
    S->states = s;
    return s;
}

static void unlink_state(Instance *S, FmuState *s) {
    for (FmuState **q = &S->states; *q; q = &(*q)->next)
        if (*q == s) { *q = s->next; break; }
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ENTER("fmi2GetFMUstate", S_ANY)
    NOT_NULL("fmi2GetFMUstate", FMUstate)
    int fresh = *FMUstate == NULL;
    FmuState *s = state_slot(S, "fmi2GetFMUstate", FMUstate);
    if (!s) return fmi2Error;
    void *py = NULL;
    sync_(S);
    if (bridge->state_get(S->slave, &py) > fmi2Warning) {
        if (fresh) { unlink_state(S, s); free(s); }
        return fmi2Error;
    }
    bridge->state_free(s->py);   /* reusing a state: the old one goes (no leak) */
    drop_blob(s);
    s->py = py;
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ENTER("fmi2SetFMUstate", S_ANY)
    NOT_NULL("fmi2SetFMUstate", FMUstate)
    FmuState *s = owned_state(S, "fmi2SetFMUstate", FMUstate);
    if (!s) return fmi2Error;
    sync_(S);
    int stepping = 0;
    if (bridge->state_set(S->slave, s->py, &stepping) > fmi2Warning)
        return fmi2Error;    /* the face left the instance as it was */
    S->restored = (S->state & (S_INSTANTIATED | S_INIT)) != 0;
    if (stepping && S->restored) {
        /* a running state set before initialization: the instance steps on from it at
         * once, as in Reference-FMUs (their state holds the state machine's too) and as
         * fmpy's simulate_fmu(fmu_state=...) expects; fmi2SetupExperiment and the
         * initialization calls are then refused, never a silent return to startTime */
        S->state = S_STEP_COMPLETE;
        S->restored = 0;
    }
    if (S->state & (S_STEP_FAILED | S_TERMINATED))
        S->state = S_STEP_COMPLETE;
    if (!S->buf.time)   /* a slave without the Time buffer: ask it */
        S->own_time = bridge->time(S->slave, S->own_time);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ENTER("fmi2FreeFMUstate", S_ANY)
    if (!FMUstate || !*FMUstate) return fmi2OK;
    FmuState *s = owned_state(S, "fmi2FreeFMUstate", *FMUstate);
    if (!s) return fmi2Error;
    unlink_state(S, s);
    bridge->state_free(s->py);
    drop_blob(s);
    s->magic = 0;
    free(s);
    *FMUstate = NULL;
    return fmi2OK;
}

static int state_blob(Instance *S, FmuState *s) {
    if (s->blob) return fmi2OK;
    return bridge->state_bytes(S->slave, s->py, &s->blob, &s->data, &s->n) > fmi2Warning
           ? fmi2Error : fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    ENTER("fmi2SerializedFMUstateSize", S_ANY)
    NOT_NULL("fmi2SerializedFMUstateSize", FMUstate) NOT_NULL("fmi2SerializedFMUstateSize", size)
    FmuState *s = owned_state(S, "fmi2SerializedFMUstateSize", FMUstate);
    if (!s) return fmi2Error;
    if (state_blob(S, s) != fmi2OK) return fmi2Error;
    *size = s->n;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serialized[],
                                 size_t size) {
    ENTER("fmi2SerializeFMUstate", S_ANY)
    NOT_NULL("fmi2SerializeFMUstate", FMUstate) NOT_NULL("fmi2SerializeFMUstate", serialized)
    FmuState *s = owned_state(S, "fmi2SerializeFMUstate", FMUstate);
    if (!s) return fmi2Error;
    if (state_blob(S, s) != fmi2OK) return fmi2Error;
    if (size < s->n) {
        logf_(S, fmi2Error, "fmi2SerializeFMUstate: buffer of %zu bytes, the state needs %zu "
              "(fmi2SerializedFMUstateSize)", size, s->n);
        return fmi2Error;
    }
    memcpy(serialized, s->data, s->n);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ENTER("fmi2DeSerializeFMUstate", S_ANY)
    NOT_NULL("fmi2DeSerializeFMUstate", FMUstate)
    if (size > 0)
        NOT_NULL("fmi2DeSerializeFMUstate", serialized)
    void *py = NULL;
    if (bridge->state_from_bytes(S->slave, size ? serialized : "", size, &py) > fmi2Warning)
        return fmi2Error;   /* the face says why (truncated, another build, ...) */
    FmuState *s = state_slot(S, "fmi2DeSerializeFMUstate", FMUstate);
    if (!s) {
        bridge->state_free(py);
        return fmi2Error;
    }
    bridge->state_free(s->py);
    drop_blob(s);
    s->py = py;
    *FMUstate = s;
    return fmi2OK;
}

/* ---- not provided (the modelDescription says so) ------------------------------------- */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    ENTER("fmi2GetDirectionalDerivative", S_ANY)
    logf_(S, fmi2Error, "fmi2GetDirectionalDerivative: not provided "
          "(providesDirectionalDerivative is false)");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER("fmi2SetRealInputDerivatives", S_ANY)
    logf_(S, fmi2Error, "fmi2SetRealInputDerivatives: not provided "
          "(canInterpolateInputs is false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER("fmi2GetRealOutputDerivatives", S_ANY)
    logf_(S, fmi2Error, "fmi2GetRealOutputDerivatives: not provided "
          "(maxOutputDerivativeOrder is 0)");
    return fmi2Error;
}
