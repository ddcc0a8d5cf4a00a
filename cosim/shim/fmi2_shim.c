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
 *
 * Every other call is forwarded unchanged; the component handed to the host is a small
 * struct holding the inner component and the host's callbacks.
 */
#ifdef SHIM_PYCONFIG
#define PY_SSIZE_T_CLEAN
#include <Python.h> /* types only (PyConfig, PyStatus): every function is looked up with dlsym */
#endif
#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#ifndef SHIM_LIBPYTHON
#define SHIM_LIBPYTHON "libpython3.so"
#endif
#ifndef SHIM_LIBPYTHON_SONAME
#define SHIM_LIBPYTHON_SONAME "libpython3.so"
#endif
#ifndef SHIM_PYTHONHOME
#define SHIM_PYTHONHOME ""
#endif
#ifndef SHIM_PYTHONPATH
#define SHIM_PYTHONPATH ""
#endif
#ifndef SHIM_PY_MAJOR
#define SHIM_PY_MAJOR 3
#endif
#ifndef SHIM_PY_MINOR
#define SHIM_PY_MINOR 0
#endif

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
} Shim;

/* ------------------------------------------------------------ Python runtime */
/* The interpreter every pythonfmu FMU of this process runs in. In a Python host it exists
 * already. Otherwise the first shim that needs it loads libpython, finds a standard library
 * for it and initialises it without signal handlers, before any pythonfmu library does:
 * pythonfmu's own start-up (Py_Initialize on a worker thread) would make the first FMU
 * library the owner of the interpreter and finalise it when that library is unloaded,
 * under the feet of every other FMU instance still alive (a crash in the next
 * PyGILState_Ensure). An interpreter started here belongs to no FMU and is never finalised
 * (the process exit reclaims it), so FMUs can be freed and unloaded in any order.
 * Failures are reported as text (python_error), never by aborting the host. */
static char python_error[2048];
static int python_state = 0; /* 0 not tried, 1 ready, -1 failed (python_error says why) */
static char python_home_used[PATH_MAX]; /* set when this shim started the interpreter */
static char python_path_used[8192];

typedef int (*IntVoidFn)(void);
typedef const char* (*StrVoidFn)(void);

