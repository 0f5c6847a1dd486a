/* The Python side of the FMU's binary (README.md): calls a pythonfmu slave object
 * through the Python C API. Every entry takes the GIL (PyGILState_Ensure, so any host
 * thread may call), turns a Python exception into fmi2Error with the message logged
 * (the object stays alive), and forwards the slave's log queue as data. Python is
 * started here only when the process has none, and never finalized. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

#include "bridge.h"

enum { ST_OK = 0, ST_WARNING = 1, ST_DISCARD = 2, ST_ERROR = 3, ST_FATAL = 4 };
#define N_NATIVE 6   /* the arrays of _fmi_native(): NATIVE_KEYS */

typedef struct {                   /* the slave's arrays the layer reads and writes */
    PyObject *bufs[4];             /* Real, Integer, Boolean, Changed */
    Py_buffer views[4];
    int have_views;
    PyObject *switch_obj;          /* "Native" of _fmi_buffers: [armed, generation] */
    Py_buffer switch_view;
    PyObject *time_obj;            /* "Time" of _fmi_buffers: [the FMU's time] */
    Py_buffer time_view;
    PyObject *nat_objs[N_NATIVE];  /* the arrays of _fmi_native() */
    Py_buffer nat_views[N_NATIVE];
    int n_nat_views;
} Views;

typedef struct {
    PyObject *cls, *obj, *queue;
    Views v;
    bridge_log_fn log;
    void *env;
    char *resources, *instance_name;
    int visible;
    int import_error;              /* an ImportError was logged (a missing package) */
} Slave;

static const char *BUF_KEYS[4] = {"Real", "Integer", "Boolean", "Changed"};
static const char *BUF_FORMATS[4] = {"d", "i", "i", "B"};

static void say(Slave *s, int status, const char *fmt, ...) {
    char msg[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    s->log(s->env, status, status >= ST_ERROR ? "logStatusError" : "logAll", msg);
}

/* Log the pending Python exception (where: the FMI call) and clear it. */
static int py_error(Slave *s, const char *where) {
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    if (type && PyErr_GivenExceptionMatches(type, PyExc_ImportError))
        s->import_error = 1;
    const char *tname = type ? ((PyTypeObject *)type)->tp_name : "error";
    PyObject *str = value ? PyObject_Str(value) : NULL;
    const char *text = str ? PyUnicode_AsUTF8(str) : NULL;
    if (!text) { PyErr_Clear(); text = "(no message)"; }
    say(s, ST_ERROR, "%s: %s: %s", where, tname, text);
    Py_XDECREF(str);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    return ST_ERROR;
}

/* Forward and empty slave.log_queue (pythonfmu's LogMsg: status, category, msg); the
 * highest status forwarded (ST_OK if none). */
static int drain_log(Slave *s) {
    int worst = ST_OK;
    if (!s->queue || !PyList_Check(s->queue))
        return worst;
    Py_ssize_t n = PyList_GET_SIZE(s->queue);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *m = PyList_GET_ITEM(s->queue, i);
        PyObject *st = PyObject_GetAttrString(m, "status");
        PyObject *cat = PyObject_GetAttrString(m, "category");
        PyObject *txt = PyObject_GetAttrString(m, "msg");
        long status = st ? PyLong_AsLong(st) : ST_OK;
        PyObject *txts = txt ? PyObject_Str(txt) : NULL;
        const char *t = txts ? PyUnicode_AsUTF8(txts) : NULL;
        const char *c = (cat && PyUnicode_Check(cat)) ? PyUnicode_AsUTF8(cat) : NULL;
        if (PyErr_Occurred())
            PyErr_Clear();
        int st_msg = (int)(status < 0 || status > ST_FATAL ? ST_ERROR : status);
        worst = st_msg > worst ? st_msg : worst;
        s->log(s->env, st_msg, c ? c : "logAll", t ? t : "(unreadable message)");
        Py_XDECREF(st);
        Py_XDECREF(cat);
        Py_XDECREF(txt);
        Py_XDECREF(txts);
    }
    if (PyList_SetSlice(s->queue, 0, n, NULL) < 0)
        PyErr_Clear();
    return worst;
}

