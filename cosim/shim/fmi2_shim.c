/*
 * fmi2_shim.c - FMI 2.0 Co-Simulation forwarding layer around pythonfmu's binary.
 *
 * Built into every FMU of this project as binaries/linux64/<modelIdentifier>.so; the
 * pythonfmu binary it wraps ships beside it as <modelIdentifier>_pythonfmu.so.
 *
 * Why it exists:
 *  1. pythonfmu 0.7 cannot return fmi2Error from Python: an exception becomes fmi2Fatal
 *     (the instance is destroyed) and a do_step returning False becomes fmi2Discard.
 *     Our slaves log an error-level message and fail the call instead; this shim records
 *     the worst status logged during each call and returns at least fmi2Error when an
 *     error was logged, so that any FMI master sees fmi2Error with the message.
 *  2. pythonfmu's binary leaves the Python C-API symbols undefined. Inside a Python
 *     process they exist already; in any other host the shim loads libpython with
 *     RTLD_GLOBAL ($SERVO_FMU_LIBPYTHON, else the build's library SHIM_LIBPYTHON where
 *     it exists, else its soname, else any libpython3.x the loader finds) and starts the
 *     interpreter itself (ensure_python), with PYTHONHOME = the host's $PYTHONHOME, else
 *     the build's SHIM_PYTHONHOME where it is the home of the loaded library, else the
 *     prefix of the loaded libpython; PYTHONPATH = the host's, else the build's
 *     site-packages (SHIM_PYTHONPATH) that exist, for the same Python version. Where no
 *     usable runtime is found, fmi2Instantiate logs what is missing and which variable
 *     to set and returns NULL: the host is never aborted by the interpreter.
 *  3. Unloading in any order: pythonfmu lets the first FMU library that starts Python own
 *     it and finalise it when that library is unloaded, which crashes every other live
 *     instance. The interpreter the shim starts belongs to no FMU and is never finalised.
 *  4. pythonfmu's exit-time double free of its interpreter holder (see release_inner).
 *  5. Speed: for this project's models, fmi2SetReal of the inputs, fmi2GetReal of the
 *     outputs and parameters and fmi2DoStep run in C on the compiled model once
 *     initialisation has ended, without pythonfmu's lists of Python objects per value; any
 *     other call first hands the instance back to the Python slave (fast_path.h).
 *
 * Every other call is forwarded unchanged; the component handed to the host is a small
 * struct holding the inner component and the host's callbacks.
 */
#include "python_runtime.h" /* the Python runtime: found, loaded and started (item 2) */
#include "fast_path.h"     /* the C per-step path of our models (item 5) */

#define EXPORT __attribute__((visibility("default")))

typedef void* fmi2Component;
typedef void* fmi2ComponentEnvironment;
typedef void* fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char* fmi2String;
typedef char fmi2Byte;

typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void* (*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void*);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);

typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions host;
    fmi2CallbackFunctions mine;
    fmi2Status worst; /* worst status logged by the inner FMU during the current call */
    int host_logging;  /* whether the host asked for (debug) logging */
    FastPath fast;     /* the C per-step path (item 5) */
} Shim;

/* ------------------------------------------------------------ inner library */
static void* inner_lib = NULL;

/* pythonfmu 0.7's binary frees its interpreter holder twice at process exit: exit() runs
 * the library's static destructors (registered when it was loaded), then _dl_fini its
 * destructor function, which releases the same shared pointer again (a use after free
 * that glibc sometimes aborts on: "corrupted double-linked list", status 134). The shim
 * calls the library's own finaliser, finalizePythonInterpreter (which empties that
 * pointer), from an atexit handler registered after the library's destructors, so it
 * runs first and both later rounds find the pointer empty. When the host unloads the
 * shim, the same handler runs (glibc runs a library's atexit handlers at dlclose); the
 * interpreter is not the library's (see ensure_python), so emptying it finalises nothing. */
static void release_inner(void)
{
    if (inner_lib == NULL) return;
    void (*finalize)(void) = (void (*)(void))dlsym(inner_lib, "finalizePythonInterpreter");
    if (finalize) finalize();
    /* The library stays loaded (the first pythonfmu library of a process cannot be unloaded
     * anyway): a host that loads this FMU again gets it back with its holder empty. */
    inner_lib = NULL;
}

