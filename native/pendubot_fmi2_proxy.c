/*
 * pendubot_fmi2_proxy: the Linux binary of the Pendubot FMUs.
 *
 * pythonfmu's library (libpythonfmu-export.so) calls the Python C API but does not link libpython, so it only
 * loads in a process that already holds one (fmpy, libcosimpy). This proxy takes its place as
 * binaries/linux64/<modelIdentifier>.so, exports the same fmi2* functions, and on the first fmi2Instantiate:
 *
 *   1. makes sure the Python C API is resolvable in the process's global scope:
 *        a. already there (a Python host, or libpython linked into the executable): use it, load nothing;
 *        b. a libpython3.* already mapped but loaded RTLD_LOCAL (Python embedded privately): promote that same
 *           copy to global scope with RTLD_NOLOAD, so no second copy is loaded;
 *        c. PENDUBOT_LIBPYTHON set: dlopen exactly that (a path or a soname), no fallback;
 *        d. otherwise dlopen the sonames libpython3.13.so.1.0 ... libpython3.8.so.1.0, first that loads wins;
 *           the dynamic linker searches its usual places (DT_RUNPATH of the host, LD_LIBRARY_PATH,
 *           /etc/ld.so.cache, /lib, /usr/lib);
 *   2. if the interpreter is not running (a host without Python), starts it, under a process-wide lock (two
 *      FMUs may get here at once): Py_SetPythonHome from the loaded library's own location (unless
 *      PYTHONHOME is set), so the standard library found matches the library whatever `python3` is first on
 *      PATH; Py_InitializeEx(0) and the host's SIGINT, SIGPIPE and SIGXFSZ dispositions restored (Ctrl+C
 *      still stops the host); then releases the GIL. It is never
 *      finalized: it lives until the process ends, so an instance freed late (a C++ static destructor, an
 *      atexit handler) still works, and exit runs no Python code;
 *   3. dlopens pythonfmu's unchanged library from the same folder as this file (libpythonfmu-export.so) with
 *      RTLD_LOCAL, and forwards every fmi2* call to it through function pointers.
 *
 * So pythonfmu always finds Python running, in every host, which is the mode fmpy and libcosimpy use: its own
 * start-up (Py_Initialize on a private thread, Py_Finalize from its library destructor) never runs, and its
 * library can be closed whenever the host unloads this proxy (see unload()). libpython is never closed.
 *
 * Nothing here depends on the build machine: no paths are compiled in, and the glibc symbols used are bound
 * to their oldest versions (see GLIBC_COMPAT below), so this file needs no newer glibc than pythonfmu's own.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <link.h>
#include <pthread.h>
#include <signal.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <wchar.h>

/* glibc 2.34 moved dlopen & co. and pthread_once into libc under a new symbol version. Bind to the
 * original versions (present in every glibc, in libdl/libpthread before 2.34 and in libc since), and link
 * libdl/libpthread explicitly (see Makefile), so the proxy runs on older glibc too. */
#if defined(__x86_64__) && defined(__GLIBC__)
#define GLIBC_COMPAT(sym) __asm__(".symver " #sym "," #sym "@GLIBC_2.2.5")
GLIBC_COMPAT(dlopen);
GLIBC_COMPAT(dlclose);
GLIBC_COMPAT(dlsym);
GLIBC_COMPAT(dladdr);
GLIBC_COMPAT(dlerror);
GLIBC_COMPAT(pthread_once);
#endif

#define EXPORT __attribute__((visibility("default")))