/* ---- starting Python --------------------------------------------------------------- */
static int start(const BridgeStart *cfg, char *err, size_t n_err) {
    if (Py_IsInitialized())
        return 0;  /* fmpy, libcosimpy, ...: use the host's Python, load nothing */
    PyConfig config;
    PyConfig_InitPythonConfig(&config);
    config.install_signal_handlers = 0;   /* the host's signals stay the host's */
    config.parse_argv = 0;
    config.module_search_paths_set = 1;
    PyStatus st = PyConfig_SetBytesString(&config, &config.home, cfg->home);
    if (!PyStatus_Exception(st) && cfg->executable && *cfg->executable)
        st = PyConfig_SetBytesString(&config, &config.executable, cfg->executable);
    for (size_t i = 0; i < cfg->n_paths && !PyStatus_Exception(st); i++) {
        wchar_t *w = Py_DecodeLocale(cfg->paths[i], NULL);
        if (!w) {
            snprintf(err, n_err, "cannot decode the path %s", cfg->paths[i]);
            PyConfig_Clear(&config);
            return -1;
        }
        st = PyWideStringList_Append(&config.module_search_paths, w);
        PyMem_RawFree(w);
    }
    if (!PyStatus_Exception(st))
        st = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    if (PyStatus_Exception(st)) {
        snprintf(err, n_err, "Python did not start: %s%s%s",
                 st.func ? st.func : "", st.func ? ": " : "", st.err_msg ? st.err_msg : "");
        return -1;
    }
    PyEval_SaveThread();  /* release the GIL: every call takes it with PyGILState_Ensure */
    return 0;
}

/* ---- buffers ----------------------------------------------------------------------- */
static void release_native(Views *v) {
    for (int k = 0; k < v->n_nat_views; k++) {
        PyBuffer_Release(&v->nat_views[k]);
        Py_CLEAR(v->nat_objs[k]);
    }
    v->n_nat_views = 0;
}

static void release_views(Views *v) {
    if (v->have_views)
        for (int k = 0; k < 4; k++)
            PyBuffer_Release(&v->views[k]);
    for (int k = 0; k < 4; k++)
        Py_CLEAR(v->bufs[k]);
    v->have_views = 0;
    if (v->switch_obj) {
        PyBuffer_Release(&v->switch_view);
        Py_CLEAR(v->switch_obj);
    }
    if (v->time_obj) {
        PyBuffer_Release(&v->time_view);
        Py_CLEAR(v->time_obj);
    }
    release_native(v);
}

/* A writable C-contiguous view of d[key] with `format` ("d", "i", "B"; "q": int64, which
 * numpy spells "l" on LP64) and at least `min_len` items; 0, or -1 (no exception left). */
