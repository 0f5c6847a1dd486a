/* The interface between the FMU's two libraries (README.md beside this file):
 *
 *   binaries/linux64/<id>.so     fmi2_layer.c: the FMI functions, no Python symbols, so
 *                                that it loads in any host (RTLD_LOCAL, no libpython);
 *   binaries/linux64/<id>_py.so  python_bridge.c: compiled against the build Python's
 *                                headers, loaded by the layer once a libpython is global.
 *
 * The layer does every FMI check (state table, arguments); the bridge only calls the
 * Python slave and says what happened as an fmi2Status. */
#ifndef CATHETER_BRIDGE_H
#define CATHETER_BRIDGE_H

#include <stddef.h>
#include <stdint.h>

#define BRIDGE_ABI 4

enum { K_REAL = 0, K_INTEGER = 1, K_BOOLEAN = 2, K_STRING = 3 };

enum {  /* slave methods called by bridge_call */
    M_SETUP_EXPERIMENT, M_ENTER_INIT, M_EXIT_INIT, M_DO_STEP, M_TERMINATE
};

/* Messages go back to the layer as data: (env, fmi2Status, category, text). */
typedef void (*bridge_log_fn)(void *env, int status, const char *category, const char *msg);

/* The slave's value buffers (_fmi_buffers(), fmi_face.py), indexed by value reference;
 * NULL when the slave has none (any pythonfmu slave): then every get/set calls Python. */
typedef struct {
    double *real;
    int32_t *integer;
    int32_t *boolean;
    uint8_t *changed;     /* set to 1 by a set of that value reference */
    size_t n;             /* length of each buffer */
    int64_t *native;      /* the face's switch for the native step: [0] 1 when the layer
                           * may take the next step natively, [1] generation of the native
                           * entry (a new one when it changes); NULL: the slave has none */
    double *time;         /* "Time": the FMU's time, written by the layer (its owner), read
                           * by the face; NULL: the slave has none (the layer keeps it) */
} BridgeBuffers;

/* The slave's native step (_fmi_native(), fmi_face.py): a C function that steps the model
 * in place, without Python, and the arrays around it (views held by the bridge until
 * the next call, reset or destroy). */
#define BRIDGE_MAX_INPUTS 64
typedef int64_t (*native_step_fn)(int64_t *ctx, double h, int64_t inputs_changed);
typedef struct {
    native_step_fn fn;     /* 0: stepped (its outputs written); else nothing changed */
    int64_t *ctx;          /* fn's first argument */
    double *inputs;        /* fn's inputs: all written by the layer when one changed */
    const double *outputs; /* fn's flat outputs */
    const int32_t *input_index;  /* per value reference: its index in inputs, or -1 */
    const int32_t *output_map;   /* per flat output j: [2j] value reference (or -1),
                                  * [2j + 1] its kind (K_REAL or K_INTEGER) */
    const double *bounds;  /* per value reference: [2 vr] min, [2 vr + 1] max */
    size_t n_inputs, n_outputs;
    uint32_t input_vr[BRIDGE_MAX_INPUTS];  /* the value reference of each input */
} BridgeNative;

typedef struct {
    const char *home;            /* sys.prefix of the Python to start (PyConfig.home) */
    const char *executable;      /* sys.executable (PyConfig.executable), may be "" */
    const char *const *paths;    /* sys.path (PyConfig.module_search_paths) */
    size_t n_paths;
} BridgeStart;

typedef struct {
    int abi;
    const char *python_version;  /* PY_VERSION of the headers it was compiled with */
    /* Start Python unless the process has it; 0 or -1 with a message in err. */
    int (*start)(const BridgeStart *cfg, char *err, size_t n_err);
    /* A new slave object; NULL on failure (logged; *import_error 1 if the model's
     * import failed for a missing module). */
    void *(*create)(const char *resources, const char *module, const char *cls,
                    const char *instance_name, int visible, bridge_log_fn log, void *env,
                    BridgeBuffers *buffers, int *import_error);
    /* Reset: a fresh object of the same class in place (buffers renewed). */
    int (*reset)(void *slave, BridgeBuffers *buffers);
    void (*destroy)(void *slave);
    int (*call)(void *slave, int method, double a, double b, int flag);
    int (*get)(void *slave, int kind, const uint32_t *vr, size_t n, void *out);
    int (*set)(void *slave, int kind, const uint32_t *vr, size_t n, const void *in);
    double (*time)(void *slave, double fallback);  /* slave.time if it has one (slaves
                                                     * without the Time buffer) */
    /* FMU states are opaque Python objects (new references). */
    int (*state_get)(void *slave, void **state);
    int (*state_set)(void *slave, void *state, int *stepping);   /* *stepping: the state
                                                                 * restored is a running one */
    void (*state_free)(void *state);
    /* bytes of a state: *blob is a new reference kept by the caller until freed */
    int (*state_bytes)(void *slave, void *state, void **blob, const char **data, size_t *n);
    int (*state_from_bytes)(void *slave, const char *data, size_t n, void **state);
    /* The slave's native step into *nat: 0, or -1 (logged; *nat zeroed). */
    int (*native)(void *slave, BridgeNative *nat);
    /* Tell the slave that `steps` native steps were taken (before any other call into
     * it, so that Python sees what the native steps did; the time is in Time). */
    int (*native_done)(void *slave, long steps);
} Bridge;

typedef const Bridge *(*bridge_entry_fn)(void);
#define BRIDGE_ENTRY "catheter_bridge"

#endif
