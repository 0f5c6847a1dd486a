/* Finding and starting Python for the FMU's layer (README.md "Finding Python"): which
 * interpreter (the host's, CATHETER_FMU_PYTHON, the build's, python3 on PATH), loading
 * its libpython RTLD_GLOBAL, the Python bridge (<id>_py.so) and starting Python once per
 * process, also when several builds (each with its own copy of this file, loaded
 * RTLD_LOCAL) are instantiated at once from several threads. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <link.h>
#include <pthread.h>
#include <spawn.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "bridge.h"
#include "python_start.h"

#include "model.h"         /* PY_MINOR, PY_QUERY */

extern char **environ;

/* How long a copy of the layer waits for another one starting Python in this process. */
#define START_WAIT_S 600

static pthread_mutex_t py_lock = PTHREAD_MUTEX_INITIALIZER;   /* this copy's threads */
static const Bridge *bridge = NULL;
static char py_origin[4400] = "the host's Python";   /* which Python runs the model */

const char *python_origin(void) { return py_origin; }

const char *layer_path(void) {
    static char path[4096];
    Dl_info info;
    if (!path[0] && dladdr((void *)&layer_path, &info) && info.dli_fname)
        snprintf(path, sizeof path, "%s", info.dli_fname);
    return path;
}

/* ---- what an interpreter says about itself (PY_QUERY) ------------------------------- */
typedef struct {
    char version[32], libpython[4096], home[4096], executable[4096];
    char *paths[256];
    size_t n_paths;
} Runtime;

static void runtime_clear(Runtime *rt) {
    for (size_t i = 0; i < rt->n_paths; i++)
        free(rt->paths[i]);
    memset(rt, 0, sizeof *rt);
}

static void runtime_line(Runtime *rt, char *line) {
    line[strcspn(line, "\r\n")] = 0;
    char *eq = strchr(line, '=');
    if (!eq) return;
    *eq = 0;
    const char *k = line, *v = eq + 1;
    if (!strcmp(k, "version")) snprintf(rt->version, sizeof rt->version, "%s", v);
    else if (!strcmp(k, "libpython")) snprintf(rt->libpython, sizeof rt->libpython, "%s", v);
    else if (!strcmp(k, "home")) snprintf(rt->home, sizeof rt->home, "%s", v);
    else if (!strcmp(k, "executable")) snprintf(rt->executable, sizeof rt->executable, "%s", v);
    else if (!strcmp(k, "path") && rt->n_paths < 256) rt->paths[rt->n_paths++] = strdup(v);
}

static int runtime_read(FILE *f, Runtime *rt) {
    char line[4200];
    while (fgets(line, sizeof line, f))
        runtime_line(rt, line);
    return rt->version[0] ? 0 : -1;
}

/* Ask an interpreter (a path, or a name looked up on PATH) for its runtime (PY_QUERY,
 * the same question build_fmu.py asked the build Python). */
static int runtime_ask(const char *python, Runtime *rt, char *err, size_t n_err) {
    int fd[2];
    if (pipe(fd) != 0) {
        snprintf(err, n_err, "pipe: %s", strerror(errno));
        return -1;
    }
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, fd[1], 1);
    posix_spawn_file_actions_addclose(&fa, fd[0]);
    char *argv[] = {(char *)python, "-I", "-c", PY_QUERY, NULL};
    pid_t pid;
    int rc = posix_spawnp(&pid, python, &fa, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    close(fd[1]);
    if (rc != 0) {
        close(fd[0]);
        snprintf(err, n_err, "cannot run %s: %s", python, strerror(rc));
        return -1;
    }
    FILE *f = fdopen(fd[0], "r");
    int ok = f ? runtime_read(f, rt) : -1;
    if (f) fclose(f); else close(fd[0]);
    int status = 0;
    waitpid(pid, &status, 0);
    if (ok != 0 || !WIFEXITED(status) || WEXITSTATUS(status) != 0) {
        snprintf(err, n_err, "%s did not answer (exit status %d)", python,
                 WIFEXITED(status) ? WEXITSTATUS(status) : -1);
        return -1;
    }
    return 0;
}

/* Choose the interpreter of a process that has none: CATHETER_FMU_PYTHON if set; else
 * the build's (resources/python_runtime.txt) while its executable and libpython exist;
 * else python3 on PATH, with a warning. 0, or -1 with err set. */