static int view_of(PyObject *d, const char *key, const char *format, Py_ssize_t min_len,
                   PyObject **obj, Py_buffer *v) {
    PyObject *a = PyDict_Check(d) ? PyDict_GetItemString(d, key) : NULL;
    if (!a || PyObject_GetBuffer(a, v, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyErr_Clear();
        return -1;
    }
    int is64 = !strcmp(format, "q") && v->itemsize == 8 && (!strcmp(v->format, "l") ||
                                                            !strcmp(v->format, "q"));
    Py_ssize_t len = v->len / (v->itemsize ? v->itemsize : 1);
    if ((!is64 && strcmp(v->format, format) != 0) || len < min_len) {
        PyBuffer_Release(v);
        return -1;
    }
    Py_INCREF(a);
    *obj = a;
    return 0;
}

/* Take the slave's buffers if it offers them (_fmi_buffers), checking type and size. */
static int take_views(Slave *s, BridgeBuffers *b) {
    memset(b, 0, sizeof *b);
    if (!PyObject_HasAttrString(s->obj, "_fmi_buffers"))
        return 0;
    PyObject *d = PyObject_CallMethod(s->obj, "_fmi_buffers", NULL);
    if (!d)
        return py_error(s, "fmi2Instantiate (_fmi_buffers)");
    int got = 0;
    Py_ssize_t n = -1;
    for (int k = 0; k < 4; k++) {
        PyObject *a = PyDict_Check(d) ? PyDict_GetItemString(d, BUF_KEYS[k]) : NULL;
        if (!a) break;
        if (PyObject_GetBuffer(a, &s->v.views[k], PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS |
                               PyBUF_FORMAT) < 0) {
            PyErr_Clear();
            break;
        }
        Py_buffer *v = &s->v.views[k];
        Py_ssize_t len = v->len / (v->itemsize ? v->itemsize : 1);
        if (strcmp(v->format, BUF_FORMATS[k]) != 0 || (n >= 0 && len != n)) {
            PyBuffer_Release(v);
            break;
        }
        n = len;
        Py_INCREF(a);
        s->v.bufs[k] = a;
        got++;
    }
    /* optional: the switch of a native step (the face offers one when its slave has one) */
    if (got == 4 && view_of(d, "Native", "q", 2, &s->v.switch_obj, &s->v.switch_view) != 0)
        s->v.switch_obj = NULL;
    /* optional: the FMU's time, which the layer owns and the face reads */
    if (got == 4 && view_of(d, "Time", "d", 1, &s->v.time_obj, &s->v.time_view) != 0)
        s->v.time_obj = NULL;
    Py_DECREF(d);
    if (got != 4) {
        for (int k = 0; k < got; k++) {
            PyBuffer_Release(&s->v.views[k]);
            Py_CLEAR(s->v.bufs[k]);
        }
        say(s, ST_WARNING, "_fmi_buffers() must return writable contiguous arrays "
            "Real float64, Integer int32, Boolean int32, Changed uint8 of one length: "
            "using the slave's get/set methods instead");
        return 0;
    }
    s->v.have_views = 1;
    b->real = s->v.views[0].buf;
    b->integer = s->v.views[1].buf;
    b->boolean = s->v.views[2].buf;
    b->changed = s->v.views[3].buf;
    b->n = (size_t)n;
    if (s->v.switch_obj)
        b->native = s->v.switch_view.buf;
    if (s->v.time_obj)
        b->time = s->v.time_view.buf;
    return 0;
}

/* ---- the native step ---------------------------------------------------------------- */
static const char *NATIVE_KEYS[N_NATIVE] = {"context", "inputs", "outputs", "input_index",
                                            "output_map", "bounds"};
static const char *NATIVE_FORMATS[N_NATIVE] = {"q", "d", "d", "i", "i", "d"};

static int native(void *p, BridgeNative *nat) {
    Slave *s = p;
    memset(nat, 0, sizeof *nat);
    PyGILState_STATE g = PyGILState_Ensure();
    release_native(&s->v);
    int rc = -1;
    size_t n_vr = s->v.views[0].len / sizeof(double);
    PyObject *d = PyObject_CallMethod(s->obj, "_fmi_native", NULL);
    PyObject *fn = d && PyDict_Check(d) ? PyDict_GetItemString(d, "fn") : NULL;
    void *addr = fn ? PyLong_AsVoidPtr(fn) : NULL;
    if (!d) {
        py_error(s, "the native step (_fmi_native)");
        goto done;
    }
    for (int k = 0; k < N_NATIVE; k++, s->v.n_nat_views++)
        if (view_of(d, NATIVE_KEYS[k], NATIVE_FORMATS[k], 0, &s->v.nat_objs[k], &s->v.nat_views[k]) != 0)
            break;
    if (PyErr_Occurred())
        PyErr_Clear();
    size_t len[N_NATIVE];
    for (int k = 0; k < s->v.n_nat_views; k++)
        len[k] = s->v.nat_views[k].len / s->v.nat_views[k].itemsize;
    if (!addr || s->v.n_nat_views != N_NATIVE || len[3] != n_vr || len[5] != 2 * n_vr ||
        len[4] != 2 * len[2]) {
        release_native(&s->v);
        say(s, ST_WARNING, "_fmi_native() must return fn (an address) and the arrays context "
            "int64, inputs float64, outputs float64, input_index int32 (one per value "
            "reference), output_map int32 (two per output), bounds float64 (two per value "
            "reference): every step runs through Python instead");
        goto done;
    }
    const int32_t *idx = s->v.nat_views[3].buf, *map = s->v.nat_views[4].buf;
    _Static_assert(BRIDGE_MAX_INPUTS <= 64, "seen: one bit per input");
    uint64_t seen = 0;   /* the inputs named so far, one bit each */
    if (len[1] > BRIDGE_MAX_INPUTS) addr = NULL;
    for (size_t vr = 0; addr && vr < n_vr; vr++) {
        if (idx[vr] >= (int32_t)len[1] || (idx[vr] >= 0 && (seen >> idx[vr] & 1)))
            addr = NULL;
        else if (idx[vr] >= 0) { nat->input_vr[idx[vr]] = (uint32_t)vr; seen |= (uint64_t)1 << idx[vr]; }
    }
    /* each input exactly once (len[1] <= 64 here, or addr is NULL already) */
    if (addr && seen != (len[1] == 64 ? ~(uint64_t)0 : ((uint64_t)1 << len[1]) - 1)) addr = NULL;
    for (size_t j = 0; j < len[2]; j++)
        if (map[2 * j] >= (int32_t)n_vr ||
            (map[2 * j] >= 0 && map[2 * j + 1] != K_REAL && map[2 * j + 1] != K_INTEGER))
            addr = NULL;
    if (!addr) {
        release_native(&s->v);
        memset(nat, 0, sizeof *nat);
        say(s, ST_WARNING, "_fmi_native(): input_index must name each input once (at most "
            "%d), output_map value references and kinds in range: every step runs through "
            "Python instead", BRIDGE_MAX_INPUTS);
        goto done;
    }
    nat->fn = (native_step_fn)addr;
    nat->ctx = s->v.nat_views[0].buf;
    nat->inputs = s->v.nat_views[1].buf;
    nat->outputs = s->v.nat_views[2].buf;
    nat->input_index = idx;
    nat->output_map = map;
    nat->bounds = s->v.nat_views[5].buf;
    nat->n_inputs = len[1];
    nat->n_outputs = len[2];
    rc = 0;
done:
    Py_XDECREF(d);
    drain_log(s);
    PyGILState_Release(g);
    return rc;
}

static int native_done(void *p, long steps) {
    Slave *s = p;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *r = PyObject_CallMethod(s->obj, "_fmi_native_done", "(l)", steps);
    int st = r ? ST_OK : py_error(s, "the native steps (_fmi_native_done)");
    Py_XDECREF(r);
    drain_log(s);
    PyGILState_Release(g);
    return st;
}

/* ---- slaves ------------------------------------------------------------------------ */
static int construct(Slave *s, BridgeBuffers *b) {
    /* the folder's name as the file system spells it (bytes that are not UTF-8 kept by
     * surrogateescape, as os.fsdecode) */
    PyObject *kw = Py_BuildValue("{s:N,s:N,s:O}", "instance_name",
                                 PyUnicode_DecodeUTF8(s->instance_name,
                                                      (Py_ssize_t)strlen(s->instance_name),
                                                      "replace"),
                                 "resources", PyUnicode_DecodeFSDefault(s->resources),
                                 "visible", s->visible ? Py_True : Py_False);
    PyObject *args = PyTuple_New(0);
    s->obj = (kw && args) ? PyObject_Call(s->cls, args, kw) : NULL;
    Py_XDECREF(kw);
    Py_XDECREF(args);
    if (!s->obj)
        return py_error(s, "fmi2Instantiate");
    /* the face stops doubling % for this binary (it passes messages on as data) */
    PyObject *tag = PyUnicode_FromString("catheter-c");
    if (!tag || PyObject_SetAttrString(s->obj, "_fmi_binary", tag) < 0)
        PyErr_Clear();
    Py_XDECREF(tag);
    s->queue = PyObject_GetAttrString(s->obj, "log_queue");
    if (!s->queue)
        PyErr_Clear();
    drain_log(s);
    return take_views(s, b);
}

static void *create(const char *resources, const char *module, const char *cls,
                    const char *instance_name, int visible, bridge_log_fn log, void *env,
                    BridgeBuffers *buffers, int *import_error) {
    *import_error = 0;
    Slave *s = calloc(1, sizeof *s);
    if (!s) return NULL;
    s->log = log;
    s->env = env;
    s->visible = visible;
    s->resources = strdup(resources);
    s->instance_name = strdup(instance_name);
    PyGILState_STATE g = PyGILState_Ensure();
    int st = ST_ERROR;
    /* the FMU's modules (names unique to this build) are found in its resources */
    PyObject *path = PySys_GetObject("path");   /* borrowed */
    PyObject *res = PyUnicode_DecodeFSDefault(resources);
    if (path && res && PySequence_Contains(path, res) == 0)
        PyList_Insert(path, 0, res);
    Py_XDECREF(res);
    PyObject *mod = PyImport_ImportModule(module);
    if (!mod) {
        py_error(s, "fmi2Instantiate (importing the model)");
    } else {
        /* the class, tagged before any instance exists: its __init__ already logs */
        s->cls = PyObject_GetAttrString(mod, cls);
        Py_DECREF(mod);
        if (!s->cls) {
            py_error(s, "fmi2Instantiate (the model class)");
        } else {
            PyObject *tag = PyUnicode_FromString("catheter-c");
            if (!tag || PyObject_SetAttrString(s->cls, "_fmi_binary", tag) < 0)
                PyErr_Clear();
            Py_XDECREF(tag);
            st = construct(s, buffers);
        }
    }
    if (st >= ST_ERROR || !s->obj) {
        *import_error = s->import_error;
        release_views(&s->v);
        Py_CLEAR(s->obj);
        Py_CLEAR(s->queue);
        Py_CLEAR(s->cls);
        PyGILState_Release(g);
        free(s->resources);
        free(s->instance_name);
        free(s);
        return NULL;
    }
    PyGILState_Release(g);
    return s;
}

static int reset(void *p, BridgeBuffers *buffers) {
    Slave *s = p;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *old = s->obj, *oldq = s->queue;
    Views oldv = s->v;
    memset(&s->v, 0, sizeof s->v);
    s->obj = NULL;
    int st = construct(s, buffers);
    if (st >= ST_ERROR || !s->obj) {   /* keep the old object: the instance is unharmed */
        release_views(&s->v);
        Py_CLEAR(s->obj);
        Py_CLEAR(s->queue);
        s->obj = old;
        s->queue = oldq;
        s->v = oldv;
        PyGILState_Release(g);
        return ST_ERROR;
    }
    release_views(&oldv);
    Py_XDECREF(old);
    Py_XDECREF(oldq);
    PyGILState_Release(g);
    return ST_OK;
}

static void destroy(void *p) {
    Slave *s = p;
    if (!s) return;
    PyGILState_STATE g = PyGILState_Ensure();   /* objects are released with the GIL */
    release_views(&s->v);
    Py_CLEAR(s->queue);
    Py_CLEAR(s->obj);
    Py_CLEAR(s->cls);
    PyGILState_Release(g);
    free(s->resources);
    free(s->instance_name);
    free(s);
}

static const char *METHOD_NAMES[] = {"setup_experiment", "enter_initialization_mode",
                                     "exit_initialization_mode", "do_step", "terminate"};
static const char *FMI_NAMES[] = {"fmi2SetupExperiment", "fmi2EnterInitializationMode",
                                  "fmi2ExitInitializationMode", "fmi2DoStep",
                                  "fmi2Terminate"};

/* A lifecycle call. do_step: True -> OK, False -> Discard; exit_initialization_mode:
 * False -> Error (the face refuses bad parameters); an exception -> Error. */
static int call(void *p, int method, double a, double b, int flag) {
    Slave *s = p;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *r;
    const char *name = METHOD_NAMES[method];
    switch (method) {
    case M_SETUP_EXPERIMENT:
        r = flag ? PyObject_CallMethod(s->obj, name, "(dd)", a, b)
                 : PyObject_CallMethod(s->obj, name, "(dO)", a, Py_None);
        break;
    case M_DO_STEP:
        r = PyObject_CallMethod(s->obj, name, "(dd)", a, b);
        break;
    default:
        r = PyObject_CallMethod(s->obj, name, NULL);
    }
    int st = ST_OK;
    if (!r) {
        st = py_error(s, FMI_NAMES[method]);
    } else {
        if (method == M_DO_STEP && PyObject_IsTrue(r) != 1)
            st = ST_DISCARD;
        else if (method == M_EXIT_INIT && r == Py_False)
            st = ST_ERROR;
        Py_DECREF(r);
    }
    /* a step taken with a warning (points past the vessel's end, ...) is fmi2Warning */
    if (drain_log(s) == ST_WARNING && method == M_DO_STEP && st == ST_OK)
        st = ST_WARNING;
    PyGILState_Release(g);
    return st;
}

static const char *GETTERS[] = {"get_real", "get_integer", "get_boolean", "get_string"};
static const char *SETTERS[] = {"set_real", "set_integer", "set_boolean", "set_string"};

static PyObject *vr_list(const uint32_t *vr, size_t n) {
    PyObject *l = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; l && i < n; i++)
        PyList_SET_ITEM(l, (Py_ssize_t)i, PyLong_FromUnsignedLong(vr[i]));
    return l;
}

