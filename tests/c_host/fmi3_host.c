/*
 * fmi3_host.c - a co-simulation host in C (no Python in this process) that loads FMI 3.0 and
 * FMI 2.0 FMUs side by side and runs the calls its command line gives, printing the status
 * of each and going on whatever it is (a host that is not stopped by an FMU's error).
 *
 * The FMI 3.0 declarations below are written from the FMI 3.0 standard, independently of
 * the FMU's own (cosim/shim/fmi3_types.h), so a wrong type there shows here.
 *
 * usage: fmi3_host COMMAND...   with COMMAND one of
 *   load2 KEY DIR MODEL_ID GUID    dlopen DIR/binaries/linux64/MODEL_ID.so (FMI 2.0)
 *   load3 KEY DIR MODEL_ID TOKEN   dlopen DIR/binaries/x86_64-linux/MODEL_ID.so (FMI 3.0)
 *   inst KEY NAME                  instantiate (co-simulation, logging off)
 *   init NAME START                FMI 2.0: setup experiment at START, enter Initialization Mode;
 *                                  FMI 3.0: enter Initialization Mode at START (no stop time)
 *   exit NAME                      exit Initialization Mode
 *   set NAME VR VALUE              fmi2SetReal / fmi3SetFloat64
 *   sets NAME VR TEXT              fmi2SetString / fmi3SetString
 *   get NAME VR                    fmi2GetReal / fmi3GetFloat64; prints "value NAME VR %.17g"
 *   step NAME N                    N steps of 1 ms from the instance's time
 *   get32 NAME VR                  fmi3GetFloat32 (a type the FMUs have no variables of)
 *   event NAME                     fmi3EnterEventMode (not supported by co-simulation FMUs without events)
 *   dirder NAME VR_OUT VR_IN       fmi3GetDirectionalDerivative
 *   free NAME                      terminate and free
 *   unload KEY                     dlclose
 * Every call prints "status NAME CALL N" (N the status code); the FMU's log messages go to
 * stderr as "[NAME:status:category] message".
 * exit status: 0 when every command ran (whatever the statuses), 2 usage, 3 load failure.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* FMI 3.0 */
typedef void* fmi3Instance;
typedef int fmi3StatusCode; /* fmi3OK 0, fmi3Warning 1, fmi3Discard 2, fmi3Error 3, fmi3Fatal 4 */
typedef void (*fmi3Log)(void* env, int status, const char* category, const char* message);
typedef fmi3Instance (*fmi3Inst)(const char* name, const char* token, const char* resources, bool visible,
                                 bool logging, bool eventMode, bool earlyReturn, const uint32_t* required,
                                 size_t nRequired, void* env, fmi3Log log, void* intermediate);
typedef int (*fmi3Init)(fmi3Instance, bool tolDefined, double tol, double start, bool stopDefined, double stop);
typedef int (*fmi3Call)(fmi3Instance);
typedef int (*fmi3GetF64)(fmi3Instance, const uint32_t*, size_t, double*, size_t);
typedef int (*fmi3SetF64)(fmi3Instance, const uint32_t*, size_t, const double*, size_t);
typedef int (*fmi3GetF32)(fmi3Instance, const uint32_t*, size_t, float*, size_t);
typedef int (*fmi3SetStr)(fmi3Instance, const uint32_t*, size_t, const char* const*, size_t);
typedef int (*fmi3Step)(fmi3Instance, double t, double h, bool noSetPrior, bool* eventNeeded, bool* terminate,
                        bool* early, double* last);
typedef int (*fmi3DirDer)(fmi3Instance, const uint32_t*, size_t, const uint32_t*, size_t, const double*, size_t,
                          double*, size_t);
typedef void (*fmi3Free)(fmi3Instance);

/* FMI 2.0 */
typedef struct {
    void (*logger)(void*, const char*, int, const char*, const char*, ...);
    void* (*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void*);
    void (*stepFinished)(void*, int);
    void* componentEnvironment;
} fmi2Callbacks;
typedef void* (*fmi2Inst)(const char*, int, const char*, const char*, const fmi2Callbacks*, int, int);
typedef int (*fmi2Setup)(void*, int, double, double, int, double);
typedef int (*fmi2Call)(void*);
typedef int (*fmi2RealIO)(void*, const unsigned*, size_t, double*);
typedef int (*fmi2SetStr)(void*, const unsigned*, size_t, const char* const*);
typedef int (*fmi2Step)(void*, double, double, int);
typedef void (*fmi2Free)(void*);

typedef struct {
    char key[64], token[128], dir[4096];
    int version;
    void* so;
    fmi3Inst inst3; fmi3Init init3; fmi3Call exit3, term3, event3; fmi3GetF64 get3; fmi3SetF64 set3;
    fmi3GetF32 get32; fmi3SetStr sets3; fmi3Step step3; fmi3DirDer dirder3; fmi3Free free3;
    fmi2Inst inst2; fmi2Setup setup2; fmi2Call enter2, exit2, term2; fmi2RealIO get2, set2; fmi2SetStr sets2;
    fmi2Step step2; fmi2Free free2;
} Fmu;