/* Serialises this FMU's first calls (a host may instantiate from several threads). Two
 * different FMUs instantiated at the same moment from two threads, in a host without
 * Python, could still both try to start the interpreter: not seen in any host tried. */
static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;

static void* load_inner(void);

static void* inner_symbol(const char* name)
{
    pthread_mutex_lock(&load_lock);
    void* lib = inner_lib != NULL ? inner_lib : load_inner();
    pthread_mutex_unlock(&load_lock);
    return lib ? dlsym(lib, name) : NULL;
}

static void* load_inner(void)
{
    {
        Dl_info info;
        if (!ensure_python()) return NULL;
        if (!dladdr((void*)&load_inner, &info) || info.dli_fname == NULL) return NULL;
        size_t n = strlen(info.dli_fname);
        char* path = malloc(n + 16);
        if (!path) return NULL;
        memcpy(path, info.dli_fname, n + 1);
        char* dot = strrchr(path, '.');
        if (dot == NULL || strchr(dot, '/') != NULL) dot = path + n;
        strcpy(dot, "_pythonfmu.so");
        inner_lib = dlopen(path, RTLD_NOW | RTLD_LOCAL | RTLD_DEEPBIND);
        if (inner_lib == NULL)
            snprintf(python_error, sizeof python_error, "cannot load the FMU's pythonfmu binary %s: %s", path, dlerror());
        free(path);
        if (inner_lib == NULL) return NULL;
        atexit(release_inner); /* registered after the inner library's own: runs before them */
    }
    return inner_lib;
}

#define INNER(type, name) static type p_##name = NULL; \
    if (p_##name == NULL) p_##name = (type)inner_symbol(#name);

/* ---------------------------------------------------------------- logging */
static void shim_logger(fmi2ComponentEnvironment env, fmi2String instanceName, fmi2Status status,
                        fmi2String category, fmi2String message, ...)
{
    Shim* s = (Shim*)env;
    char text[4096];
    char escaped[8192];
    va_list ap;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message ? message : "", ap);
    va_end(ap);
    /* The host's logger treats the message as a format string: escape '%'. */
    size_t j = 0;
    for (size_t i = 0; text[i] && j + 2 < sizeof escaped; i++) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    if (status > s->worst && status <= fmi2Fatal) s->worst = status;
    /* Warnings and errors always reach the host; other messages only if it asked for logging. */
    if (s->host.logger && (s->host_logging || status >= fmi2Warning))
        s->host.logger(s->host.componentEnvironment, instanceName, status, category, escaped);
}

static fmi2Status settle(Shim* s, fmi2Status r)
{
    if (s->worst >= fmi2Error && r < fmi2Error) return fmi2Error;
    return r;
}

/* --------------------------------------------------------------- functions */
EXPORT const char* fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char* fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                     fmi2String resourceLocation, const fmi2CallbackFunctions* functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    typedef fmi2Component (*fn)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions*,
                                fmi2Boolean, fmi2Boolean);
    if (functions == NULL) return NULL;
    INNER(fn, fmi2Instantiate);
    if (p_fmi2Instantiate == NULL) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "%s", python_error[0] ? python_error : "cannot load the FMU's pythonfmu binary");
        return NULL;
    }
    Shim* s = calloc(1, sizeof(Shim));
    if (!s) return NULL;
    s->host = *functions;
    s->mine = *functions;
    s->mine.logger = shim_logger;
    s->mine.componentEnvironment = s;
    s->worst = fmi2OK;
    s->host_logging = loggingOn;
    /* The inner FMU always logs, so that the shim sees every error it reports. */
    s->inner = p_fmi2Instantiate(instanceName, fmuType, guid, resourceLocation, &s->mine, visible, 1);
    fp_take_slave(&s->fast); /* also when the constructor failed: the hand-off is emptied */
    if (s->inner == NULL) {
        fp_drop(&s->fast);
        if (python_home_used[0] && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "the FMU's Python code did not load in the Python that the FMU started (home %s, "
                              "PYTHONPATH %s); if a module is missing (e.g. numpy), set PYTHONPATH to the "
                              "site-packages folder that holds it", python_home_used, python_path_used);
        free(s);
        return NULL;
    }
    return s;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    typedef void (*fn)(fmi2Component);
    Shim* s = (Shim*)c;
    if (!s) return;
    INNER(fn, fmi2FreeInstance);
    fp_drop(&s->fast);
    if (p_fmi2FreeInstance) p_fmi2FreeInstance(s->inner);
    free(s);
}