/* Strings returned by get_string live until the next get_string of this slave. */
static PyObject *string_keep = NULL;

static int get(void *p, int kind, const uint32_t *vr, size_t n, void *out) {
    Slave *s = p;
    PyGILState_STATE g = PyGILState_Ensure();
    int st = ST_OK;
    PyObject *vrs = vr_list(vr, n);
    PyObject *r = vrs ? PyObject_CallMethod(s->obj, GETTERS[kind], "(O)", vrs) : NULL;
    Py_XDECREF(vrs);
    PyObject *seq = r ? PySequence_Fast(r, "a list") : NULL;
    if (!seq || (size_t)PySequence_Fast_GET_SIZE(seq) != n) {
        if (!PyErr_Occurred())
            PyErr_Format(PyExc_ValueError, "%s returned %zd values for %zu references",
                         GETTERS[kind], seq ? PySequence_Fast_GET_SIZE(seq) : -1, n);
        st = py_error(s, GETTERS[kind]);
    } else {
        if (kind == K_STRING) {
            Py_XDECREF(string_keep);
            string_keep = PyList_New(0);
        }
        for (size_t i = 0; i < n && st == ST_OK; i++) {
            PyObject *x = PySequence_Fast_GET_ITEM(seq, (Py_ssize_t)i);
            if (kind == K_REAL) {
                ((double *)out)[i] = PyFloat_AsDouble(x);
            } else if (kind == K_INTEGER) {
                ((int32_t *)out)[i] = (int32_t)PyLong_AsLong(x);
            } else if (kind == K_BOOLEAN) {
                int t = PyObject_IsTrue(x);
                ((int32_t *)out)[i] = t > 0;
            } else {
                PyObject *str = PyObject_Str(x);
                ((const char **)out)[i] = str ? PyUnicode_AsUTF8(str) : "";
                if (str) { PyList_Append(string_keep, str); Py_DECREF(str); }
            }
            if (PyErr_Occurred())
                st = py_error(s, GETTERS[kind]);
        }
    }
    Py_XDECREF(seq);
    Py_XDECREF(r);
    drain_log(s);
    PyGILState_Release(g);
    return st;
}

