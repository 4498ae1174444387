/*
 * proxy_python.c: find the Python C API, start the interpreter if the host has none, load pythonfmu's library.
 *
 * Done once per process and FMU, on the first fmi2Instantiate (see README.md, "How loading works"):
 *   1. make the Python C API resolvable in the process's global scope:
 *        a. already there (a Python host, or libpython linked into the executable): use it, load nothing;
 *        b. a libpython3.* already mapped but loaded RTLD_LOCAL: promote that same copy with RTLD_NOLOAD;
 *        c. PENDUBOT_LIBPYTHON set: dlopen exactly that (a path or a soname), no fallback;
 *        d. otherwise dlopen the sonames libpython3.13.so.1.0 ... libpython3.8.so.1.0, first that loads wins;
 *   2. if the interpreter is not running, start it under a process-wide lock (two FMUs may get here at once):
 *      Py_SetPythonHome from the library's own location, UTF-8 mode, unbuffered stdio, Py_InitializeEx(0), the
 *      host's SIGINT, SIGPIPE and SIGXFSZ dispositions put back, the GIL released. It is never finalized;
 *   3. dlopen pythonfmu's unchanged library from this file's folder (RTLD_LOCAL) and resolve its fmi2* functions,
 *      then register the exit handler that releases pythonfmu's interpreter state in the right order.
 */
#include "proxy.h"

#include <dlfcn.h>
#include <link.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <wchar.h>

#define REAL_LIBRARY "libpythonfmu-export.so"  /* pythonfmu's library, unchanged, beside this file */
#define OVERRIDE_VARIABLE "PENDUBOT_LIBPYTHON"
#define NEWEST_MINOR 13
#define OLDEST_MINOR 8

PythonFmuFunctions pythonfmu;

static pthread_once_t load_once = PTHREAD_ONCE_INIT;
static int loaded;                 /* 1 once everything below resolved */
static char own_dir[PATH_MAX];     /* folder holding this proxy, absolute, found at load time */
static char load_error[3 * PATH_MAX];
static int (*py_is_initialized)(void);
static void *real_lib;             /* pythonfmu's library */
static void (*release_py_state)(void);  /* pythonfmu's finalizePythonInterpreter */
static int py_state_released;

/* Where this file lives. Done in a constructor because dladdr reports the name the host passed to dlopen,
 * which may be relative to the working directory at that moment. */
__attribute__((constructor)) static void find_own_dir(void)
{
    Dl_info info;
    char resolved[PATH_MAX];
    if (!dladdr((void *)&find_own_dir, &info) || !info.dli_fname || !realpath(info.dli_fname, resolved))
        return;
    char *slash = strrchr(resolved, '/');
    if (!slash) return;
    *slash = '\0';
    snprintf(own_dir, sizeof own_dir, "%s", resolved);
}

static int python_api_in_process(void)
{
    return dlsym(RTLD_DEFAULT, "Py_IsInitialized") && dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
}

/* 1b: a libpython3.* mapped without RTLD_GLOBAL. */
static int find_mapped_libpython(struct dl_phdr_info *info, size_t size, void *data)
{
    (void)size;
    const char *name = info->dlpi_name ? info->dlpi_name : "";
    const char *base = strrchr(name, '/');
    base = base ? base + 1 : name;
    if (strncmp(base, "libpython3.", 11) == 0 && strstr(base, ".so")) {
        snprintf((char *)data, PATH_MAX, "%s", name);
        return 1;
    }
    return 0;
}

