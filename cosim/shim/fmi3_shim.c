/*
 * fmi3_shim.c - the FMI 3.0 Co-Simulation binary of every FMI 3.0 FMU of this project.
 *
 * Built into the FMU as binaries/<arch>-linux/<modelIdentifier>.so, with the bridge to the
 * Python slave (fmi3_bridge.c) beside it as <modelIdentifier>_python.so. The bridge calls
 * the Python C API, whose symbols exist only once libpython is loaded; this front has none:
 * it exports the whole FMI 3.0 API, finds and starts the Python runtime on the first
 * instantiation (python_runtime.h, shared with the FMI 2.0 shim: the same library, home and
 * path rules, the same messages), then loads the bridge and forwards every call to it.
 *
 * What it guarantees in any host, with or without Python:
 *  - no call aborts the host: a runtime that cannot be found or started, or a bridge that
 *    does not load, makes fmi3InstantiateCoSimulation log one message (what is missing,
 *    which variable to set) and return NULL;
 *  - Model Exchange and Scheduled Execution are refused with a message and NULL;
 *  - the interpreter it starts belongs to no FMU and is never finalised, and the bridge is
 *    never unloaded (nothing it made can be left pointing into unmapped code), so FMI 2.0
 *    and FMI 3.0 FMUs can be freed and unloaded in any order.
 */
#include "python_runtime.h"
#include "fmi3_types.h"

#define EXPORT __attribute__((visibility("default")))

static void* bridge_lib = NULL;
static char bridge_error[2048];
static pthread_mutex_t bridge_lock = PTHREAD_MUTEX_INITIALIZER;

/* Loads <this library's name>_python.so once the runtime is up; NULL with bridge_error
 * (or python_error) set on failure. */
static void* load_bridge(void)
{
    Dl_info info;
    if (!ensure_python()) return NULL;
    if (!dladdr((void*)&load_bridge, &info) || info.dli_fname == NULL) {
        snprintf(bridge_error, sizeof bridge_error, "the FMU's binary cannot find its own file (dladdr)");
        return NULL;
    }
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s", info.dli_fname);
    char* dot = strrchr(path, '.');
    char* slash = strrchr(path, '/');
    if (dot == NULL || (slash != NULL && dot < slash)) dot = path + strlen(path);
    snprintf(dot, sizeof path - (size_t)(dot - path), "_python.so");
    void* lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL)
        snprintf(bridge_error, sizeof bridge_error, "cannot load the FMU's Python bridge %s: %s", path, dlerror());
    return lib;
}

static void* bridge_symbol(const char* name)
{
    char full[128];
    pthread_mutex_lock(&bridge_lock);
    if (bridge_lib == NULL) bridge_lib = load_bridge();
    void* lib = bridge_lib;
    pthread_mutex_unlock(&bridge_lock);
    if (lib == NULL) return NULL;
    snprintf(full, sizeof full, "%s%s", BRIDGE_PREFIX, name);
    return dlsym(lib, full);
}

static const char* load_failure(void)
{
    if (python_error[0]) return python_error;
    if (bridge_error[0]) return bridge_error;
    return "the FMU's Python bridge does not export the FMI 3.0 functions";
}

EXPORT const char* fmi3GetVersion(void) { return "3.0"; }

EXPORT fmi3Instance fmi3InstantiateCoSimulation FMI3_INSTANTIATE_CS_PARAMS
{
    typedef fmi3Instance (*fn) FMI3_INSTANTIATE_CS_PARAMS;
    fn instantiate = (fn)bridge_symbol("fmi3InstantiateCoSimulation");
    if (instantiate == NULL) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", load_failure());
        return NULL;
    }
    fmi3Instance instance = instantiate FMI3_INSTANTIATE_CS_ARGS;
    if (instance == NULL && python_home_used[0] && logMessage) {
        char text[PATH_MAX + 9000];
        snprintf(text, sizeof text, "the FMU's Python code did not load in the Python that the FMU started (home %s, "
                 "PYTHONPATH %s); if a module is missing (e.g. numpy), set PYTHONPATH to the site-packages folder "
                 "that holds it", python_home_used, python_path_used);
        logMessage(instanceEnvironment, fmi3Error, "logStatusError", text);
    }
    return instance;
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                 fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                 fmi3InstanceEnvironment instanceEnvironment,
                                                 fmi3LogMessageCallback logMessage)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateModelExchange: this FMU supports Co-Simulation only "
                   "(fmi3InstantiateCoSimulation)");
    return NULL;
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                                      fmi3String resourcePath, fmi3Boolean visible,
                                                      fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                                      fmi3LogMessageCallback logMessage,
                                                      fmi3ClockUpdateCallback clockUpdate,
                                                      fmi3LockPreemptionCallback lockPreemption,
                                                      fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: this FMU supports Co-Simulation only "
                   "(fmi3InstantiateCoSimulation)");
    return NULL;
}

EXPORT void fmi3FreeInstance(fmi3Instance instance)
{
    typedef void (*fn)(fmi3Instance);
    static fn p = NULL;
    if (instance == NULL) return;
    if (p == NULL) p = (fn)bridge_symbol("fmi3FreeInstance");
    if (p) p(instance);
}

/* An instance exists only if the bridge made it, so the bridge is loaded when any of these
 * is called with one; without an instance (NULL) there is nobody to log to. */
#define FORWARD(name, params, args) \
    EXPORT fmi3Status name params { \
        typedef fmi3Status (*fn) params; \
        static fn p = NULL; \
        if (instance == NULL) return fmi3Error; \
        if (p == NULL) p = (fn)bridge_symbol(#name); \
        return p ? p args : fmi3Error; \
    }
FMI3_FUNCTIONS(FORWARD)

#define FORWARD_GET_SET(T, CT) \
    FORWARD(fmi3Get##T, (FMI3_VR_PARAMS, CT values[], size_t nValues), \
            (instance, valueReferences, nValueReferences, values, nValues)) \
    FORWARD(fmi3Set##T, (FMI3_VR_PARAMS, const CT values[], size_t nValues), \
            (instance, valueReferences, nValueReferences, values, nValues))
FMI3_VALUE_TYPES(FORWARD_GET_SET)
