/*
 * fmi_multi.c - an FMI 2.0 Co-Simulation host in C that loads several FMUs at once and
 * frees and unloads them in any order the command line gives (no Python in this process).
 *
 * usage: fmi_multi COMMAND...   with COMMAND one of
 *   load KEY DIR MODEL_ID GUID   dlopen DIR/binaries/linux64/MODEL_ID.so as KEY
 *   inst KEY NAME                fmi2Instantiate an instance NAME of KEY, set up at t = 0,
 *                                enter and exit Initialization Mode
 *   set NAME VR VALUE            fmi2SetReal
 *   step NAME N                  N calls of fmi2DoStep with h = 1 ms from the instance's time
 *   get NAME VR                  fmi2GetReal; prints "NAME VR %.17g" on stdout
 *   free NAME                    fmi2Terminate and fmi2FreeInstance
 *   unload KEY                   dlclose
 * The FMU's log messages go to stderr as "[instance:status:category] message".
 * exit status: 0 ok, 2 usage, 3 load failure, 4 an FMI call failed, 5 fmi2Instantiate
 * returned NULL.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void* fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef struct {
    void (*logger)(void*, const char*, fmi2Status, const char*, const char*, ...);
    void* (*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void*);
    void (*stepFinished)(void*, fmi2Status);
    void* componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*Instantiate)(const char*, fmi2Type, const char*, const char*,
                                     const fmi2CallbackFunctions*, fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*Setup)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
typedef fmi2Status (*Call)(fmi2Component);
typedef fmi2Status (*RealIO)(fmi2Component, const fmi2ValueReference*, size_t, fmi2Real*);
typedef fmi2Status (*DoStep)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef void (*Free)(fmi2Component);

typedef struct {
    char key[64], guid[128], uri[4096];
    void* so;
    Instantiate instantiate;
    Setup setup;
    Call enter, exit_init, terminate;
    RealIO set_real, get_real;
    DoStep do_step;
    Free free_instance;
} Fmu;

typedef struct {
    char name[64];
    Fmu* fmu;
    fmi2Component c;
    long steps; /* communication points done: t = steps * 1 ms */
} Instance;

static Fmu fmus[16];
static Instance instances[32];
static int n_fmus, n_instances;