static void set_python_home(void)
{
    const char *env_home = getenv("PYTHONHOME");
    if (env_home && *env_home) return;  /* the user chose */
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(RTLD_DEFAULT, "Py_SetPythonHome");
    wchar_t *(*decode)(const char *, size_t *) =
        (wchar_t * (*)(const char *, size_t *)) dlsym(RTLD_DEFAULT, "Py_DecodeLocale");
    const char *(*get_version)(void) = (const char *(*)(void))dlsym(RTLD_DEFAULT, "Py_GetVersion");
    Dl_info info;
    char dir[PATH_MAX], landmark[PATH_MAX + 64];
    if (!set_home || !decode || !get_version) return;
    /* "3.11.2 (main, ...)" -> 3, 11; parsed by hand (sscanf/strtol pick up new glibc symbol versions) */
    const char *v = get_version();
    int major = 0, minor = 0;
    for (; *v >= '0' && *v <= '9'; v++) major = 10 * major + (*v - '0');
    if (*v++ != '.') return;
    for (; *v >= '0' && *v <= '9'; v++) minor = 10 * minor + (*v - '0');
    if (!dladdr((void *)py_is_initialized, &info) || !info.dli_fname || !realpath(info.dli_fname, dir)) return;
    /* walk up from the library's folder to the prefix holding lib/python3.X/os.py (Python's own landmark):
     * /usr/lib/x86_64-linux-gnu/libpython3.11.so.1.0 -> /usr, <prefix>/lib/libpython3.11.so.1.0 -> <prefix>.
     * Without it Python derives its prefix from the first `python3` on PATH or its compiled-in prefix, and a
     * relocated Python dies with "Fatal Python error: init_fs_encoding", taking the host with it. */
    for (char *slash = strrchr(dir, '/'); slash; slash = strrchr(dir, '/')) {
        *slash = '\0';
        snprintf(landmark, sizeof landmark, "%s/lib/python%d.%d/os.py", dir, major, minor);
        if (access(landmark, R_OK) == 0) {
            static wchar_t *home;  /* Python keeps the pointer; it must live as long as the process */
            home = decode(*dir ? dir : "/", NULL);
            if (home) set_home(home);
            return;
        }
    }
}

static int start_python_if_needed(const char *path)
{
    void (*initialize)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "Py_InitializeEx");
    void *(*save_thread)(void) = (void *(*)(void))dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    if (!py_is_initialized()) {                                             /* 2 */
        static const int host_signals[] = {SIGINT, SIGPIPE, SIGXFSZ};
        struct sigaction saved[sizeof host_signals / sizeof host_signals[0]];
        void *(*import)(const char *) = (void *(*)(const char *))dlsym(RTLD_DEFAULT, "PyImport_ImportModule");
        void (*decref)(void *) = (void (*)(void *))dlsym(RTLD_DEFAULT, "Py_DecRef");
        set_python_home();
        int *unbuffered = (int *)dlsym(RTLD_DEFAULT, "Py_UnbufferedStdioFlag");
        if (unbuffered) *unbuffered = 1;  /* never finalized, so nothing flushes print() output at exit */
        /* UTF-8 mode: file names and sys.path entries are UTF-8 whatever the host's locale (none, or "C") */
        int *utf8_mode = (int *)dlsym(RTLD_DEFAULT, "Py_UTF8Mode");
        if (utf8_mode) *utf8_mode = 1;
        for (size_t i = 0; i < sizeof host_signals / sizeof host_signals[0]; i++)
            sigaction(host_signals[i], NULL, &saved[i]);
        initialize(0);
        if (!py_is_initialized()) {
            snprintf(load_error, sizeof load_error, "Python (%s) did not start", *path ? path : "in process");
            return 0;
        }
        /* Python <= 3.10 installs its SIGINT handler when the signal module is first imported (pythonfmu's
         * Python part imports subprocess, which imports signal) even with Py_InitializeEx(0). In a host
         * without Python nothing reads the flag it sets, so Ctrl+C would no longer stop the host. Import it
         * now, then put the host's dispositions back. */
        if (import && decref) {
            void *module = import("signal");
            if (module) decref(module);
        }
        for (size_t i = 0; i < sizeof host_signals / sizeof host_signals[0]; i++)
            sigaction(host_signals[i], &saved[i], NULL);
        save_thread();  /* release the GIL; pythonfmu takes it with PyGILState_Ensure on every call */
    }
    return 1;
}

