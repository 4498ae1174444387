/*
 * fmi2_host: the smallest FMI 2.0 co-simulation importer, a C program with no Python in it.
 * Used by tests/test_native_host.py to prove that FMUs load, simulate and let the process exit cleanly.
 *
 *   fmi2_host [--parallel] [--free-at-exit] [--uri FORM] N_STEPS STEP_S FMU [FMU ...]
 *                                          with FMU = UNZIPPED_DIR:MODEL_IDENTIFIER:GUID[:VR,VR,...]
 *
 * For every FMU it dlopen()s UNZIPPED_DIR/binaries/linux64/MODEL_IDENTIFIER.so (RTLD_LOCAL, as FMI importers
 * do) and instantiates it; then it runs all of them side by side (no connections) for N_STEPS doStep calls of
 * STEP_S from t = 0 (t_k = k * STEP_S), printing "t,v..." with the listed real value references of every FMU
 * at every communication point. Finally it terminates and frees every instance, dlclose()s every library and
 * returns 0 only if every call returned fmi2OK. On stderr it reports whether SIGINT kept the disposition it had
 * before the FMUs were loaded ("sigint: unchanged" or "sigint: changed") and which Python libraries are mapped
 * ("libpython: PATH", read from /proc/self/maps).
 *
 *   --parallel      instantiate all FMUs at the same moment, each on its own thread (as parallel masters do)
 *   --free-at-exit  free the instances and close the libraries from an atexit handler registered before any
 *                   FMU is loaded (as a C++ host with static objects does), instead of before main returns
 *   --uri FORM      how the resource location is written (RFC 8089): "file3" file:///dir (default, the folder
 *                   as is, not encoded), "file1" file:/dir, "localhost" file://localhost/dir, "encoded"
 *                   file:///dir with every byte but [A-Za-z0-9/] percent-encoded
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef int fmi2Status;
typedef struct {
    void (*logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} Callbacks;

#define MAX_FMUS 16
#define MAX_VRS 64

typedef struct {
    char *dir, *model, *guid;
    void *lib;
    fmi2Component c;
    size_t n_vr;
    fmi2ValueReference vr[MAX_VRS];
    fmi2Component (*instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int);
    void (*free_instance)(fmi2Component);
    fmi2Status (*setup_experiment)(fmi2Component, int, double, double, int, double);
    fmi2Status (*enter_initialization)(fmi2Component);
    fmi2Status (*exit_initialization)(fmi2Component);
    fmi2Status (*terminate)(fmi2Component);
    fmi2Status (*get_real)(fmi2Component, const fmi2ValueReference *, size_t, double *);
    fmi2Status (*do_step)(fmi2Component, double, double, int);
} Fmu;

static void logger(void *env, const char *name, fmi2Status status, const char *category, const char *message, ...)
{
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s] status %d %s: ", name ? name : "?", status, category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static void report_libpython(void)
{
    char line[PATH_MAX + 256], seen[8][PATH_MAX];
    int n_seen = 0;
    FILE *maps = fopen("/proc/self/maps", "r");
    if (!maps) return;
    while (fgets(line, sizeof line, maps)) {
        char *path = strchr(line, '/');
        if (!path || !strstr(path, "/libpython3")) continue;
        path[strcspn(path, "\n")] = '\0';
        int known = 0;
        for (int i = 0; i < n_seen; i++) known |= strcmp(seen[i], path) == 0;
        if (!known && n_seen < 8) {
            snprintf(seen[n_seen++], PATH_MAX, "%s", path);
            fprintf(stderr, "libpython: %s\n", path);
        }
    }
    fclose(maps);
}

static int parse(char *spec, Fmu *f)
{
    f->dir = strtok(spec, ":");
    f->model = strtok(NULL, ":");
    f->guid = strtok(NULL, ":");
    char *vrs = strtok(NULL, ":");
    if (!f->dir || !f->model || !f->guid) return 0;
    for (char *v = vrs ? strtok(vrs, ",") : NULL; v && f->n_vr < MAX_VRS; v = strtok(NULL, ","))
        f->vr[f->n_vr++] = (fmi2ValueReference)strtoul(v, NULL, 10);
    return 1;
}

#define LOAD(field, name)                                                                                     \
    if (!(*(void **)&f->field = dlsym(f->lib, name))) {                                                       \
        fprintf(stderr, "%s does not export %s\n", path, name);                                               \
        return 0;                                                                                             \
    }

static int load(Fmu *f)
{
    char path[PATH_MAX + 256];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", f->dir, f->model);
    if (!(f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL))) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 0;
    }
    LOAD(instantiate, "fmi2Instantiate")
    LOAD(free_instance, "fmi2FreeInstance")
    LOAD(setup_experiment, "fmi2SetupExperiment")
    LOAD(enter_initialization, "fmi2EnterInitializationMode")
    LOAD(exit_initialization, "fmi2ExitInitializationMode")
    LOAD(terminate, "fmi2Terminate")
    LOAD(get_real, "fmi2GetReal")
    LOAD(do_step, "fmi2DoStep")
    return 1;
}

static Fmu fmus[MAX_FMUS];
static int n_fmus;
static const char *uri_form = "file3";
static Callbacks callbacks = {logger, calloc, free, NULL, NULL};
static pthread_barrier_t barrier;

static void *instantiate(void *arg)
{
    Fmu *f = arg;
    char resources[3 * PATH_MAX + 256], encoded[3 * PATH_MAX] = "";
    const char *prefix = strcmp(uri_form, "file1") == 0 ? "file:" : strcmp(uri_form, "localhost") == 0
                         ? "file://localhost" : "file://";
    if (strcmp(uri_form, "encoded") == 0) {
        size_t n = 0;
        for (const unsigned char *c = (const unsigned char *)f->dir; *c && n + 4 < sizeof encoded; c++) {
            int plain = (*c >= 'a' && *c <= 'z') || (*c >= 'A' && *c <= 'Z') || (*c >= '0' && *c <= '9') || *c == '/';
            n += plain ? (size_t)snprintf(encoded + n, 2, "%c", *c) : (size_t)snprintf(encoded + n, 4, "%%%02X", *c);
        }
    }
    snprintf(resources, sizeof resources, "%s%s/resources", prefix, *encoded ? encoded : f->dir);
    pthread_barrier_wait(&barrier);
    f->c = f->instantiate(f->model, 1 /* fmi2CoSimulation */, f->guid, resources, &callbacks, 0, 0);
    return NULL;
}