typedef struct {
    char name[64];
    Fmu* fmu;
    void* c;
    double start;
    long steps;
} Instance;

static Fmu fmus[16];
static Instance instances[32];
static int n_fmus, n_instances;

static void logger3(void* env, int status, const char* category, const char* message)
{
    fprintf(stderr, "[%s:%d:%s] %s\n", env ? ((Instance*)env)->name : "", status, category ? category : "",
            message ? message : "");
}

static void logger2(void* env, const char* name, int status, const char* cat, const char* msg, ...)
{
    va_list ap;
    (void)env;
    fprintf(stderr, "[%s:%d:%s] ", name ? name : "", status, cat ? cat : "");
    va_start(ap, msg);
    vfprintf(stderr, msg, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static fmi2Callbacks callbacks2 = { logger2, calloc, free, NULL, NULL };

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

#define SYM(field, type, name) do { f->field = (type)dlsym(f->so, name); \
    if (!f->field) { fprintf(stderr, "no %s in %s\n", name, lib); return 3; } } while (0)

static int load(int version, const char* key, const char* dir, const char* mid, const char* token)
{
    char lib[4300];
    if (n_fmus == 16) return 2;
    Fmu* f = &fmus[n_fmus++];
    memset(f, 0, sizeof *f);
    f->version = version;
    snprintf(f->key, sizeof f->key, "%s", key);
    snprintf(f->token, sizeof f->token, "%s", token);
    snprintf(f->dir, sizeof f->dir, "%s", dir);
    snprintf(lib, sizeof lib, "%s/binaries/%s/%s.so", dir, version == 3 ? "x86_64-linux" : "linux64", mid);
    f->so = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!f->so) { fprintf(stderr, "dlopen %s: %s\n", lib, dlerror()); return 3; }
    if (version == 3) {
        SYM(inst3, fmi3Inst, "fmi3InstantiateCoSimulation");
        SYM(init3, fmi3Init, "fmi3EnterInitializationMode");
        SYM(exit3, fmi3Call, "fmi3ExitInitializationMode");
        SYM(term3, fmi3Call, "fmi3Terminate");
        SYM(event3, fmi3Call, "fmi3EnterEventMode");
        SYM(get3, fmi3GetF64, "fmi3GetFloat64");
        SYM(set3, fmi3SetF64, "fmi3SetFloat64");
        SYM(get32, fmi3GetF32, "fmi3GetFloat32");
        SYM(sets3, fmi3SetStr, "fmi3SetString");
        SYM(step3, fmi3Step, "fmi3DoStep");
        SYM(dirder3, fmi3DirDer, "fmi3GetDirectionalDerivative");
        SYM(free3, fmi3Free, "fmi3FreeInstance");
    } else {
        SYM(inst2, fmi2Inst, "fmi2Instantiate");
        SYM(setup2, fmi2Setup, "fmi2SetupExperiment");
        SYM(enter2, fmi2Call, "fmi2EnterInitializationMode");
        SYM(exit2, fmi2Call, "fmi2ExitInitializationMode");
        SYM(term2, fmi2Call, "fmi2Terminate");
        SYM(get2, fmi2RealIO, "fmi2GetReal");
        SYM(set2, fmi2RealIO, "fmi2SetReal");
        SYM(sets2, fmi2SetStr, "fmi2SetString");
        SYM(step2, fmi2Step, "fmi2DoStep");
        SYM(free2, fmi2Free, "fmi2FreeInstance");
    }
    return 0;
}

static void status(const Instance* in, const char* call, int st)
{
    printf("status %s %s %d\n", in->name, call, st);
}