static int runtime_choose(const char *resources, Runtime *rt, char *err, size_t n_err,
                          char *warn, size_t n_warn) {
    char why[4096] = "";
    const char *override = getenv("CATHETER_FMU_PYTHON");
    if (override && *override) {
        if (runtime_ask(override, rt, why, sizeof why) != 0) {
            snprintf(err, n_err, "CATHETER_FMU_PYTHON=%s: %s", override, why);
            return -1;
        }
        snprintf(py_origin, sizeof py_origin, "%s (CATHETER_FMU_PYTHON)", rt->executable);
        return 0;
    }
    char file[4200];
    snprintf(file, sizeof file, "%s/python_runtime.txt", resources);
    FILE *f = fopen(file, "r");
    int read = f && runtime_read(f, rt) == 0;
    if (f) fclose(f);
    /* a venv's libpython is its base interpreter's: gone with the venv is its executable
     * (and its site-packages), so both must exist */
    if (read && access(rt->libpython, R_OK) == 0 && access(rt->executable, X_OK) == 0) {
        snprintf(py_origin, sizeof py_origin, "%s (the build's, resources/python_runtime.txt)",
                 rt->executable);
        return 0;
    }
    char recorded[4200];
    snprintf(recorded, sizeof recorded, "%s", read ? rt->executable : file);
    runtime_clear(rt);
    if (runtime_ask("python3", rt, why, sizeof why) != 0) {
        snprintf(err, n_err, "no Python to run on: the build's (%s) is gone and python3 on "
                 "PATH failed (%s). Set CATHETER_FMU_PYTHON to a Python 3.%d with a shared "
                 "libpython and the packages of resources/requirements.txt, or rebuild the "
                 "FMU", recorded, why, PY_MINOR);
        return -1;
    }
    snprintf(py_origin, sizeof py_origin, "%s (python3 on PATH: the build's is gone)",
             rt->executable);
    snprintf(warn, n_warn, "fmi2Instantiate: the Python recorded at build time (%s) is gone: "
             "running on python3 from PATH, %s (Python %s). CATHETER_FMU_PYTHON=/path/to/python3 "
             "chooses another", recorded, rt->executable, rt->version);
    return 0;
}

/* ---- one start per process ------------------------------------------------------------
 * Each build's .so has its own copy of this file (RTLD_LOCAL), so a mutex here cannot
 * serialise two builds. The lock all copies find is a name in Linux's abstract socket
 * namespace carrying the process id: bind() succeeds for one socket at a time, and the
 * kernel frees the name when the socket is closed or the process dies (nothing left on
 * disk, no stale lock after a crash). The lock's socket, NO_LOCK where the process may
 * not make sockets (a sandbox: the start is then serialised within this copy only), or
 * -1 with err set (another copy has been starting Python for START_WAIT_S). */
#define NO_LOCK (-2)
static int process_lock(char *err, size_t n_err) {
    struct sockaddr_un a;
    memset(&a, 0, sizeof a);
    a.sun_family = AF_UNIX;
    int len = snprintf(a.sun_path + 1, sizeof a.sun_path - 1, "catheter-fmu-python-start-%ld",
                       (long)getpid());
    socklen_t alen = (socklen_t)(offsetof(struct sockaddr_un, sun_path) + 1 + (size_t)len);
    int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd < 0)
        return NO_LOCK;
    struct timespec pause = {0, 1000000};   /* 1 ms */
    for (long waited = 0; bind(fd, (struct sockaddr *)&a, alen) != 0; waited++) {
        if (errno != EADDRINUSE) {
            close(fd);
            return NO_LOCK;
        }
        if (waited > START_WAIT_S * 1000L) {
            snprintf(err, n_err, "another FMU in this process has been starting Python for "
                     "more than %d s", START_WAIT_S);
            close(fd);
            return -1;
        }
        nanosleep(&pause, NULL);
    }
    return fd;
}

/* A libpython mapped in the process but not visible globally (a host that loaded its
 * own Python RTLD_LOCAL): starting a second Python beside it aborts the host later. */
static int find_libpython(struct dl_phdr_info *info, size_t size, void *data) {
    (void)size;
    const char *base = info->dlpi_name ? strrchr(info->dlpi_name, '/') : NULL;
    base = base ? base + 1 : info->dlpi_name;
    if (base && !strncmp(base, "libpython3", 10)) {
        snprintf((char *)data, 4096, "%s", info->dlpi_name);
        return 1;
    }
    return 0;
}

typedef const char *(*version_fn)(void);