static int set(void *p, int kind, const uint32_t *vr, size_t n, const void *in) {
    Slave *s = p;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *vrs = vr_list(vr, n), *vals = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; vals && i < n; i++) {
        PyObject *x = kind == K_REAL ? PyFloat_FromDouble(((const double *)in)[i])
                    : kind == K_INTEGER ? PyLong_FromLong(((const int32_t *)in)[i])
                    : kind == K_BOOLEAN ? PyBool_FromLong(((const int32_t *)in)[i])
                    : PyUnicode_DecodeUTF8(((const char *const *)in)[i],
                                           (Py_ssize_t)strlen(((const char *const *)in)[i]),
                                           "replace");
        PyList_SET_ITEM(vals, (Py_ssize_t)i, x);
    }
    PyObject *r = (vrs && vals) ? PyObject_CallMethod(s->obj, SETTERS[kind], "(OO)", vrs, vals)
                                : NULL;
    int st = r ? ST_OK : py_error(s, SETTERS[kind]);
    Py_XDECREF(r);
    Py_XDECREF(vrs);
    Py_XDECREF(vals);
    drain_log(s);
    PyGILState_Release(g);
    return st;
}

static double slave_time(void *p, double fallback) {
    Slave *s = p;
    PyGILState_STATE g = PyGILState_Ensure();
    double t = fallback;
    PyObject *x = PyObject_GetAttrString(s->obj, "time");
    if (x && PyFloat_Check(x))
        t = PyFloat_AsDouble(x);
    if (PyErr_Occurred())
        PyErr_Clear();
    Py_XDECREF(x);
    PyGILState_Release(g);
    return t;
}

