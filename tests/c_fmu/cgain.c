/*
 * cgain.c - a minimal FMI 2.0 Co-Simulation FMU written in C (no Python inside), for the tests
 * of the master with FMUs that are not pythonfmu's: ``y = k * u`` (direct feedthrough) and
 * ``n`` = the number of steps done. From ``fail_at`` on, fmi2DoStep returns ``fail_status``
 * (2 discard, 3 error) after logging why. Value references: 0 k, 1 fail_at, 2 fail_status
 * (parameters), 3 u (input), 4 y, 5 n (outputs). Built by tests/test_fmi_calls_backends.py
 * with the FMI headers fmpy ships.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef struct {
    double v[6];
    double time;
    const fmi2CallbackFunctions *cb;
    char name[64];
} Gain;

#define K 0
#define FAIL_AT 1
#define FAIL_STATUS 2
#define U 3
#define Y 4
#define N 5
#define NV 6

static void update(Gain *g) { g->v[Y] = g->v[K] * g->v[U]; }

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }
FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    return fmi2OK;
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                                          const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean log) {
    if (type != fmi2CoSimulation || !guid || strcmp(guid, "{5f0c1f4e-3b7d-4c55-9a8e-0c9a7c1d2e11}") != 0)
        return NULL;
    Gain *g = calloc(1, sizeof(Gain));
    if (!g)
        return NULL;
    g->v[K] = 2.0;
    g->v[FAIL_AT] = -1.0;
    g->v[FAIL_STATUS] = 2.0;
    g->cb = cb;
    strncpy(g->name, name ? name : "", sizeof g->name - 1);
    update(g);
    return g;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c) { free(c); }
FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_on, fmi2Real tol, fmi2Real start,
                                           fmi2Boolean stop_on, fmi2Real stop) {
    ((Gain *)c)->time = start;
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    update((Gain *)c);
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
FMI2_Export fmi2Status fmi2Reset(fmi2Component c) { return fmi2OK; }

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Gain *g = c;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= NV)
            return fmi2Error;
        value[i] = g->v[vr[i]];
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Gain *g = c;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= NV || vr[i] >= Y)
            return fmi2Error;
        g->v[vr[i]] = value[i];
    }
    update(g);
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    Gain *g = c;
    if (g->v[FAIL_AT] >= 0 && t >= g->v[FAIL_AT] - 1e-12) {
        fmi2Status s = (fmi2Status)(int)g->v[FAIL_STATUS];
        if (g->cb && g->cb->logger)
            g->cb->logger(g->cb->componentEnvironment, g->name, s, "logStatusError", "cgain: failing on purpose at t=%g", t);
        return s;
    }
    g->time = t + h;
    g->v[N] += 1.0;
    return fmi2OK;
}

/* the rest of the interface: not supported by this FMU */
#define UNSUPPORTED return fmi2Error
FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                                    const fmi2ValueReference z[], size_t nz, const fmi2Real du[],
                                                    fmi2Real dz[]) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                   const fmi2Integer o[], const fmi2Real v[]) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                    const fmi2Integer o[], fmi2Real v[]) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) { UNSUPPORTED; }
FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) { UNSUPPORTED; }