/* The bridge's library beside this one (<id>.so -> <id>_py.so), checked. */
static const Bridge *load_bridge(char *err, size_t n_err) {
    char lib[4200];
    snprintf(lib, sizeof lib, "%s", layer_path());
    size_t L = strlen(lib);
    if (L > 3 && !strcmp(lib + L - 3, ".so"))
        lib[L - 3] = 0;
    strncat(lib, "_py.so", sizeof lib - strlen(lib) - 1);
    void *h = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    bridge_entry_fn entry = h ? (bridge_entry_fn)dlsym(h, BRIDGE_ENTRY) : NULL;
    if (!entry) {
        snprintf(err, n_err, "cannot load the FMU's Python bridge %s: %s", lib, dlerror());
        return NULL;
    }
    const Bridge *b = entry();
    if (b->abi != BRIDGE_ABI) {
        snprintf(err, n_err, "%s: bridge ABI %d, expected %d (a mixed build)", lib, b->abi,
                 BRIDGE_ABI);
        return NULL;
    }
    return b;
}

/* With the process lock held: a global Python (the host's, or started by another copy),
 * else one chosen and loaded; then the bridge, which starts it unless it runs. */
static const Bridge *start_locked(const char *resources, char *err, size_t n_err, char *warn,
                                  size_t n_warn) {
    Runtime rt;
    memset(&rt, 0, sizeof rt);
    const Bridge *b = NULL;
    version_fn get_version = (version_fn)dlsym(RTLD_DEFAULT, "Py_GetVersion");
    if (!get_version) {
        char private_lib[4096] = "";
        if (dl_iterate_phdr(find_libpython, private_lib)) {
            snprintf(err, n_err, "the process already has a Python loaded privately "
                     "(RTLD_LOCAL: %s), and a second Python beside it would abort the host: "
                     "load that libpython with RTLD_GLOBAL, or run the FMU in a process "
                     "without it", private_lib);
            goto done;
        }
        if (runtime_choose(resources, &rt, err, n_err, warn, n_warn) != 0)
            goto done;
        char want[16];
        snprintf(want, sizeof want, "3.%d", PY_MINOR);
        if (strcmp(rt.version, want) != 0) {
            snprintf(err, n_err, "this FMU was built for Python %s, and the Python found is "
                     "%s: set CATHETER_FMU_PYTHON to a Python %s or rebuild the FMU with "
                     "that Python (%s)", want, rt.version, want, rt.executable);
            goto done;
        }
        if (!rt.libpython[0]) {
            snprintf(err, n_err, "the Python found has no shared libpython (a build without "
                     "--enable-shared): set CATHETER_FMU_PYTHON to a Python %s with a shared "
                     "libpython (found: %s)", want, rt.executable);
            goto done;
        }
        if (!dlopen(rt.libpython, RTLD_NOW | RTLD_GLOBAL)) {
            snprintf(err, n_err, "cannot load %s: %s", rt.libpython, dlerror());
            goto done;
        }
        get_version = (version_fn)dlsym(RTLD_DEFAULT, "Py_GetVersion");
        if (!get_version) {
            snprintf(err, n_err, "no Py_GetVersion in the process after loading %s",
                     rt.libpython);
            goto done;
        }
    }
    const char *v = get_version();
    char want[16];
    snprintf(want, sizeof want, "3.%d.", PY_MINOR);
    if (strncmp(v, want, strlen(want)) != 0) {
        /* the version number first: the rest of Py_GetVersion() is build details */
        snprintf(err, n_err, "this FMU was built for Python 3.%d, and the process runs Python "
                 "%.*s: rebuild the FMU with that Python", PY_MINOR, (int)strcspn(v, " "), v);
        goto done;
    }
    b = load_bridge(err, n_err);
    if (b) {
        BridgeStart cfg = {rt.home, rt.executable, (const char *const *)rt.paths, rt.n_paths};
        if (b->start(&cfg, err, n_err) != 0)
            b = NULL;
    }
done:
    runtime_clear(&rt);
    return b;
}

const Bridge *python_ready(const char *resources, char *err, size_t n_err, char *warn,
                           size_t n_warn) {
    if (n_warn) warn[0] = 0;
    pthread_mutex_lock(&py_lock);
    if (!bridge) {
        int fd = process_lock(err, n_err);
        if (fd != -1)
            bridge = start_locked(resources, err, n_err, warn, n_warn);
        if (fd >= 0)
            close(fd);
    }
    const Bridge *b = bridge;
    pthread_mutex_unlock(&py_lock);
    return b;
}