/* ---- FMI 2.0 types (fmi2TypesPlatform.h / fmi2FunctionTypes.h, standard "default" platform) ---- */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* ---- the forwarded functions: X(name, parameter list, argument list); all return fmi2Status ---- */
#define FMI2_STATUS_FUNCTIONS(X)                                                                              \
    X(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]),       \
      (c, on, n, categories))                                                                                 \
    X(fmi2SetupExperiment,                                                                                    \
      (fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real t0, fmi2Boolean stopDefined,           \
       fmi2Real tStop),                                                                                       \
      (c, tolDefined, tol, t0, stopDefined, tStop))                                                           \
    X(fmi2EnterInitializationMode, (fmi2Component c), (c))                                                   \
    X(fmi2ExitInitializationMode, (fmi2Component c), (c))                                                    \
    X(fmi2Terminate, (fmi2Component c), (c))                                                                 \
    X(fmi2Reset, (fmi2Component c), (c))                                                                     \
    X(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v))  \
    X(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),           \
      (c, vr, n, v))                                                                                          \
    X(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),           \
      (c, vr, n, v))                                                                                          \
    X(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),             \
      (c, vr, n, v))                                                                                          \
    X(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]),           \
      (c, vr, n, v))                                                                                          \
    X(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),     \
      (c, vr, n, v))                                                                                          \
    X(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),     \
      (c, vr, n, v))                                                                                          \
    X(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),       \
      (c, vr, n, v))                                                                                          \
    X(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate * s), (c, s))                                          \
    X(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))                                            \
    X(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate * s), (c, s))                                         \
    X(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t * size), (c, s, size))            \
    X(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size),               \
      (c, s, bytes, size))                                                                                    \
    X(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate * s),     \
      (c, bytes, size, s))                                                                                    \
    X(fmi2GetDirectionalDerivative,                                                                           \
      (fmi2Component c, const fmi2ValueReference vUnknown[], size_t nUnknown,                                 \
       const fmi2ValueReference vKnown[], size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]),     \
      (c, vUnknown, nUnknown, vKnown, nKnown, dvKnown, dvUnknown))                                            \
    X(fmi2SetRealInputDerivatives,                                                                            \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],                   \
       const fmi2Real value[]),                                                                               \
      (c, vr, n, order, value))                                                                               \
    X(fmi2GetRealOutputDerivatives,                                                                           \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], fmi2Real value[]), \
      (c, vr, n, order, value))                                                                               \
    X(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior), (c, t, h, noSetPrior))  \
    X(fmi2CancelStep, (fmi2Component c), (c))                                                                \
    X(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Status * v), (c, s, v))                   \
    X(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Real * v), (c, s, v))                 \
    X(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Integer * v), (c, s, v))           \
    X(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Boolean * v), (c, s, v))           \
    X(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind s, fmi2String * v), (c, s, v))

typedef fmi2Component (*Instantiate_t)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                       const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef void (*FreeInstance_t)(fmi2Component);

static struct {
    Instantiate_t fmi2Instantiate;
    FreeInstance_t fmi2FreeInstance;
#define FIELD(name, params, args) fmi2Status(*name) params;
    FMI2_STATUS_FUNCTIONS(FIELD)
#undef FIELD
} real;

#define REAL_LIBRARY "libpythonfmu-export.so"  /* pythonfmu's library, unchanged, beside this file */
#define OVERRIDE_VARIABLE "PENDUBOT_LIBPYTHON"
#define NEWEST_MINOR 13
#define OLDEST_MINOR 8

static pthread_once_t load_once = PTHREAD_ONCE_INIT;
static int loaded;                 /* 1 once everything below resolved */
static char own_dir[PATH_MAX];     /* folder holding this proxy, absolute, found at load time */
static char load_error[3 * PATH_MAX];
static int (*py_is_initialized)(void);
static void *real_lib;             /* pythonfmu's library */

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

static int start_python_if_needed(const char *path);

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
    if (!(*(void **)&real.name = dlsym(lib, #name))) {                                                        \
        snprintf(load_error, sizeof load_error, "%s does not export %s", path, #name);                       \
        return;                                                                                               \
    }
#define RESOLVE_X(name, params, args) RESOLVE(name)
    RESOLVE(fmi2Instantiate)
    RESOLVE(fmi2FreeInstance)
    FMI2_STATUS_FUNCTIONS(RESOLVE_X)
#undef RESOLVE_X
#undef RESOLVE
    real_lib = lib;
    loaded = 1;
}

/* The host unloads this proxy (dlclose) or the process exits: close pythonfmu's library as the host would
 * have closed pythonfmu's own binary, so a sweep that loads a fresh copy of the FMU per run does not pile up
 * copies. It is safe because pythonfmu found Python running and so owns nothing (no thread, no Py_Finalize).
 * At exit the dynamic linker holds every library open, so this only drops our reference. */
__attribute__((destructor)) static void unload(void)
{
    if (real_lib) dlclose(real_lib);
}

/* ---- exported FMI functions ---- */

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    pthread_once(&load_once, load);
    if (!loaded) {
        fprintf(stderr, "[%s] FMU binary cannot start Python: %s\n", instanceName ? instanceName : "?",
                load_error);
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "%s", load_error);
        return NULL;
    }
    return real.fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions, visible,
                                loggingOn);
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    if (loaded) real.fmi2FreeInstance(c);
}

/* an instance exists only after a successful fmi2Instantiate, so `loaded` is set whenever these are valid */
#define FORWARD(name, params, args)                                                                           \
    EXPORT fmi2Status name params { return loaded ? real.name args : fmi2Error; }
FMI2_STATUS_FUNCTIONS(FORWARD)
#undef FORWARD
