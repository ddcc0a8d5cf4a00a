/*
 * fmi_host.c - a minimal FMI 2.0 Co-Simulation host in C (no Python in this process).
 *
 * Loads <unzipped FMU>/binaries/linux64/<modelIdentifier>.so with dlopen and drives the
 * DCMotor interface open loop: u(t) = U_AMP sin(2 pi U_FREQ t), T_load(t) = L_AMP sin(2 pi t),
 * set at each communication point t_k = k h before fmi2DoStep(t_k, h).
 * Writes time,u,T_load,theta,omega,i_a,T_friction per communication point to a CSV.
 *
 * usage: fmi_host DIR MODEL_ID GUID OUT.csv N H VR_u VR_T_load VR_theta VR_omega VR_i_a VR_T_friction
 *                 [VR=VALUE ...]   (parameters set in Initialization Mode)
 * exit status: 0 ok, 2 usage, 3 load failure, 4 an FMI call failed.
 */
#include <dlfcn.h>
#include <math.h>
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

static void logger(void* env, const char* name, fmi2Status status, const char* cat, const char* msg, ...)
{
    va_list ap;
    (void)env;
    fprintf(stderr, "[%s:%d:%s] ", name, (int)status, cat ? cat : "");
    va_start(ap, msg);
    vfprintf(stderr, msg, ap);
    va_end(ap);
    fputc('\n', stderr);
}

#define CHECK(call) do { fmi2Status st_ = (call); if (st_ > fmi2Warning) { \
    fprintf(stderr, "%s failed with status %d\n", #call, (int)st_); return 4; } } while (0)

int main(int argc, char** argv)
{
    if (argc < 13) { fprintf(stderr, "usage: see fmi_host.c\n"); return 2; }
    const char* dir = argv[1];
    const char* mid = argv[2];
    const char* guid = argv[3];
    const char* out = argv[4];
    long n = atol(argv[5]);
    double h = atof(argv[6]);
    fmi2ValueReference vin[2], vout[4];
    for (int i = 0; i < 2; i++) vin[i] = (fmi2ValueReference)atol(argv[7 + i]);
    for (int i = 0; i < 4; i++) vout[i] = (fmi2ValueReference)atol(argv[9 + i]);

    char lib[4096], uri[4096];
    snprintf(lib, sizeof lib, "%s/binaries/linux64/%s.so", dir, mid);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    void* so = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!so) { fprintf(stderr, "dlopen %s: %s\n", lib, dlerror()); return 3; }
#define SYM(type, name) type name = (type)dlsym(so, #name); \
    if (!name) { fprintf(stderr, "no %s in %s\n", #name, lib); return 3; }
    typedef fmi2Component (*Instantiate)(const char*, fmi2Type, const char*, const char*,
                                         const fmi2CallbackFunctions*, fmi2Boolean, fmi2Boolean);
    typedef fmi2Status (*Setup)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
    typedef fmi2Status (*Call)(fmi2Component);
    typedef fmi2Status (*SetReal)(fmi2Component, const fmi2ValueReference*, size_t, const fmi2Real*);
    typedef fmi2Status (*GetReal)(fmi2Component, const fmi2ValueReference*, size_t, fmi2Real*);
    typedef fmi2Status (*DoStep)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
    typedef void (*Free)(fmi2Component);
    SYM(Instantiate, fmi2Instantiate)
    SYM(Setup, fmi2SetupExperiment)
    SYM(Call, fmi2EnterInitializationMode)
    SYM(Call, fmi2ExitInitializationMode)
    SYM(SetReal, fmi2SetReal)
    SYM(GetReal, fmi2GetReal)
    SYM(DoStep, fmi2DoStep)
    SYM(Call, fmi2Terminate)
    SYM(Free, fmi2FreeInstance)

    fmi2CallbackFunctions cb = { logger, calloc, free, NULL, NULL };
    fmi2Component c = fmi2Instantiate("plant", fmi2CoSimulation, guid, uri, &cb, 0, 0);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 4; }
    double t_end = n * h;
    CHECK(fmi2SetupExperiment(c, 0, 0.0, 0.0, 1, t_end));
    CHECK(fmi2EnterInitializationMode(c));
    for (int i = 13; i < argc; i++) {
        fmi2ValueReference vr;
        double v;
        if (sscanf(argv[i], "%u=%lf", &vr, &v) != 2) { fprintf(stderr, "bad parameter %s\n", argv[i]); return 2; }
        CHECK(fmi2SetReal(c, &vr, 1, &v));
    }
    const double U_AMP = 2.0, U_FREQ = 0.5, L_AMP = 1.0, PI = 3.14159265358979323846;
    double u[2] = { 0.0, 0.0 };
    CHECK(fmi2SetReal(c, vin, 2, u));
    CHECK(fmi2ExitInitializationMode(c));
    FILE* f = fopen(out, "w");
    if (!f) { perror(out); return 3; }
    fprintf(f, "time,u,T_load,theta,omega,i_a,T_friction\n");
    double y[4];
    for (long k = 0; k <= n; k++) {
        double t = k * h;
        u[0] = U_AMP * sin(2.0 * PI * U_FREQ * t);
        u[1] = L_AMP * sin(2.0 * PI * 1.0 * t);
        CHECK(fmi2SetReal(c, vin, 2, u));
        CHECK(fmi2GetReal(c, vout, 4, y));
        fprintf(f, "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", t, u[0], u[1], y[0], y[1], y[2], y[3]);
        if (k < n) CHECK(fmi2DoStep(c, t, h, 1));
    }
    fclose(f);
    CHECK(fmi2Terminate(c));
    fmi2FreeInstance(c);
    return 0;
}