static void free_all(void)
{
    for (int i = 0; i < n_fmus; i++) {
        fmus[i].free_instance(fmus[i].c);
        dlclose(fmus[i].lib);
    }
}

#define CHECK(call)                                                                                           \
    if ((call) != 0) {                                                                                        \
        fprintf(stderr, "%s: %s failed\n", fmus[i].model, #call);                                             \
        return 1;                                                                                             \
    }

int main(int argc, char **argv)
{
    int parallel = 0, free_at_exit = 0, first = 1;
    for (; first < argc && strncmp(argv[first], "--", 2) == 0; first++) {
        if (strcmp(argv[first], "--parallel") == 0) parallel = 1;
        else if (strcmp(argv[first], "--free-at-exit") == 0) free_at_exit = 1;
        else if (strcmp(argv[first], "--uri") == 0 && first + 1 < argc) uri_form = argv[++first];
        else first = argc;
    }
    int n = argc - first - 2;
    if (n < 1 || n > MAX_FMUS) {
        fprintf(stderr, "usage: %s [--parallel] [--free-at-exit] [--uri FORM] N_STEPS STEP_S DIR:MODEL:GUID[:VR,...] ...\n",
                argv[0]);
        return 2;
    }
    long n_steps = atol(argv[first]);
    double step = atof(argv[first + 1]);
    struct sigaction before, after;
    sigaction(SIGINT, NULL, &before);
    if (free_at_exit) atexit(free_all);

    for (int i = 0; i < n; i++) {
        if (!parse(argv[first + 2 + i], &fmus[i])) {
            fprintf(stderr, "bad FMU argument %s\n", argv[first + 2 + i]);
            return 2;
        }
        if (!load(&fmus[i])) return 2;
    }
    pthread_t threads[MAX_FMUS];
    pthread_barrier_init(&barrier, NULL, parallel ? (unsigned)n : 1);
    for (int i = 0; i < n; i++) {
        if (parallel) pthread_create(&threads[i], NULL, instantiate, &fmus[i]);
        else instantiate(&fmus[i]);
    }
    for (int i = 0; parallel && i < n; i++) pthread_join(threads[i], NULL);
    for (int i = 0; i < n; i++) {
        if (!fmus[i].c) {
            fprintf(stderr, "%s: fmi2Instantiate returned NULL\n", fmus[i].model);
            return 1;
        }
    }
    n_fmus = n;
    sigaction(SIGINT, NULL, &after);
    fprintf(stderr, "sigint: %s\n", after.sa_handler == before.sa_handler ? "unchanged" : "changed");
    report_libpython();

    for (int i = 0; i < n; i++) {
        CHECK(fmus[i].setup_experiment(fmus[i].c, 0, 0.0, 0.0, 1, n_steps * step))
        CHECK(fmus[i].enter_initialization(fmus[i].c))
        CHECK(fmus[i].exit_initialization(fmus[i].c))
    }
    for (long k = 0;; k++) {
        double t = k * step, values[MAX_VRS];
        printf("%.17g", t);
        for (int i = 0; i < n; i++) {
            CHECK(fmus[i].get_real(fmus[i].c, fmus[i].vr, fmus[i].n_vr, values))
            for (size_t j = 0; j < fmus[i].n_vr; j++) printf(",%.17g", values[j]);
        }
        printf("\n");
        if (k == n_steps) break;
        for (int i = 0; i < n; i++) CHECK(fmus[i].do_step(fmus[i].c, t, step, 1))
    }
    for (int i = 0; i < n; i++) CHECK(fmus[i].terminate(fmus[i].c))
    if (!free_at_exit) {
        free_all();
        n_fmus = 0;
    }
    return 0;
}