/* ---- FMU states -------------------------------------------------------------------- */
static int state_get(void *p, void **state) {
    Slave *s = p;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *r = PyObject_CallMethod(s->obj, "_get_fmu_state", NULL);
    int st = r ? ST_OK : py_error(s, "fmi2GetFMUstate");
    *state = r;
    drain_log(s);
    PyGILState_Release(g);
    return st;
}

static int state_set(void *p, void *state, int *stepping) {
    Slave *s = p;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *r = PyObject_CallMethod(s->obj, "_set_fmu_state", "(O)", (PyObject *)state);
    /* the face says a refused state by False (or an exception), else the phase it is in */
    int st = !r ? py_error(s, "fmi2SetFMUstate") : r == Py_False ? ST_ERROR : ST_OK;
    *stepping = r && PyUnicode_Check(r) && PyUnicode_CompareWithASCIIString(r, "stepping") == 0;
    Py_XDECREF(r);
    drain_log(s);
    PyGILState_Release(g);
    return st;
}

static void state_free(void *state) {
    PyGILState_STATE g = PyGILState_Ensure();
    Py_XDECREF((PyObject *)state);
    PyGILState_Release(g);
}

static int state_bytes(void *p, void *state, void **blob, const char **data, size_t *n) {
    Slave *s = p;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *r = PyObject_CallMethod(s->cls, "_fmu_state_to_bytes", "(O)", (PyObject *)state);
    int st = ST_OK;
    if (!r || !PyBytes_Check(r)) {
        if (r && !PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "_fmu_state_to_bytes must return bytes");
        Py_XDECREF(r);
        r = NULL;
        st = py_error(s, "fmi2SerializeFMUstate");
    } else {
        *data = PyBytes_AS_STRING(r);
        *n = (size_t)PyBytes_GET_SIZE(r);
    }
    *blob = r;
    drain_log(s);
    PyGILState_Release(g);
    return st;
}

static int state_from_bytes(void *p, const char *data, size_t n, void **state) {
    Slave *s = p;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *b = PyBytes_FromStringAndSize(data, (Py_ssize_t)n);
    PyObject *r = b ? PyObject_CallMethod(s->cls, "_fmu_state_from_bytes", "(O)", b) : NULL;
    Py_XDECREF(b);
    int st = r ? ST_OK : py_error(s, "fmi2DeSerializeFMUstate");
    *state = r;
    drain_log(s);
    PyGILState_Release(g);
    return st;
}

static const Bridge BRIDGE = {
    BRIDGE_ABI, PY_VERSION, start, create, reset, destroy, call, get, set, slave_time,
    state_get, state_set, state_free, state_bytes, state_from_bytes, native, native_done,
};

__attribute__((visibility("default"))) const Bridge *catheter_bridge(void) {
    return &BRIDGE;
}