int main(int argc, char** argv)
{
    setvbuf(stdout, NULL, _IONBF, 0);
    for (int i = 1; i < argc;) {
        const char* cmd = argv[i];
        int rc = 0;
#define NEED(k) if (i + (k) >= argc) { fprintf(stderr, "%s needs %d arguments\n", cmd, k); return 2; }
        if (strcmp(cmd, "load2") == 0 || strcmp(cmd, "load3") == 0) {
            NEED(4);
            rc = load(cmd[4] - '0', argv[i + 1], argv[i + 2], argv[i + 3], argv[i + 4]);
            i += 5;
        } else if (strcmp(cmd, "inst") == 0) {
            NEED(2);
            Fmu* f = find_fmu(argv[i + 1]);
            if (n_instances == 32) return 2;
            Instance* in = &instances[n_instances++];
            snprintf(in->name, sizeof in->name, "%s", argv[i + 2]);
            in->fmu = f;
            char resources[4200];
            if (f->version == 3) {
                snprintf(resources, sizeof resources, "%s/resources/", f->dir);
                in->c = f->inst3(in->name, f->token, resources, false, false, false, false, NULL, 0, in, logger3, NULL);
            } else {
                snprintf(resources, sizeof resources, "file://%s/resources", f->dir);
                in->c = f->inst2(in->name, 1, f->token, resources, &callbacks2, 0, 0);
            }
            printf("status %s instantiate %s\n", in->name, in->c ? "ok" : "NULL");
            i += 3;
        } else if (strcmp(cmd, "init") == 0) {
            NEED(2);
            Instance* in = find_instance(argv[i + 1]);
            in->start = atof(argv[i + 2]);
            in->steps = 0;
            if (in->fmu->version == 3) {
                status(in, "enterInitializationMode", in->fmu->init3(in->c, false, 0.0, in->start, false, 0.0));
            } else {
                status(in, "setupExperiment", in->fmu->setup2(in->c, 0, 0.0, in->start, 0, 0.0));
                status(in, "enterInitializationMode", in->fmu->enter2(in->c));
            }
            i += 3;
        } else if (strcmp(cmd, "exit") == 0) {
            NEED(1);
            Instance* in = find_instance(argv[i + 1]);
            status(in, "exitInitializationMode", in->fmu->version == 3 ? in->fmu->exit3(in->c) : in->fmu->exit2(in->c));
            i += 2;
        } else if (strcmp(cmd, "set") == 0) {
            NEED(3);
            Instance* in = find_instance(argv[i + 1]);
            unsigned vr = (unsigned)atol(argv[i + 2]);
            double v = atof(argv[i + 3]);
            uint32_t vr3 = vr;
            status(in, "setReal", in->fmu->version == 3 ? in->fmu->set3(in->c, &vr3, 1, &v, 1)
                                                        : in->fmu->set2(in->c, &vr, 1, &v));
            i += 4;
        } else if (strcmp(cmd, "sets") == 0) {
            NEED(3);
            Instance* in = find_instance(argv[i + 1]);
            unsigned vr = (unsigned)atol(argv[i + 2]);
            uint32_t vr3 = vr;
            const char* text = argv[i + 3];
            status(in, "setString", in->fmu->version == 3 ? in->fmu->sets3(in->c, &vr3, 1, &text, 1)
                                                          : in->fmu->sets2(in->c, &vr, 1, &text));
            i += 4;
        } else if (strcmp(cmd, "get") == 0) {
            NEED(2);
            Instance* in = find_instance(argv[i + 1]);
            unsigned vr = (unsigned)atol(argv[i + 2]);
            uint32_t vr3 = vr;
            double v = -1.0;
            int st = in->fmu->version == 3 ? in->fmu->get3(in->c, &vr3, 1, &v, 1) : in->fmu->get2(in->c, &vr, 1, &v);
            status(in, "getReal", st);
            if (st <= 1) printf("value %s %u %.17g\n", in->name, vr, v);
            i += 3;
        } else if (strcmp(cmd, "step") == 0) {
            NEED(2);
            Instance* in = find_instance(argv[i + 1]);
            long n = atol(argv[i + 2]);
            int st = 0;
            for (long k = 0; k < n && st <= 1; k++) {
                double t = in->start + in->steps * 1e-3;
                if (in->fmu->version == 3) {
                    bool event = true, terminate = true, early = true;
                    double last = -1.0;
                    st = in->fmu->step3(in->c, t, 1e-3, true, &event, &terminate, &early, &last);
                    if (st <= 1 && (event || terminate || early || last != t + 1e-3)) {
                        fprintf(stderr, "fmi3DoStep: unexpected outputs %d %d %d %.17g\n", event, terminate, early, last);
                        st = 99;
                    }
                } else {
                    st = in->fmu->step2(in->c, t, 1e-3, 1);
                }
                if (st <= 1) in->steps++;
            }
            status(in, "doStep", st);
            i += 3;
        } else if (strcmp(cmd, "get32") == 0) {
            NEED(2);
            Instance* in = find_instance(argv[i + 1]);
            uint32_t vr = (uint32_t)atol(argv[i + 2]);
            float v;
            status(in, "getFloat32", in->fmu->get32(in->c, &vr, 1, &v, 1));
            i += 3;
        } else if (strcmp(cmd, "event") == 0) {
            NEED(1);
            Instance* in = find_instance(argv[i + 1]);
            status(in, "enterEventMode", in->fmu->event3(in->c));
            i += 2;
        } else if (strcmp(cmd, "dirder") == 0) {
            NEED(3);
            Instance* in = find_instance(argv[i + 1]);
            uint32_t out = (uint32_t)atol(argv[i + 2]), inp = (uint32_t)atol(argv[i + 3]);
            double seed = 1.0, sens = 0.0;
            status(in, "getDirectionalDerivative", in->fmu->dirder3(in->c, &out, 1, &inp, 1, &seed, 1, &sens, 1));
            i += 4;
        } else if (strcmp(cmd, "free") == 0) {
            NEED(1);
            Instance* in = find_instance(argv[i + 1]);
            status(in, "terminate", in->fmu->version == 3 ? in->fmu->term3(in->c) : in->fmu->term2(in->c));
            if (in->fmu->version == 3) in->fmu->free3(in->c);
            else in->fmu->free2(in->c);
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