/* name##_python: the call on the Python path (the instance handed back first, fast_path.h) */
#define PYTHON_PATH(name, params, args) \
    static fmi2Status name##_python params { \
        typedef fmi2Status (*fn) params; \
        Shim* s = (Shim*)c; \
        if (!s) return fmi2Error; \
        INNER(fn, name); \
        if (p_##name == NULL) return fmi2Error; \
        fp_close(&s->fast); /* the Python slave takes the call: it gets the instance back */ \
        s->worst = fmi2OK; \
        c = s->inner; \
        return settle(s, p_##name args); \
    }
#define FORWARD_INNER(name, params, args) \
    PYTHON_PATH(name, params, args) \
    EXPORT fmi2Status name params { return name##_python args; }

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[])
{
    /* Recorded here only: switching the inner FMU's logging off would hide its errors. */
    Shim* s = (Shim*)c;
    if (!s) return fmi2Error;
    s->host_logging = on;
    (void)n;
    (void)cats;
    return fmi2OK;
}

FORWARD_INNER(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start, fmi2Boolean stopDef, fmi2Real stop), (c, tolDef, tol, start, stopDef, stop))
FORWARD_INNER(fmi2EnterInitializationMode, (fmi2Component c), (c))
FORWARD_INNER(fmi2ExitInitializationMode, (fmi2Component c), (c))
FORWARD_INNER(fmi2Terminate, (fmi2Component c), (c))
PYTHON_PATH(fmi2Reset, (fmi2Component c), (c))
PYTHON_PATH(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v))
FORWARD_INNER(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (c, vr, n, v))
FORWARD_INNER(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (c, vr, n, v))
FORWARD_INNER(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (c, vr, n, v))
PYTHON_PATH(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (c, vr, n, v))
FORWARD_INNER(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), (c, vr, n, v))
FORWARD_INNER(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), (c, vr, n, v))
FORWARD_INNER(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]), (c, vr, n, v))
FORWARD_INNER(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate* st), (c, st))
FORWARD_INNER(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate st), (c, st))
FORWARD_INNER(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate* st), (c, st))
FORWARD_INNER(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate st, size_t* size), (c, st, size))
FORWARD_INNER(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate st, fmi2Byte bytes[], size_t size), (c, st, bytes, size))
FORWARD_INNER(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate* st), (c, bytes, size, st))
FORWARD_INNER(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]), (c, u, nu, z, nz, dv, dz))
FORWARD_INNER(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], const fmi2Real v[]), (c, vr, n, order, v))
FORWARD_INNER(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], fmi2Real v[]), (c, vr, n, order, v))
PYTHON_PATH(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior), (c, t, h, noSetPrior))
FORWARD_INNER(fmi2CancelStep, (fmi2Component c), (c))
FORWARD_INNER(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status* v), (c, k, v))
FORWARD_INNER(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real* v), (c, k, v))
FORWARD_INNER(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer* v), (c, k, v))
FORWARD_INNER(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean* v), (c, k, v))
FORWARD_INNER(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String* v), (c, k, v))

/* ------------------------------------------------ the C per-step path (item 5) */
EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    Shim* s = (Shim*)c;
    fmi2Status r = fmi2Reset_python(c);
    if (s) fp_take_slave(&s->fast); /* pythonfmu made a new Python instance */
    return r;
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    Shim* s = (Shim*)c;
    if (s && (n == 0 || (vr && v)) && fp_get_real(&s->fast, vr, n, v)) return fmi2OK;
    return fmi2GetReal_python(c, vr, n, v);
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    Shim* s = (Shim*)c;
    if (s && (n == 0 || (vr && v)) && fp_set_real(&s->fast, vr, n, v)) return fmi2OK;
    return fmi2SetReal_python(c, vr, n, v);
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    Shim* s = (Shim*)c;
    if (s && fp_do_step(&s->fast, t, h)) return fmi2OK;
    return fmi2DoStep_python(c, t, h, noSetPrior);
}