static int is_dir(const char* path)
{
    struct stat st;
    return path && *path && stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

static int is_file(const char* path)
{
    struct stat st;
    return path && *path && stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

/* Whether home holds the standard library of Python major.minor (lib or lib64). */
static int has_stdlib(const char* home, int major, int minor)
{
    char path[PATH_MAX];
    const char* libdirs[] = { "lib", "lib64" };
    if (!home || !*home) return 0;
    for (size_t i = 0; i < 2; i++) {
        snprintf(path, sizeof path, "%s/%s/python%d.%d/encodings/__init__.py", home, libdirs[i], major, minor);
        if (is_file(path)) return 1;
    }
    return 0;
}

/* The prefix above the real location of libpython that holds its standard library. */
static int home_of_library(const char* library, int major, int minor, char* out, size_t size)
{
    char real[PATH_MAX];
    if (!library || !realpath(library, real)) return 0;
    for (int up = 0; up < 4; up++) {
        char* slash = strrchr(real, '/');
        if (!slash || slash == real) return 0;
        *slash = '\0';
        if (has_stdlib(real, major, minor)) { snprintf(out, size, "%s", real); return 1; }
    }
    return 0;
}

/* The compiled-in PYTHONPATH entries that exist here, joined by ':' (empty if none). */
static void existing_entries(const char* list, char* out, size_t size)
{
    char buf[8192];
    snprintf(buf, sizeof buf, "%s", list);
    out[0] = '\0';
    for (char* save = NULL, *item = strtok_r(buf, ":", &save); item; item = strtok_r(NULL, ":", &save)) {
        if (!is_dir(item)) continue;
        size_t n = strlen(out);
        snprintf(out + n, size - n, "%s%s", n ? ":" : "", item);
    }
}

static int fail_python(const char* fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(python_error, sizeof python_error, fmt, ap);
    va_end(ap);
    python_state = -1;
    return 0;
}

/* dlopen libpython with RTLD_GLOBAL: $SERVO_FMU_LIBPYTHON if set (nothing else then), else
 * the build's library where it exists, else the build's soname, else any libpython 3.x
 * the dynamic loader finds. Returns the handle, and in tried what was attempted. */
static void* load_libpython(char* tried, size_t size)
{
    const char* env = getenv("SERVO_FMU_LIBPYTHON");
    void* h;
    tried[0] = '\0';
    if (env && *env) {
        h = dlopen(env, RTLD_NOW | RTLD_GLOBAL);
        if (!h) snprintf(tried, size, "SERVO_FMU_LIBPYTHON=%s: %s", env, dlerror());
        return h;
    }
    if (is_file(SHIM_LIBPYTHON) && (h = dlopen(SHIM_LIBPYTHON, RTLD_NOW | RTLD_GLOBAL))) return h;
    if ((h = dlopen(SHIM_LIBPYTHON_SONAME, RTLD_NOW | RTLD_GLOBAL))) return h;
    for (int minor = 20; minor >= 8; minor--) {
        char name[64];
        snprintf(name, sizeof name, "libpython3.%d.so.1.0", minor);
        if ((h = dlopen(name, RTLD_NOW | RTLD_GLOBAL))) return h;
    }
    snprintf(tried, size, "the build's %s (%s), %s and libpython3.8-3.20 from the loader's search path",
             SHIM_LIBPYTHON, is_file(SHIM_LIBPYTHON) ? "does not load" : "does not exist here",
             SHIM_LIBPYTHON_SONAME);
    return NULL;
}

#ifdef SHIM_PYCONFIG
/* Py_InitializeFromConfig reports a failed start-up as a status instead of exiting;
 * usable only when the loaded libpython has the PyConfig layout of the build's headers. */
static int init_with_config(const char* home, const char* pythonpath)
{
    typedef void (*InitConfigFn)(PyConfig*);
    typedef PyStatus (*SetStringFn)(PyConfig*, wchar_t**, const char*);
    typedef PyStatus (*FromConfigFn)(const PyConfig*);
    InitConfigFn init_config = (InitConfigFn)dlsym(RTLD_DEFAULT, "PyConfig_InitPythonConfig");
    SetStringFn set_string = (SetStringFn)dlsym(RTLD_DEFAULT, "PyConfig_SetBytesString");
    FromConfigFn from_config = (FromConfigFn)dlsym(RTLD_DEFAULT, "Py_InitializeFromConfig");
    InitConfigFn clear = (InitConfigFn)dlsym(RTLD_DEFAULT, "PyConfig_Clear");
    if (!init_config || !set_string || !from_config || !clear) return -1;
    PyConfig* config = calloc(1, sizeof(PyConfig));
    if (!config) return fail_python("out of memory");
    init_config(config);
    config->install_signal_handlers = 0; /* the host keeps its own SIGINT */
    config->parse_argv = 0;
    PyStatus st = { 0 };
    if (home && *home) st = set_string(config, &config->home, home);
    if (st._type == 0 && pythonpath && *pythonpath) st = set_string(config, &config->pythonpath_env, pythonpath);
    if (st._type == 0) st = from_config(config);
    clear(config);
    free(config);
    if (st._type != 0)
        return fail_python("the embedded Python did not start (%s: %s)", st.func ? st.func : "Py_InitializeFromConfig",
                           st.err_msg ? st.err_msg : "exit requested");
    return 1;
}
#endif

static int ensure_python(void)
{
    if (python_state != 0) return python_state > 0;
    IntVoidFn is_initialized = (IntVoidFn)dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (is_initialized && is_initialized()) return (python_state = 1);

    char tried[1024];
    if (!is_initialized) {
        void* lib = load_libpython(tried, sizeof tried);
        if (!lib)
            return fail_python("cannot load libpython: %s. Set SERVO_FMU_LIBPYTHON to the path of a "
                               "libpython3.x.so (CPython %d.%d built the FMU)", tried, SHIM_PY_MAJOR, SHIM_PY_MINOR);
        is_initialized = (IntVoidFn)dlsym(lib, "Py_IsInitialized");
        if (is_initialized && is_initialized()) return (python_state = 1);
    }
    StrVoidFn get_version = (StrVoidFn)dlsym(RTLD_DEFAULT, "Py_GetVersion");
    void (*init_ex)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "Py_InitializeEx");
    void* (*save_thread)(void) = (void* (*)(void))dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    int major = 0, minor = 0;
    if (!get_version || !init_ex || !save_thread || sscanf(get_version(), "%d.%d", &major, &minor) != 2)
        return fail_python("the loaded libpython lacks the Python C API (Py_GetVersion, Py_InitializeEx); "
                           "set SERVO_FMU_LIBPYTHON to the path of a CPython libpython3.x.so");
    Dl_info info;
    const char* library = dladdr((void*)get_version, &info) && info.dli_fname ? info.dli_fname : "libpython";

    /* PYTHONHOME: the host's if set; else the build's where it holds this version's standard
     * library; else the prefix of the loaded libpython. Checked here, because a wrong home
     * makes the interpreter abort the whole process ("No module named 'encodings'"). */
    char home[PATH_MAX] = "";
    const char* env_home = getenv("PYTHONHOME");
    if (env_home && *env_home) {
        char first[PATH_MAX];
        snprintf(first, sizeof first, "%s", env_home);
        char* colon = strchr(first, ':'); /* PYTHONHOME may be prefix:exec_prefix */
        if (colon) *colon = '\0';
        if (!has_stdlib(first, major, minor))
            return fail_python("PYTHONHOME=%s (set in the environment) has no lib/python%d.%d/encodings: it is not "
                               "the home of the loaded Python %d.%d (%s). Set PYTHONHOME to the prefix of that "
                               "installation, or unset it", env_home, major, minor, major, minor, library);
    } else {
        char real_lib[PATH_MAX], real_build[PATH_MAX];
        int build_lib = realpath(library, real_lib) && realpath(SHIM_LIBPYTHON, real_build)
                        && strcmp(real_lib, real_build) == 0;
        if (build_lib && has_stdlib(SHIM_PYTHONHOME, major, minor))
            snprintf(home, sizeof home, "%s", SHIM_PYTHONHOME);
        else if (!home_of_library(library, major, minor, home, sizeof home)) {
            if (has_stdlib(SHIM_PYTHONHOME, major, minor))
                snprintf(home, sizeof home, "%s", SHIM_PYTHONHOME);
            else
                return fail_python("no standard library for the loaded Python %d.%d (%s): no lib/python%d.%d/encodings "
                                   "above it nor in the build's home %s. Set PYTHONHOME to the prefix of that Python "
                                   "installation (or SERVO_FMU_LIBPYTHON to another libpython)",
                                   major, minor, library, major, minor, SHIM_PYTHONHOME);
        }
    }
    /* PYTHONPATH: the host's if set; else the build's site-packages where they exist and the
     * loaded Python is the build's version (they hold numpy, which the controllers import). */
    char pythonpath[8192] = "";
    const char* env_path = getenv("PYTHONPATH");
    if (!(env_path && *env_path) && major == SHIM_PY_MAJOR && minor == SHIM_PY_MINOR)
        existing_entries(SHIM_PYTHONPATH, pythonpath, sizeof pythonpath);

    int done = -1;
#ifdef SHIM_PYCONFIG
    if (major == PY_MAJOR_VERSION && minor == PY_MINOR_VERSION) done = init_with_config(home, pythonpath);
    if (done == 0) return 0;
#endif
    if (done < 0) {
        /* another CPython version: its own start-up, with the home checked above */
        if (home[0]) setenv("PYTHONHOME", home, 1);
        if (pythonpath[0]) setenv("PYTHONPATH", pythonpath, 1);
        init_ex(0);
    }
    if (!is_initialized || !is_initialized())
        return fail_python("the embedded Python %d.%d (%s) did not start", major, minor, library);
    snprintf(python_home_used, sizeof python_home_used, "%s", home[0] ? home : (env_home ? env_home : ""));
    snprintf(python_path_used, sizeof python_path_used, "%s",
             env_path && *env_path ? env_path : pythonpath[0] ? pythonpath : "(none)");
    save_thread(); /* release the GIL: pythonfmu takes it with PyGILState_Ensure in each call */
    return (python_state = 1);
}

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
    if (s->inner == NULL) {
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
    if (p_fmi2FreeInstance) p_fmi2FreeInstance(s->inner);
    free(s);
}


#define FORWARD_INNER(name, params, args) \
    EXPORT fmi2Status name params { \
        typedef fmi2Status (*fn) params; \
        Shim* s = (Shim*)c; \
        if (!s) return fmi2Error; \
        INNER(fn, name); \
        if (p_##name == NULL) return fmi2Error; \
        s->worst = fmi2OK; \
        c = s->inner; \
        return settle(s, p_##name args); \
    }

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
FORWARD_INNER(fmi2Reset, (fmi2Component c), (c))
FORWARD_INNER(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v))
FORWARD_INNER(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (c, vr, n, v))
FORWARD_INNER(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (c, vr, n, v))
FORWARD_INNER(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (c, vr, n, v))
FORWARD_INNER(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (c, vr, n, v))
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
FORWARD_INNER(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior), (c, t, h, noSetPrior))
FORWARD_INNER(fmi2CancelStep, (fmi2Component c), (c))
FORWARD_INNER(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status* v), (c, k, v))
FORWARD_INNER(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real* v), (c, k, v))
FORWARD_INNER(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer* v), (c, k, v))
FORWARD_INNER(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean* v), (c, k, v))
FORWARD_INNER(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String* v), (c, k, v))
