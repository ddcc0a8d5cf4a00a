/*
 * python_runtime.h - find, load and start the Python runtime in any FMI host; shared by the
 * FMI 2.0 shim (fmi2_shim.c) and the FMI 3.0 front (fmi3_shim.c), which include it.
 *
 * ensure_python() returns 1 when an interpreter is running in this process (the host's, or
 * one started here) with the GIL released, else 0 with the reason in python_error. How the
 * library, PYTHONHOME and PYTHONPATH are chosen: fmi2_shim.c's header comment, item 2. The
 * build defines SHIM_LIBPYTHON, SHIM_LIBPYTHON_SONAME, SHIM_PYTHONHOME, SHIM_PYTHONPATH,
 * SHIM_PY_MAJOR and SHIM_PY_MINOR (cosim/build.py, compile_shim) and, where Python.h exists,
 * SHIM_PYCONFIG. Every state here is static: each FMU binary has its own, and the first that
 * needs the interpreter starts it (the others find it initialised).
 */
#ifndef COSIM_PYTHON_RUNTIME_H
#define COSIM_PYTHON_RUNTIME_H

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

#endif /* COSIM_PYTHON_RUNTIME_H */