static int load_python(void)
{
    char path[PATH_MAX] = "";
    void *handle = NULL;
    const char *override = getenv(OVERRIDE_VARIABLE);

    if (python_api_in_process()) {                                          /* 1a */
    } else if (dl_iterate_phdr(find_mapped_libpython, path) &&              /* 1b */
               dlopen(path, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD) && python_api_in_process()) {
    } else if (override && *override) {                                     /* 1c */
        if (!(handle = dlopen(override, RTLD_NOW | RTLD_GLOBAL))) {
            const char *why = dlerror();
            snprintf(load_error, sizeof load_error, "cannot load the Python library %s=%s names: %s",
                     OVERRIDE_VARIABLE, override, why ? why : "unknown error");
            return 0;
        }
        snprintf(path, sizeof path, "%s", override);
    } else {                                                                /* 1d */
        size_t used = snprintf(load_error, sizeof load_error, "no Python 3 shared library found; tried");
        for (int minor = NEWEST_MINOR; minor >= OLDEST_MINOR && !handle; minor--) {
            snprintf(path, sizeof path, "libpython3.%d.so.1.0", minor);
            handle = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
            if (!handle && used < sizeof load_error)
                used += snprintf(load_error + used, sizeof load_error - used, " %s", path);
        }
        if (!handle) {
            if (used < sizeof load_error)
                snprintf(load_error + used, sizeof load_error - used,
                         ". Install one (Debian/Ubuntu: apt-get install libpython3.11) or set %s to the full "
                         "path of a libpython3.X.so.1.0", OVERRIDE_VARIABLE);
            return 0;
        }
    }
    py_is_initialized = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (!py_is_initialized || !dlsym(RTLD_DEFAULT, "Py_InitializeEx") || !dlsym(RTLD_DEFAULT, "PyEval_SaveThread")
        || !python_api_in_process()) {
        snprintf(load_error, sizeof load_error, "the library loaded as Python (%s) lacks the Python C API", path);
        return 0;
    }
    /* Two FMUs (two copies of this proxy, which share no variables) may get here at once on two threads;
     * Python must be started once. stderr's FILE lock is recursive and shared by everything in the process:
     * hold it while checking and starting. */
    flockfile(stderr);
    int started = start_python_if_needed(path);
    funlockfile(stderr);
    return started;
}

/* pythonfmu keeps its interpreter bookkeeping in a static std::shared_ptr whose C++ destructor runs from the
 * exit handlers, and its library destructor (finalizePythonInterpreter, from dlclose or the loader's clean-up at
 * exit) then assigns to that destroyed object: a double free ("corrupted double-linked list") or an invalid write.
 * Releasing it first, through its own function, leaves both later steps with an empty pointer. This handler is
 * registered right after the library loaded, so at exit it runs before that destructor; unload() runs it too. */
static void release_pythonfmu_state(void)
{
    if (real_lib && release_py_state && !py_state_released) {
        py_state_released = 1;
        release_py_state();
    }
}

static void load(void)
{
    char path[PATH_MAX + sizeof REAL_LIBRARY + 1];
    if (!*own_dir) find_own_dir();
    if (!*own_dir) {
        snprintf(load_error, sizeof load_error, "cannot find the folder of the FMU binary (dladdr failed)");
        return;
    }
    if (!load_python()) return;
    snprintf(path, sizeof path, "%s/%s", own_dir, REAL_LIBRARY);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        const char *why = dlerror();
        snprintf(load_error, sizeof load_error, "cannot load %s: %s", path, why ? why : "unknown error");
        return;
    }
#define RESOLVE(name)                                                                                         \
    if (!(*(void **)&pythonfmu.name = dlsym(lib, #name))) {                                                   \
        snprintf(load_error, sizeof load_error, "%s does not export %s", path, #name);                       \
        return;                                                                                               \
    }
#define RESOLVE_X(name, params) RESOLVE(name)
    RESOLVE(fmi2Instantiate)
    RESOLVE(fmi2FreeInstance)
    PYTHONFMU_FUNCTIONS(RESOLVE_X)
#undef RESOLVE_X
#undef RESOLVE
    *(void **)&release_py_state = dlsym(lib, "finalizePythonInterpreter");
    real_lib = lib;
    atexit(release_pythonfmu_state);
    loaded = 1;
}

int python_ready(const char **why)
{
    pthread_once(&load_once, load);
    if (why) *why = load_error;
    return loaded;
}

/* The host unloads this proxy (dlclose) or the process exits: release pythonfmu's state, then close its library
 * as the host would have closed pythonfmu's own binary, so a sweep that loads a fresh copy of the FMU per run
 * does not pile up copies. Safe because pythonfmu found Python running and so owns no interpreter. */
__attribute__((destructor)) static void unload(void)
{
    release_pythonfmu_state();
    if (real_lib) dlclose(real_lib);
    real_lib = NULL;
}