static void logger(void* env, const char* name, fmi2Status status, const char* cat, const char* msg, ...)
{
    va_list ap;
    (void)env;
    fprintf(stderr, "[%s:%d:%s] ", name ? name : "", (int)status, cat ? cat : "");
    va_start(ap, msg);
    vfprintf(stderr, msg, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static Fmu* find_fmu(const char* key)
{
    for (int i = 0; i < n_fmus; i++)
        if (fmus[i].so && strcmp(fmus[i].key, key) == 0) return &fmus[i];
    fprintf(stderr, "no loaded FMU %s\n", key);
    exit(2);
}

static Instance* find_instance(const char* name)
{
    for (int i = 0; i < n_instances; i++)
        if (instances[i].c && strcmp(instances[i].name, name) == 0) return &instances[i];
    fprintf(stderr, "no live instance %s\n", name);
    exit(2);
}

#define CHECK(call) do { fmi2Status st_ = (call); if (st_ > fmi2Warning) { \
    fprintf(stderr, "%s failed with status %d\n", #call, (int)st_); return 4; } } while (0)
#define SYM(field, type, name) do { f->field = (type)dlsym(f->so, name); \
    if (!f->field) { fprintf(stderr, "no %s in %s\n", name, lib); return 3; } } while (0)

static int load(const char* key, const char* dir, const char* mid, const char* guid)
{
    char lib[4096];
    if (n_fmus == 16) return 2;
    Fmu* f = &fmus[n_fmus++];
    snprintf(f->key, sizeof f->key, "%s", key);
    snprintf(f->guid, sizeof f->guid, "%s", guid);
    snprintf(f->uri, sizeof f->uri, "file://%s/resources", dir);
    snprintf(lib, sizeof lib, "%s/binaries/linux64/%s.so", dir, mid);
    f->so = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!f->so) { fprintf(stderr, "dlopen %s: %s\n", lib, dlerror()); return 3; }
    SYM(instantiate, Instantiate, "fmi2Instantiate");
    SYM(setup, Setup, "fmi2SetupExperiment");
    SYM(enter, Call, "fmi2EnterInitializationMode");
    SYM(exit_init, Call, "fmi2ExitInitializationMode");
    SYM(terminate, Call, "fmi2Terminate");
    SYM(set_real, RealIO, "fmi2SetReal");
    SYM(get_real, RealIO, "fmi2GetReal");
    SYM(do_step, DoStep, "fmi2DoStep");
    SYM(free_instance, Free, "fmi2FreeInstance");
    return 0;
}

static fmi2CallbackFunctions callbacks = { logger, calloc, free, NULL, NULL };

int main(int argc, char** argv)
{
    setvbuf(stdout, NULL, _IONBF, 0);
    for (int i = 1; i < argc;) {
        const char* cmd = argv[i];
        int rc = 0;
#define NEED(k) if (i + (k) >= argc) { fprintf(stderr, "%s needs %d arguments\n", cmd, k); return 2; }
        if (strcmp(cmd, "load") == 0) {
            NEED(4);
            rc = load(argv[i + 1], argv[i + 2], argv[i + 3], argv[i + 4]);
            i += 5;
        } else if (strcmp(cmd, "inst") == 0) {
            NEED(2);
            Fmu* f = find_fmu(argv[i + 1]);
            if (n_instances == 32) return 2;
            Instance* in = &instances[n_instances++];
            snprintf(in->name, sizeof in->name, "%s", argv[i + 2]);
            in->fmu = f;
            in->steps = 0;
            in->c = f->instantiate(in->name, fmi2CoSimulation, f->guid, f->uri, &callbacks, 0, 0);
            if (!in->c) { fprintf(stderr, "fmi2Instantiate(%s) returned NULL\n", in->name); return 5; }
            CHECK(f->setup(in->c, 0, 0.0, 0.0, 0, 0.0));
            CHECK(f->enter(in->c));
            CHECK(f->exit_init(in->c));
            i += 3;
        } else if (strcmp(cmd, "set") == 0) {
            NEED(3);
            Instance* in = find_instance(argv[i + 1]);
            fmi2ValueReference vr = (fmi2ValueReference)atol(argv[i + 2]);
            double v = atof(argv[i + 3]);
            CHECK(in->fmu->set_real(in->c, &vr, 1, &v));
            i += 4;
        } else if (strcmp(cmd, "step") == 0) {
            NEED(2);
            Instance* in = find_instance(argv[i + 1]);
            long n = atol(argv[i + 2]);
            for (long k = 0; k < n; k++) {
                CHECK(in->fmu->do_step(in->c, in->steps * 1e-3, 1e-3, 1));
                in->steps++;
            }
            i += 3;
        } else if (strcmp(cmd, "get") == 0) {
            NEED(2);
            Instance* in = find_instance(argv[i + 1]);
            fmi2ValueReference vr = (fmi2ValueReference)atol(argv[i + 2]);
            double v;
            CHECK(in->fmu->get_real(in->c, &vr, 1, &v));
            printf("%s %u %.17g\n", in->name, vr, v);
            i += 3;
        } else if (strcmp(cmd, "free") == 0) {
            NEED(1);
            Instance* in = find_instance(argv[i + 1]);
            CHECK(in->fmu->terminate(in->c));
            in->fmu->free_instance(in->c);
            in->c = NULL;
            i += 2;
        } else if (strcmp(cmd, "unload") == 0) {
            NEED(1);
            Fmu* f = find_fmu(argv[i + 1]);
            if (dlclose(f->so) != 0) { fprintf(stderr, "dlclose %s: %s\n", f->key, dlerror()); return 3; }
            f->so = NULL;
            i += 2;
        } else {
            fprintf(stderr, "unknown command %s\n", cmd);
            return 2;
        }
        if (rc) return rc;
    }
    return 0;
}
