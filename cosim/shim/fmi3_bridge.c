/*
 * fmi3_bridge.c - FMI 3.0 Co-Simulation over a pythonfmu slave class (Fmi2Slave API), by
 * embedding Python: the FMI 3.0 half of every FMU of this project, from the same slave
 * classes as the FMI 2.0 FMUs.
 *
 * Built into the FMU as binaries/<arch>-linux/<modelIdentifier>_python.so and loaded by the
 * front (fmi3_shim.c) once the Python runtime runs; exports the FMI 3.0 functions under the
 * prefix BRIDGE_PREFIX. Compiled against Python.h with the limited API (3.8), so one binary
 * runs on any CPython 3.8+ that the front finds (the compiled model modules fall back to
 * their pure sources on another version, fmu_sources/servo/compiled.py).
 *
 * The slave is the pythonfmu Fmi2Slave subclass named in resources/fmi3.json, imported from
 * its script under a module name unique to the build (two FMUs of one model, FMI 2.0 and
 * 3.0, never share a module), and called as pythonfmu's own binary calls it:
 * cls(instance_name=, resources=, visible=), setup_experiment(start, stop, tolerance),
 * enter/exit_initialization_mode(), do_step(t, h) -> bool, terminate(), get_/set_real,
 * _integer, _boolean, _string(vrs[, values]), _get_fmu_state(), _set_fmu_state(state),
 * cls._fmu_state_to_bytes / _fmu_state_from_bytes, and its log queue (_get_log_queue(): a
 * list of messages with status, category and msg, emptied after every call).
 *
 * Contract, in any FMI 3.0 host:
 *  - every call returns the worst status the slave logged during it, at least fmi3Error
 *    when it raised: the exception reaches the log callback as one line (type, message,
 *    file:line of the innermost frame); nothing becomes fmi3Fatal unless the slave logged
 *    a fatal message itself;
 *  - every function the model does not support (Model Exchange, Scheduled Execution, event
 *    mode, clocks, intermediate update, directional derivatives, configuration mode, the
 *    types without variables: Float32, Int8 ... UInt64, Binary, arrays) returns fmi3Error
 *    with a message naming the function and why; the host goes on;
 *  - a value reference that is not a variable, or of another type, or a variable that
 *    cannot be set (an output, the independent time) is refused before Python is called;
 *  - fmi3EnterInitializationMode calls setup_experiment(startTime, stopTime, tolerance)
 *    (None where not defined) then enter_initialization_mode(); a doStep past a defined
 *    stopTime is refused (FMI 3.0: the FMU has to return fmi3Error); the independent
 *    variable time reads the start time, then t + h after each doStep;
 *  - the instantiationToken must be the build's (resources/fmi3.json), else NULL;
 *  - FMU states carry the slave's state and the bridge's (time, mode), also serialised.
 */
#define Py_LIMITED_API 0x03080000
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "fmi3_types.h"
#include "fast_path.h" /* the C per-step path of our models, shared with the FMI 2.0 shim */

#define EXPORT __attribute__((visibility("default")))
#define BRIDGE(name) cosim_bridge_##name

/* every exported function is declared from the one list, so a definition whose parameters
 * differ from the FMI 3.0 signature does not compile */
#define DECLARE(name, params, args) EXPORT fmi3Status BRIDGE(name) params;
FMI3_FUNCTIONS(DECLARE)
#define DECLARE_GET_SET(T, CT) \
    EXPORT fmi3Status BRIDGE(fmi3Get##T)(FMI3_VR_PARAMS, CT values[], size_t nValues); \
    EXPORT fmi3Status BRIDGE(fmi3Set##T)(FMI3_VR_PARAMS, const CT values[], size_t nValues);
FMI3_VALUE_TYPES(DECLARE_GET_SET)
EXPORT fmi3Instance BRIDGE(fmi3InstantiateCoSimulation) FMI3_INSTANTIATE_CS_PARAMS;
EXPORT void BRIDGE(fmi3FreeInstance)(fmi3Instance instance);

/* ----------------------------------------------------------------- Python helpers */
/* Python-side parts that are plain Python: reading fmi3.json, importing the script under its
 * unique name, the variable table, one line for an exception. */
static const char HELPER_SOURCE[] =
    "import importlib.util, json, os, sys\n"
    "def load(resources):\n"
    "    with open(os.path.join(resources, 'fmi3.json'), encoding='utf-8') as f:\n"
    "        cfg = json.load(f)\n"
    "    if resources not in sys.path:\n"
    "        sys.path.insert(0, resources)\n"
    "    name = cfg['module_name']\n"
    "    module = sys.modules.get(name)\n"
    "    if module is None:\n"
    "        spec = importlib.util.spec_from_file_location(name, os.path.join(resources, cfg['script']))\n"
    "        module = importlib.util.module_from_spec(spec)\n"
    "        sys.modules[name] = module\n"
    "        try:\n"
    "            spec.loader.exec_module(module)\n"
    "        except BaseException:\n"
    "            sys.modules.pop(name, None)\n"
    "            raise\n"
    "    cls = getattr(module, cfg['class'])\n"
    "    return (cls, str(cfg['instantiation_token']), int(cfg['time_value_reference']),\n"
    "            bool(cfg['can_get_and_set_fmu_state']), bool(cfg['can_serialize_fmu_state']))\n"
    "KINDS = {'Real': 'R', 'Integer': 'I', 'Boolean': 'B', 'String': 'S', 'Enumeration': 'E'}\n"
    "CAUSALITY = {'parameter': 'p', 'calculatedParameter': 'c', 'input': 'i', 'output': 'o', 'local': 'l'}\n"
    "def variables(slave, time_vr):\n"
    "    if time_vr in slave.vars:\n"
    "        raise ValueError(f'the value reference {time_vr} of time is also {slave.vars[time_vr].name}')\n"
    "    n = max([time_vr + 1] + [vr + 1 for vr in slave.vars])\n"
    "    kinds, causes, names = ['?'] * n, ['?'] * n, [''] * n\n"
    "    for vr, v in slave.vars.items():\n"
    "        kinds[vr] = next((KINDS[k.__name__] for k in type(v).__mro__ if k.__name__ in KINDS), '?')\n"
    "        causes[vr] = CAUSALITY.get(getattr(v.causality, 'name', str(v.causality)), 'l')\n"
    "        names[vr] = v.name\n"
    "    kinds[time_vr], causes[time_vr], names[time_vr] = 'T', 't', 'time'\n"
    "    return ''.join(kinds).encode(), ''.join(causes).encode(), names\n"
    "def describe(exc):\n"
    "    tb, where = exc.__traceback__, ''\n"
    "    while tb is not None:\n"
    "        where = f' ({os.path.basename(tb.tb_frame.f_code.co_filename)}:{tb.tb_lineno})'\n"
    "        tb = tb.tb_next\n"
    "    text = ' '.join(str(exc).split())\n"
    "    return f'{type(exc).__name__}: {text}{where}' if text else f'{type(exc).__name__}{where}'\n";

static PyObject* helpers = NULL; /* the helper module's namespace (a dict), made once */

static PyObject* helper(const char* name)
{
    if (helpers == NULL) {
        PyObject* code = Py_CompileString(HELPER_SOURCE, "<cosim fmi3 bridge>", Py_file_input);
        if (code == NULL) return NULL;
        PyObject* ns = PyDict_New();
        if (ns == NULL || PyDict_SetItemString(ns, "__builtins__", PyEval_GetBuiltins()) != 0) {
            Py_XDECREF(ns);
            Py_DECREF(code);
            return NULL;
        }
        PyObject* r = PyEval_EvalCode(code, ns, ns);
        Py_DECREF(code);
        if (r == NULL) {
            Py_DECREF(ns);
            return NULL;
        }
        Py_DECREF(r);
        helpers = ns;
    }
    PyObject* f = PyDict_GetItemString(helpers, name); /* borrowed */
    if (f == NULL) PyErr_Format(PyExc_KeyError, "bridge helper %s", name);
    return f;
}

/* ----------------------------------------------------------------- the instance */
enum { M_INSTANTIATED, M_INITIALIZATION, M_STEP, M_TERMINATED };
static const char* MODE_NAMES[] = { "Instantiated", "Initialization Mode", "Step Mode", "Terminated" };

typedef struct {
    fmi3ValueReference* vrs;
    size_t n, capacity;
    PyObject* list; /* the Python list of those value references */
} VrCache;

typedef struct {
    PyObject* cls;
    PyObject* slave;
    PyObject* queue; /* the slave's log queue (a list) */
    PyObject* get_real;
    PyObject* set_real;
    PyObject* do_step;
    PyObject* strings; /* the bytes behind the last fmi3GetString values */
    VrCache get_cache, set_cache;
    char* name;
    char* resources;
    int visible;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    int logging_on;
    fmi3Status worst; /* worst status logged during the current call */
    int mode;
    double time, stop_time;
    int stop_defined;
    fmi3ValueReference time_vr;
    int can_state, can_serialize;
    size_t n_vars;
    char* kinds;  /* per value reference: R Real, I Integer, B Boolean, S String, E Enumeration, T time, ? none */
    char* causes; /* p parameter, c calculatedParameter, i input, o output, l local, t independent */
    char** names;
    FastPath fast; /* fmi3SetFloat64 of inputs, fmi3GetFloat64 of outputs and parameters, fmi3DoStep in C */
} Slave;

#define STATE_MAGIC 0x33464d43u /* "CMF3" */
typedef struct {
    unsigned magic;
    PyObject* state;
    PyObject* bytes; /* its serialisation, made by fmi3SerializedFMUStateSize */
    double time, stop_time;
    int mode, stop_defined;
} State;

static void emit(Slave* s, fmi3Status status, const char* category, const char* message)
{
    if (status > s->worst && status <= fmi3Fatal) s->worst = status;
    if (s->log && (s->logging_on || status >= fmi3Warning))
        s->log(s->env, status, category ? category : "logAll", message ? message : "");
}

static void emitf(Slave* s, fmi3Status status, const char* fmt, ...) __attribute__((format(printf, 3, 4)));
static void emitf(Slave* s, fmi3Status status, const char* fmt, ...)
{
    char text[4096];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    static const char* categories[] = { "logAll", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                        "logStatusFatal" };
    emit(s, status, categories[status <= fmi3Fatal ? status : fmi3Error], text);
}

/* UTF-8 text of a str (or of any object's str()), as a new bytes object; NULL if none. */
static PyObject* utf8_of(PyObject* o)
{
    if (o == NULL || o == Py_None) return NULL;
    PyObject* str = PyUnicode_Check(o) ? (Py_INCREF(o), o) : PyObject_Str(o);
    if (str == NULL) return NULL;
    PyObject* b = PyUnicode_AsUTF8String(str);
    Py_DECREF(str);
    return b;
}

/* The pending Python exception as one line, logged with fmi3Error: "where: Type: message (file:line)". */
static void report_exception(Slave* s, const char* where)
{
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    if (value != NULL && tb != NULL) PyException_SetTraceback(value, tb);
    PyObject* describe = helper("describe");
    PyObject* text = describe && value ? PyObject_CallFunctionObjArgs(describe, value, NULL) : NULL;
    PyObject* b = utf8_of(text);
    PyErr_Clear();
    emitf(s, fmi3Error, "%s: %s", where, b ? PyBytes_AsString(b) : "a Python exception (not printable)");
    Py_XDECREF(b);
    Py_XDECREF(text);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
}

/* Passes the slave's queued messages to the host and empties the queue. */
static void drain(Slave* s)
{
    if (s->queue == NULL) return;
    Py_ssize_t n = PyList_Size(s->queue);
    if (n <= 0) {
        if (n < 0) PyErr_Clear();
        return;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject* item = PyList_GetItem(s->queue, i); /* borrowed */
        PyObject* st = item ? PyObject_GetAttrString(item, "status") : NULL;
        long status = st ? PyLong_AsLong(st) : (long)fmi3Error;
        PyObject* cat = item ? PyObject_GetAttrString(item, "category") : NULL;
        PyObject* msg = item ? PyObject_GetAttrString(item, "msg") : NULL;
        PyErr_Clear();
        PyObject* cat_b = utf8_of(cat);
        PyObject* msg_b = utf8_of(msg);
        PyErr_Clear();
        if (status < fmi3OK || status > fmi3Fatal) status = fmi3Error;
        emit(s, (fmi3Status)status, cat_b ? PyBytes_AsString(cat_b) : NULL,
             msg_b ? PyBytes_AsString(msg_b) : "(a log message that is not text)");
        Py_XDECREF(cat_b);
        Py_XDECREF(msg_b);
        Py_XDECREF(st);
        Py_XDECREF(cat);
        Py_XDECREF(msg);
    }
    if (PyList_SetSlice(s->queue, 0, n, NULL) != 0) PyErr_Clear();
}

/* The call's status: the worst of what it returned and what was logged during it. */
static fmi3Status finish(Slave* s, fmi3Status status)
{
    if (PyErr_Occurred()) report_exception(s, "bridge");
    drain(s);
    return status > s->worst ? status : s->worst;
}

/* ENTER_KEEP: the calls the C per-step path may serve; ENTER: every other call, which hands
 * the instance back to the Python slave first (fast_path.h) */
#define ENTER_KEEP(s) \
    if ((s) == NULL) return fmi3Error; \
    if (!Py_IsInitialized()) return fmi3Error; \
    PyGILState_STATE gil_ = PyGILState_Ensure(); \
    (s)->worst = fmi3OK;
#define ENTER(s) ENTER_KEEP(s) fp_close(&(s)->fast);
#define LEAVE(s, status) do { fmi3Status r_ = finish((s), (status)); PyGILState_Release(gil_); return r_; } while (0)

/* Calls slave.<method>(*args) and drops the result; fmi3Error (logged) if it raised. */
static fmi3Status call_method(Slave* s, const char* where, const char* method, PyObject* args)
{
    PyObject* f = PyObject_GetAttrString(s->slave, method);
    PyObject* r = f ? PyObject_CallObject(f, args) : NULL;
    Py_XDECREF(f);
    if (r == NULL) {
        report_exception(s, where);
        return fmi3Error;
    }
    Py_DECREF(r);
    return fmi3OK;
}

static const char* type_name(char kind)
{
    switch (kind) {
    case 'R': case 'T': return "Float64";
    case 'I': return "Int32";
    case 'B': return "Boolean";
    case 'S': return "String";
    case 'E': return "Enumeration";
    default: return NULL;
    }
}

/* Refuses (fmi3Error, logged) a request whose value references are not all variables of
 * one of the kinds given, or, for a setter, a variable that cannot be set. */
static int check_refs(Slave* s, const char* where, const fmi3ValueReference* vrs, size_t n, size_t n_values,
                      const char* kinds, int setting, const char* type)
{
    if (n > 0 && vrs == NULL) {
        emitf(s, fmi3Error, "%s: valueReferences is NULL for %zu value references", where, n);
        return 0;
    }
    if (n_values != n) {
        emitf(s, fmi3Error, "%s: nValues = %zu for %zu value references: this FMU has scalar variables only "
              "(no arrays), so nValues must equal nValueReferences", where, n_values, n);
        return 0;
    }
    for (size_t i = 0; i < n; i++) {
        fmi3ValueReference vr = vrs[i];
        char kind = vr < s->n_vars ? s->kinds[vr] : '?';
        if (kind == '?') {
            emitf(s, fmi3Error, "%s: value reference %u is not a variable of this FMU", where, (unsigned)vr);
            return 0;
        }
        char c = s->causes[vr];
        if (setting && c == 't') {
            emitf(s, fmi3Error, "%s: %s is the independent variable: it cannot be set (it is the startTime "
                  "of fmi3EnterInitializationMode, then advanced by fmi3DoStep)", where, s->names[vr]);
            return 0;
        }
        if (strchr(kinds, kind) == NULL) {
            emitf(s, fmi3Error, "%s: value reference %u (%s) is a %s variable, not %s", where, (unsigned)vr,
                  s->names[vr], type_name(kind) ? type_name(kind) : "other", type);
            return 0;
        }
        if (setting && (c == 'o' || c == 'c')) {
            emitf(s, fmi3Error, "%s: %s (value reference %u) is %s: it cannot be set", where, s->names[vr],
                  (unsigned)vr, c == 'o' ? "an output" : "a calculated parameter");
            return 0;
        }
    }
    return 1;
}

/* A Python list of value references: the cached one when the request is the same as the last. */
static PyObject* vr_list(VrCache* c, const fmi3ValueReference* vrs, size_t n)
{
    if (c->list != NULL && c->n == n && memcmp(c->vrs, vrs, n * sizeof *vrs) == 0) {
        Py_INCREF(c->list);
        return c->list;
    }
    PyObject* list = PyList_New((Py_ssize_t)n);
    if (list == NULL) return NULL;
    for (size_t i = 0; i < n; i++) {
        PyObject* v = PyLong_FromUnsignedLong(vrs[i]);
        if (v == NULL) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SetItem(list, (Py_ssize_t)i, v);
    }
    if (n <= 4096) {
        if (c->capacity < n) {
            fmi3ValueReference* grown = realloc(c->vrs, n * sizeof *vrs);
            if (grown == NULL) return list;
            c->vrs = grown;
            c->capacity = n;
        }
        memcpy(c->vrs, vrs, n * sizeof *vrs);
        c->n = n;
        Py_XDECREF(c->list);
        Py_INCREF(list);
        c->list = list;
    }
    return list;
}

static void clear_cache(VrCache* c)
{
    Py_XDECREF(c->list);
    c->list = NULL;
    c->n = 0;
}

/* ------------------------------------------------------------- instantiation */
static void free_slave_objects(Slave* s)
{
    fp_drop(&s->fast);
    Py_XDECREF(s->slave);
    Py_XDECREF(s->queue);
    Py_XDECREF(s->get_real);
    Py_XDECREF(s->set_real);
    Py_XDECREF(s->do_step);
    Py_XDECREF(s->strings);
    s->slave = s->queue = s->get_real = s->set_real = s->do_step = s->strings = NULL;
    clear_cache(&s->get_cache);
    clear_cache(&s->set_cache);
}

/* A new slave object in s (cls(instance_name=, resources=, visible=)), its log queue and
 * the bound methods of the per-step calls. 0 (logged) on failure. */
static int new_slave(Slave* s, const char* where)
{
    PyObject* kwargs = Py_BuildValue("{s:s,s:s,s:O}", "instance_name", s->name, "resources", s->resources,
                                     "visible", s->visible ? Py_True : Py_False);
    PyObject* args = PyTuple_New(0);
    PyObject* slave = kwargs && args ? PyObject_Call(s->cls, args, kwargs) : NULL;
    Py_XDECREF(kwargs);
    Py_XDECREF(args);
    if (slave == NULL) {
        report_exception(s, where);
        return 0;
    }
    free_slave_objects(s);
    s->slave = slave;
    fp_take_slave(&s->fast); /* the same object, from the hand-off its constructor filled */
    /* the slave runs as FMI 3.0: one whose class declares fmi_version (the project's ServoSlave)
     * names the FMI 3.0 functions in its messages (fmi3Reset, not fmi2Reset); nothing else is set
     * on a class of one's own */
    if (PyObject_HasAttrString(slave, "fmi_version")) {
        PyObject* three = PyLong_FromLong(3);
        if (three == NULL || PyObject_SetAttrString(slave, "fmi_version", three) != 0) PyErr_Clear();
        Py_XDECREF(three);
    }
    s->queue = PyObject_CallMethod(slave, "_get_log_queue", NULL);
    s->get_real = PyObject_GetAttrString(slave, "get_real");
    s->set_real = PyObject_GetAttrString(slave, "set_real");
    s->do_step = PyObject_GetAttrString(slave, "do_step");
    if (s->queue == NULL || !PyList_Check(s->queue) || !s->get_real || !s->set_real || !s->do_step) {
        if (PyErr_Occurred()) report_exception(s, where);
        else emitf(s, fmi3Error, "%s: the model class is not a pythonfmu slave (no log queue list, get_real, "
                   "set_real or do_step)", where);
        return 0;
    }
    return 1;
}

static int read_variables(Slave* s, const char* where)
{
    PyObject* f = helper("variables");
    PyObject* r = f ? PyObject_CallFunction(f, "OI", s->slave, (unsigned)s->time_vr) : NULL;
    if (r == NULL) {
        report_exception(s, where);
        return 0;
    }
    PyObject *kinds = PyTuple_GetItem(r, 0), *causes = PyTuple_GetItem(r, 1), *names = PyTuple_GetItem(r, 2);
    Py_ssize_t n = kinds ? PyBytes_Size(kinds) : -1;
    if (n <= 0 || !causes || PyBytes_Size(causes) != n || !names || PyList_Size(names) != n) {
        PyErr_Clear();
        Py_DECREF(r);
        emitf(s, fmi3Error, "%s: the variable table of the model could not be read", where);
        return 0;
    }
    s->n_vars = (size_t)n;
    s->kinds = malloc((size_t)n);
    s->causes = malloc((size_t)n);
    s->names = calloc((size_t)n, sizeof(char*));
    if (!s->kinds || !s->causes || !s->names) {
        Py_DECREF(r);
        emitf(s, fmi3Error, "%s: out of memory", where);
        return 0;
    }
    memcpy(s->kinds, PyBytes_AsString(kinds), (size_t)n);
    memcpy(s->causes, PyBytes_AsString(causes), (size_t)n);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject* b = utf8_of(PyList_GetItem(names, i));
        s->names[i] = strdup(b ? PyBytes_AsString(b) : "?");
        Py_XDECREF(b);
    }
    PyErr_Clear();
    Py_DECREF(r);
    return 1;
}

static void free_slave(Slave* s)
{
    if (s == NULL) return;
    if (s->names)
        for (size_t i = 0; i < s->n_vars; i++) free(s->names[i]);
    free(s->names);
    free(s->kinds);
    free(s->causes);
    free(s->get_cache.vrs);
    free(s->set_cache.vrs);
    free(s->name);
    free(s->resources);
    free(s);
}

/* "{abc}" and "ABC" are the same token */
static int same_token(const char* a, const char* b)
{
    while (*a == '{') a++;
    while (*b == '{') b++;
    size_t na = strcspn(a, "}"), nb = strcspn(b, "}");
    return na == nb && strncasecmp(a, b, na) == 0;
}

EXPORT fmi3Instance BRIDGE(fmi3InstantiateCoSimulation) FMI3_INSTANTIATE_CS_PARAMS
{
    const char* where = "fmi3InstantiateCoSimulation";
    (void)earlyReturnAllowed, (void)intermediateUpdate, (void)requiredIntermediateVariables;
    Slave* s = calloc(1, sizeof(Slave));
    if (s == NULL) return NULL;
    s->env = instanceEnvironment;
    s->log = logMessage;
    s->logging_on = loggingOn;
    s->visible = visible;
    s->name = strdup(instanceName ? instanceName : "");
    if (eventModeUsed) {
        emitf(s, fmi3Error, "%s: eventModeUsed = true, but this FMU has no event mode (hasEventMode=\"false\")",
              where);
        free_slave(s);
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        emitf(s, fmi3Error, "%s: %zu requiredIntermediateVariables, but this FMU provides no intermediate update "
              "(providesIntermediateUpdate=\"false\")", where, nRequiredIntermediateVariables);
        free_slave(s);
        return NULL;
    }
    if (resourcePath == NULL || !*resourcePath) {
        emitf(s, fmi3Error, "%s: resourcePath is %s: the FMU's model code is in its resources folder", where,
              resourcePath ? "empty" : "NULL");
        free_slave(s);
        return NULL;
    }
    /* an absolute path with a trailing separator (FMI 3.0); a file URI is taken too */
    const char* path = strncmp(resourcePath, "file://", 7) == 0 ? resourcePath + 7 : resourcePath;
    s->resources = strdup(path);
    size_t len = s->resources ? strlen(s->resources) : 0;
    while (len > 1 && s->resources[len - 1] == '/') s->resources[--len] = '\0';
    if (!s->name || !s->resources) {
        free_slave(s);
        return NULL;
    }

    PyGILState_STATE gil = PyGILState_Ensure();
    int ok = 0;
    PyObject* load = helper("load");
    PyObject* r = load ? PyObject_CallFunction(load, "s", s->resources) : NULL;
    if (r == NULL) {
        char at[600];
        snprintf(at, sizeof at, "%s: cannot load the model from %s", where, s->resources);
        report_exception(s, at);
    } else {
        PyObject* token = utf8_of(PyTuple_GetItem(r, 1));
        s->cls = PyTuple_GetItem(r, 0);
        Py_XINCREF(s->cls);
        s->time_vr = (fmi3ValueReference)PyLong_AsUnsignedLong(PyTuple_GetItem(r, 2));
        s->can_state = PyObject_IsTrue(PyTuple_GetItem(r, 3)) == 1;
        s->can_serialize = PyObject_IsTrue(PyTuple_GetItem(r, 4)) == 1;
        if (PyErr_Occurred() || token == NULL || s->cls == NULL) {
            report_exception(s, where);
        } else if (instantiationToken == NULL || !same_token(instantiationToken, PyBytes_AsString(token))) {
            emitf(s, fmi3Error, "%s: instantiationToken %s is not this FMU's %s (the modelDescription.xml was "
                  "changed or comes from another build)", where, instantiationToken ? instantiationToken : "NULL",
                  PyBytes_AsString(token));
        } else if (new_slave(s, where) && read_variables(s, where)) {
            ok = 1;
        }
        Py_XDECREF(token);
        Py_DECREF(r);
    }
    s->mode = M_INSTANTIATED;
    finish(s, fmi3OK); /* the slave's messages of its start (a compiled module that does not load) */
    if (!ok) {
        free_slave_objects(s);
        Py_XDECREF(s->cls);
    }
    PyGILState_Release(gil);
    if (!ok) {
        free_slave(s);
        return NULL;
    }
    return s;
}

EXPORT void BRIDGE(fmi3FreeInstance)(fmi3Instance instance)
{
    Slave* s = (Slave*)instance;
    if (s == NULL) return;
    if (Py_IsInitialized()) {  /* after the host's Python was finalised, its objects are gone with it */
        PyGILState_STATE gil = PyGILState_Ensure();
        free_slave_objects(s);
        Py_XDECREF(s->cls);
        PyGILState_Release(gil);
    }
    free_slave(s);
}

EXPORT fmi3Status BRIDGE(fmi3SetDebugLogging)(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                                              const fmi3String categories[])
{
    Slave* s = (Slave*)instance;
    (void)nCategories, (void)categories;
    if (s == NULL) return fmi3Error;
    s->logging_on = loggingOn; /* the slave always logs; the bridge passes on what the host asked for */
    return fmi3OK;
}

/* ------------------------------------------------------------------- life cycle */
static int in_mode(Slave* s, const char* where, int wanted, const char* hint)
{
    if (s->mode == wanted) return 1;
    emitf(s, fmi3Error, "%s: called in %s; %s", where, MODE_NAMES[s->mode], hint);
    return 0;
}

EXPORT fmi3Status BRIDGE(fmi3EnterInitializationMode)(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                                      fmi3Float64 tolerance, fmi3Float64 startTime,
                                                      fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    const char* where = "fmi3EnterInitializationMode";
    Slave* s = (Slave*)instance;
    ENTER(s);
    fmi3Status st = fmi3Error;
    if (!in_mode(s, where, M_INSTANTIATED, "it follows the instantiation or fmi3Reset"))
        LEAVE(s, fmi3Error);
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        emitf(s, fmi3Error, "%s: startTime = %.12g, stopTime = %.12g%s: the start time must be finite and the stop "
              "time not before it", where, startTime, stopTime, stopTimeDefined ? "" : " (not defined)");
        LEAVE(s, fmi3Error);
    }
    PyObject* start = PyFloat_FromDouble(startTime);
    PyObject* stop = stopTimeDefined ? PyFloat_FromDouble(stopTime) : (Py_INCREF(Py_None), Py_None);
    PyObject* tol = toleranceDefined ? PyFloat_FromDouble(tolerance) : (Py_INCREF(Py_None), Py_None);
    PyObject* args = start && stop && tol ? PyTuple_Pack(3, start, stop, tol) : NULL;
    Py_XDECREF(start);
    Py_XDECREF(stop);
    Py_XDECREF(tol);
    if (args != NULL && call_method(s, where, "setup_experiment", args) == fmi3OK
        && call_method(s, where, "enter_initialization_mode", NULL) == fmi3OK) {
        s->time = startTime;
        s->stop_time = stopTime;
        s->stop_defined = stopTimeDefined;
        s->mode = M_INITIALIZATION;
        st = fmi3OK;
    }
    Py_XDECREF(args);
    LEAVE(s, st);
}

EXPORT fmi3Status BRIDGE(fmi3ExitInitializationMode)(fmi3Instance instance)
{
    const char* where = "fmi3ExitInitializationMode";
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (!in_mode(s, where, M_INITIALIZATION, "it follows fmi3EnterInitializationMode")) LEAVE(s, fmi3Error);
    fmi3Status st = call_method(s, where, "exit_initialization_mode", NULL);
    s->mode = M_STEP; /* also after an error: the slave refuses every step then, naming it */
    LEAVE(s, st);
}

EXPORT fmi3Status BRIDGE(fmi3Terminate)(fmi3Instance instance)
{
    Slave* s = (Slave*)instance;
    ENTER(s);
    fmi3Status st = call_method(s, "fmi3Terminate", "terminate", NULL);
    s->mode = M_TERMINATED;
    LEAVE(s, st);
}

EXPORT fmi3Status BRIDGE(fmi3Reset)(fmi3Instance instance)
{
    Slave* s = (Slave*)instance;
    ENTER(s);
    /* as pythonfmu's fmi2Reset: a new slave object, the state right after instantiation */
    if (!new_slave(s, "fmi3Reset")) LEAVE(s, fmi3Error);
    s->mode = M_INSTANTIATED;
    s->time = 0.0;
    s->stop_defined = 0;
    LEAVE(s, fmi3OK);
}

EXPORT fmi3Status BRIDGE(fmi3DoStep)(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                                     fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                     fmi3Boolean* eventHandlingNeeded, fmi3Boolean* terminateSimulation,
                                     fmi3Boolean* earlyReturn, fmi3Float64* lastSuccessfulTime)
{
    const char* where = "fmi3DoStep";
    Slave* s = (Slave*)instance;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (eventHandlingNeeded) *eventHandlingNeeded = false;
    if (terminateSimulation) *terminateSimulation = false;
    if (earlyReturn) *earlyReturn = false;
    if (lastSuccessfulTime) *lastSuccessfulTime = currentCommunicationPoint;
    ENTER_KEEP(s);
    if (!in_mode(s, where, M_STEP, "it follows fmi3ExitInitializationMode")) LEAVE(s, fmi3Error);
    double end = currentCommunicationPoint + communicationStepSize;
    if (s->stop_defined && end > s->stop_time + 1e-9 * fmax(1.0, fabs(s->stop_time))) {
        emitf(s, fmi3Error, "%s: a step from t = %.12g s by %.12g s ends after stopTime = %.12g s given to "
              "fmi3EnterInitializationMode", where, currentCommunicationPoint, communicationStepSize, s->stop_time);
        LEAVE(s, fmi3Error);
    }
    if (fp_do_step(&s->fast, currentCommunicationPoint, communicationStepSize)) {
        s->time = end;
        if (lastSuccessfulTime) *lastSuccessfulTime = end;
        LEAVE(s, fmi3OK);
    }
    fp_close(&s->fast);
    PyObject* t = PyFloat_FromDouble(currentCommunicationPoint);
    PyObject* h = PyFloat_FromDouble(communicationStepSize);
    PyObject* r = t && h ? PyObject_CallFunctionObjArgs(s->do_step, t, h, NULL) : NULL;
    Py_XDECREF(t);
    Py_XDECREF(h);
    if (r == NULL) {
        report_exception(s, where);
        LEAVE(s, fmi3Error);
    }
    int done = PyObject_IsTrue(r);
    Py_DECREF(r);
    drain(s);
    if (done != 1) {
        if (s->worst < fmi3Error)
            emitf(s, fmi3Error, "%s: the model's do_step returned False for the step from t = %.12g s by %.12g s",
                  where, currentCommunicationPoint, communicationStepSize);
        LEAVE(s, fmi3Error);
    }
    if (s->worst < fmi3Error) {
        s->time = end;
        if (lastSuccessfulTime) *lastSuccessfulTime = end;
    }
    LEAVE(s, fmi3OK);
}

/* ------------------------------------------------------------ getters and setters */
/* Float64: get_real/set_real, with the independent time answered here */
EXPORT fmi3Status BRIDGE(fmi3GetFloat64)(FMI3_VR_PARAMS, fmi3Float64 values[], size_t nValues)
{
    const char* where = "fmi3GetFloat64";
    Slave* s = (Slave*)instance;
    ENTER_KEEP(s);
    if (!check_refs(s, where, valueReferences, nValueReferences, nValues, "RT", 0, "Float64")) LEAVE(s, fmi3Error);
    if (nValueReferences == 0) LEAVE(s, fmi3OK);
    if (values == NULL) {
        emitf(s, fmi3Error, "%s: values is NULL", where);
        LEAVE(s, fmi3Error);
    }
    if (fp_get_real(&s->fast, valueReferences, nValueReferences, values)) LEAVE(s, fmi3OK);
    fp_close(&s->fast);
    /* the model's variables, in request order, without time */
    size_t n = 0;
    fmi3ValueReference stack[64];
    fmi3ValueReference* vrs = nValueReferences <= 64 ? stack : malloc(nValueReferences * sizeof *vrs);
    if (vrs == NULL) LEAVE(s, fmi3Error);
    for (size_t i = 0; i < nValueReferences; i++)
        if (valueReferences[i] != s->time_vr) vrs[n++] = valueReferences[i];
    fmi3Status st = fmi3OK;
    if (n > 0) {
        PyObject* list = vr_list(&s->get_cache, vrs, n);
        PyObject* r = list ? PyObject_CallFunctionObjArgs(s->get_real, list, NULL) : NULL;
        Py_XDECREF(list);
        if (r == NULL) {
            report_exception(s, where);
            st = fmi3Error;
        } else if (PySequence_Size(r) != (Py_ssize_t)n) {
            PyErr_Clear();
            emitf(s, fmi3Error, "%s: the model's get_real returned %zd values for %zu value references", where,
                  PySequence_Size(r), n);
            st = fmi3Error;
        } else {
            int is_list = PyList_Check(r);
            for (size_t i = 0, k = 0; i < nValueReferences && st == fmi3OK; i++) {
                if (valueReferences[i] == s->time_vr) {
                    values[i] = s->time;
                    continue;
                }
                /* a list's item borrowed, another sequence's owned */
                PyObject* v = is_list ? PyList_GetItem(r, (Py_ssize_t)k) : PySequence_GetItem(r, (Py_ssize_t)k);
                k++;
                values[i] = v ? PyFloat_AsDouble(v) : -1.0;
                if (!is_list) Py_XDECREF(v);
                if (PyErr_Occurred()) {
                    report_exception(s, where);
                    st = fmi3Error;
                }
            }
        }
        Py_XDECREF(r);
    } else {
        for (size_t i = 0; i < nValueReferences; i++) values[i] = s->time;
    }
    if (vrs != stack) free(vrs);
    LEAVE(s, st);
}

/* A list of Python objects made from values[i] by make(i); NULL with an exception on failure. */
#define MAKE_LIST(list, n, expr) do { \
        list = PyList_New((Py_ssize_t)(n)); \
        for (size_t i_ = 0; list != NULL && i_ < (n); i_++) { \
            size_t i = i_; \
            PyObject* item_ = (expr); \
            if (item_ == NULL) { Py_DECREF(list); list = NULL; break; } \
            PyList_SetItem(list, (Py_ssize_t)i_, item_); \
        } \
    } while (0)

static fmi3Status set_values(Slave* s, const char* where, const char* method, const fmi3ValueReference* vrs,
                             size_t n, PyObject* values, VrCache* cache)
{
    if (values == NULL) {
        report_exception(s, where);
        return fmi3Error;
    }
    PyObject* list = cache ? vr_list(cache, vrs, n) : NULL;
    if (cache == NULL) MAKE_LIST(list, n, PyLong_FromUnsignedLong(vrs[i]));
    PyObject* f = list ? PyObject_GetAttrString(s->slave, method) : NULL;
    PyObject* r = f ? PyObject_CallFunctionObjArgs(f, list, values, NULL) : NULL;
    Py_XDECREF(f);
    Py_XDECREF(list);
    Py_DECREF(values);
    if (r == NULL) {
        report_exception(s, where);
        return fmi3Error;
    }
    Py_DECREF(r);
    return fmi3OK;
}

EXPORT fmi3Status BRIDGE(fmi3SetFloat64)(FMI3_VR_PARAMS, const fmi3Float64 values[], size_t nValues)
{
    const char* where = "fmi3SetFloat64";
    Slave* s = (Slave*)instance;
    ENTER_KEEP(s);
    if (!check_refs(s, where, valueReferences, nValueReferences, nValues, "R", 1, "Float64")) LEAVE(s, fmi3Error);
    if (nValueReferences == 0) LEAVE(s, fmi3OK);
    if (values != NULL && fp_set_real(&s->fast, valueReferences, nValueReferences, values)) LEAVE(s, fmi3OK);
    fp_close(&s->fast);
    PyObject* list;
    MAKE_LIST(list, nValueReferences, PyFloat_FromDouble(values[i]));
    if (list == NULL) {
        report_exception(s, where);
        LEAVE(s, fmi3Error);
    }
    PyObject* vrs = vr_list(&s->set_cache, valueReferences, nValueReferences);
    PyObject* r = vrs ? PyObject_CallFunctionObjArgs(s->set_real, vrs, list, NULL) : NULL;
    Py_XDECREF(vrs);
    Py_DECREF(list);
    if (r == NULL) {
        report_exception(s, where);
        LEAVE(s, fmi3Error);
    }
    Py_DECREF(r);
    LEAVE(s, fmi3OK);
}

/* Calls slave.<method>(vrs) and returns its result if it is a sequence of n items (new
 * reference), else NULL (logged). */
static PyObject* get_values(Slave* s, const char* where, const char* method, const fmi3ValueReference* vrs, size_t n)
{
    PyObject* list;
    MAKE_LIST(list, n, PyLong_FromUnsignedLong(vrs[i]));
    PyObject* f = list ? PyObject_GetAttrString(s->slave, method) : NULL;
    PyObject* r = f ? PyObject_CallFunctionObjArgs(f, list, NULL) : NULL;
    Py_XDECREF(f);
    Py_XDECREF(list);
    if (r == NULL) {
        report_exception(s, where);
        return NULL;
    }
    if (PySequence_Size(r) != (Py_ssize_t)n) {
        PyErr_Clear();
        emitf(s, fmi3Error, "%s: the model's %s returned %zd values for %zu value references", where, method,
              PySequence_Size(r), n);
        Py_DECREF(r);
        return NULL;
    }
    return r;
}

EXPORT fmi3Status BRIDGE(fmi3GetInt32)(FMI3_VR_PARAMS, fmi3Int32 values[], size_t nValues)
{
    const char* where = "fmi3GetInt32";
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (!check_refs(s, where, valueReferences, nValueReferences, nValues, "IE", 0, "Int32")) LEAVE(s, fmi3Error);
    if (nValueReferences == 0) LEAVE(s, fmi3OK);
    PyObject* r = get_values(s, where, "get_integer", valueReferences, nValueReferences);
    if (r == NULL) LEAVE(s, fmi3Error);
    fmi3Status st = fmi3OK;
    for (size_t i = 0; i < nValueReferences && st == fmi3OK; i++) {
        PyObject* v = PySequence_GetItem(r, (Py_ssize_t)i);
        long x = v ? PyLong_AsLong(v) : -1;
        Py_XDECREF(v);
        if (PyErr_Occurred()) {
            report_exception(s, where);
            st = fmi3Error;
        } else if (x < INT32_MIN || x > INT32_MAX) {
            emitf(s, fmi3Error, "%s: %s = %ld does not fit an Int32", where, s->names[valueReferences[i]], x);
            st = fmi3Error;
        } else {
            values[i] = (fmi3Int32)x;
        }
    }
    Py_DECREF(r);
    LEAVE(s, st);
}

EXPORT fmi3Status BRIDGE(fmi3SetInt32)(FMI3_VR_PARAMS, const fmi3Int32 values[], size_t nValues)
{
    const char* where = "fmi3SetInt32";
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (!check_refs(s, where, valueReferences, nValueReferences, nValues, "IE", 1, "Int32")) LEAVE(s, fmi3Error);
    if (nValueReferences == 0) LEAVE(s, fmi3OK);
    PyObject* list;
    MAKE_LIST(list, nValueReferences, PyLong_FromLong(values[i]));
    LEAVE(s, set_values(s, where, "set_integer", valueReferences, nValueReferences, list, NULL));
}

EXPORT fmi3Status BRIDGE(fmi3GetBoolean)(FMI3_VR_PARAMS, fmi3Boolean values[], size_t nValues)
{
    const char* where = "fmi3GetBoolean";
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (!check_refs(s, where, valueReferences, nValueReferences, nValues, "B", 0, "Boolean")) LEAVE(s, fmi3Error);
    if (nValueReferences == 0) LEAVE(s, fmi3OK);
    PyObject* r = get_values(s, where, "get_boolean", valueReferences, nValueReferences);
    if (r == NULL) LEAVE(s, fmi3Error);
    fmi3Status st = fmi3OK;
    for (size_t i = 0; i < nValueReferences && st == fmi3OK; i++) {
        PyObject* v = PySequence_GetItem(r, (Py_ssize_t)i);
        int x = v ? PyObject_IsTrue(v) : -1;
        Py_XDECREF(v);
        if (x < 0) {
            report_exception(s, where);
            st = fmi3Error;
        } else {
            values[i] = x == 1;
        }
    }
    Py_DECREF(r);
    LEAVE(s, st);
}

EXPORT fmi3Status BRIDGE(fmi3SetBoolean)(FMI3_VR_PARAMS, const fmi3Boolean values[], size_t nValues)
{
    const char* where = "fmi3SetBoolean";
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (!check_refs(s, where, valueReferences, nValueReferences, nValues, "B", 1, "Boolean")) LEAVE(s, fmi3Error);
    if (nValueReferences == 0) LEAVE(s, fmi3OK);
    PyObject* list;
    MAKE_LIST(list, nValueReferences, PyBool_FromLong(values[i]));
    LEAVE(s, set_values(s, where, "set_boolean", valueReferences, nValueReferences, list, NULL));
}

EXPORT fmi3Status BRIDGE(fmi3GetString)(FMI3_VR_PARAMS, fmi3String values[], size_t nValues)
{
    const char* where = "fmi3GetString";
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (!check_refs(s, where, valueReferences, nValueReferences, nValues, "S", 0, "String")) LEAVE(s, fmi3Error);
    if (nValueReferences == 0) LEAVE(s, fmi3OK);
    PyObject* r = get_values(s, where, "get_string", valueReferences, nValueReferences);
    if (r == NULL) LEAVE(s, fmi3Error);
    /* the strings stay valid until the next fmi3GetString of this instance */
    PyObject* keep = PyList_New((Py_ssize_t)nValueReferences);
    fmi3Status st = keep ? fmi3OK : fmi3Error;
    for (size_t i = 0; i < nValueReferences && st == fmi3OK; i++) {
        PyObject* v = PySequence_GetItem(r, (Py_ssize_t)i);
        PyObject* b = v && PyUnicode_Check(v) ? PyUnicode_AsUTF8String(v) : NULL;
        Py_XDECREF(v);
        if (b == NULL) {
            if (!PyErr_Occurred())
                emitf(s, fmi3Error, "%s: the model's get_string gave %s no str", where, s->names[valueReferences[i]]);
            st = fmi3Error;
        } else {
            values[i] = PyBytes_AsString(b);
            PyList_SetItem(keep, (Py_ssize_t)i, b);
        }
    }
    Py_DECREF(r);
    if (st == fmi3OK) {
        Py_XDECREF(s->strings);
        s->strings = keep;
    } else {
        Py_XDECREF(keep);
    }
    LEAVE(s, st);
}

EXPORT fmi3Status BRIDGE(fmi3SetString)(FMI3_VR_PARAMS, const fmi3String values[], size_t nValues)
{
    const char* where = "fmi3SetString";
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (!check_refs(s, where, valueReferences, nValueReferences, nValues, "S", 1, "String")) LEAVE(s, fmi3Error);
    if (nValueReferences == 0) LEAVE(s, fmi3OK);
    for (size_t i = 0; i < nValueReferences; i++)
        if (values == NULL || values[i] == NULL) {
            emitf(s, fmi3Error, "%s: the value of %s is NULL", where, s->names[valueReferences[i]]);
            LEAVE(s, fmi3Error);
        }
    PyObject* list;
    MAKE_LIST(list, nValueReferences, PyUnicode_FromString(values[i]));
    LEAVE(s, set_values(s, where, "set_string", valueReferences, nValueReferences, list, NULL));
}

/* the types this FMU has no variables of: any value reference is refused, naming its type */
#define NO_VARIABLES_OF(T, CT) \
    EXPORT fmi3Status BRIDGE(fmi3Get##T)(FMI3_VR_PARAMS, CT values[], size_t nValues) \
    { \
        Slave* s = (Slave*)instance; \
        (void)values; \
        ENTER(s); \
        if (!check_refs(s, "fmi3Get" #T, valueReferences, nValueReferences, nValues, "", 0, #T)) LEAVE(s, fmi3Error); \
        LEAVE(s, fmi3OK); \
    } \
    EXPORT fmi3Status BRIDGE(fmi3Set##T)(FMI3_VR_PARAMS, const CT values[], size_t nValues) \
    { \
        Slave* s = (Slave*)instance; \
        (void)values; \
        ENTER(s); \
        if (!check_refs(s, "fmi3Set" #T, valueReferences, nValueReferences, nValues, "", 1, #T)) LEAVE(s, fmi3Error); \
        LEAVE(s, fmi3OK); \
    }
NO_VARIABLES_OF(Float32, fmi3Float32)
NO_VARIABLES_OF(Int8, fmi3Int8)
NO_VARIABLES_OF(UInt8, fmi3UInt8)
NO_VARIABLES_OF(Int16, fmi3Int16)
NO_VARIABLES_OF(UInt16, fmi3UInt16)
NO_VARIABLES_OF(UInt32, fmi3UInt32)
NO_VARIABLES_OF(Int64, fmi3Int64)
NO_VARIABLES_OF(UInt64, fmi3UInt64)

EXPORT fmi3Status BRIDGE(fmi3GetBinary)(FMI3_VR_PARAMS, size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    Slave* s = (Slave*)instance;
    (void)valueSizes, (void)values;
    ENTER(s);
    if (!check_refs(s, "fmi3GetBinary", valueReferences, nValueReferences, nValues, "", 0, "Binary"))
        LEAVE(s, fmi3Error);
    LEAVE(s, fmi3OK);
}

EXPORT fmi3Status BRIDGE(fmi3SetBinary)(FMI3_VR_PARAMS, const size_t valueSizes[], const fmi3Binary values[],
                                        size_t nValues)
{
    Slave* s = (Slave*)instance;
    (void)valueSizes, (void)values;
    ENTER(s);
    if (!check_refs(s, "fmi3SetBinary", valueReferences, nValueReferences, nValues, "", 1, "Binary"))
        LEAVE(s, fmi3Error);
    LEAVE(s, fmi3OK);
}

/* ------------------------------------------------------------------ FMU state */
static State* as_state(Slave* s, const char* where, fmi3FMUState p)
{
    State* st = (State*)p;
    if (st == NULL || st->magic != STATE_MAGIC) {
        emitf(s, fmi3Error, "%s: %s is not an FMU state of this FMU", where, st == NULL ? "NULL" : "the pointer");
        return NULL;
    }
    return st;
}

static int states_supported(Slave* s, const char* where, int serialize)
{
    if (!s->can_state || (serialize && !s->can_serialize)) {
        emitf(s, fmi3Error, "%s: this FMU does not support %s (%s=\"false\" in its modelDescription.xml)", where,
              serialize && s->can_state ? "serialising FMU states" : "FMU states",
              serialize && s->can_state ? "canSerializeFMUState" : "canGetAndSetFMUState");
        return 0;
    }
    return 1;
}

EXPORT fmi3Status BRIDGE(fmi3GetFMUState)(fmi3Instance instance, fmi3FMUState* FMUState)
{
    const char* where = "fmi3GetFMUState";
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (!states_supported(s, where, 0)) LEAVE(s, fmi3Error);
    if (FMUState == NULL) {
        emitf(s, fmi3Error, "%s: FMUState is NULL", where);
        LEAVE(s, fmi3Error);
    }
    State* st = NULL;
    if (*FMUState != NULL && (st = as_state(s, where, *FMUState)) == NULL) LEAVE(s, fmi3Error);
    PyObject* snapshot = PyObject_CallMethod(s->slave, "_get_fmu_state", NULL);
    if (snapshot == NULL) {
        report_exception(s, where);
        LEAVE(s, fmi3Error);
    }
    if (st == NULL) {
        st = calloc(1, sizeof(State));
        if (st == NULL) {
            Py_DECREF(snapshot);
            LEAVE(s, fmi3Error);
        }
        st->magic = STATE_MAGIC;
    }
    Py_XDECREF(st->state);
    Py_XDECREF(st->bytes);
    st->state = snapshot;
    st->bytes = NULL;
    st->time = s->time;
    st->stop_time = s->stop_time;
    st->mode = s->mode;
    st->stop_defined = s->stop_defined;
    *FMUState = st;
    LEAVE(s, fmi3OK);
}

EXPORT fmi3Status BRIDGE(fmi3SetFMUState)(fmi3Instance instance, fmi3FMUState FMUState)
{
    const char* where = "fmi3SetFMUState";
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (!states_supported(s, where, 0)) LEAVE(s, fmi3Error);
    State* st = as_state(s, where, FMUState);
    if (st == NULL) LEAVE(s, fmi3Error);
    PyObject* args = PyTuple_Pack(1, st->state);
    fmi3Status r = args ? call_method(s, where, "_set_fmu_state", args) : fmi3Error;
    Py_XDECREF(args);
    if (r == fmi3OK) {
        s->time = st->time;
        s->stop_time = st->stop_time;
        s->mode = st->mode;
        s->stop_defined = st->stop_defined;
    }
    LEAVE(s, r);
}

EXPORT fmi3Status BRIDGE(fmi3FreeFMUState)(fmi3Instance instance, fmi3FMUState* FMUState)
{
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (FMUState == NULL || *FMUState == NULL) LEAVE(s, fmi3OK);
    State* st = as_state(s, "fmi3FreeFMUState", *FMUState);
    if (st == NULL) LEAVE(s, fmi3Error);
    Py_XDECREF(st->state);
    Py_XDECREF(st->bytes);
    st->magic = 0;
    free(st);
    *FMUState = NULL;
    LEAVE(s, fmi3OK);
}

/* serialised: a header (magic, version, time, stop time, mode, stop defined) and the slave's bytes */
#define HEADER_SIZE (4 + 4 + 8 + 8 + 4 + 4)
static const unsigned char SERIAL_MAGIC[4] = { 'C', 'S', 'F', '3' };

static PyObject* state_bytes(Slave* s, const char* where, State* st)
{
    if (st->bytes == NULL) {
        PyObject* b = PyObject_CallMethod(s->cls, "_fmu_state_to_bytes", "(O)", st->state);
        if (b == NULL) {
            report_exception(s, where);
            return NULL;
        }
        if (!PyBytes_Check(b)) {
            emitf(s, fmi3Error, "%s: the model's _fmu_state_to_bytes returned no bytes", where);
            Py_DECREF(b);
            return NULL;
        }
        st->bytes = b;
    }
    return st->bytes;
}

EXPORT fmi3Status BRIDGE(fmi3SerializedFMUStateSize)(fmi3Instance instance, fmi3FMUState FMUState, size_t* size)
{
    const char* where = "fmi3SerializedFMUStateSize";
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (!states_supported(s, where, 1)) LEAVE(s, fmi3Error);
    State* st = as_state(s, where, FMUState);
    PyObject* b = st ? state_bytes(s, where, st) : NULL;
    if (b == NULL || size == NULL) LEAVE(s, fmi3Error);
    *size = HEADER_SIZE + (size_t)PyBytes_Size(b);
    LEAVE(s, fmi3OK);
}

EXPORT fmi3Status BRIDGE(fmi3SerializeFMUState)(fmi3Instance instance, fmi3FMUState FMUState,
                                                fmi3Byte serializedState[], size_t size)
{
    const char* where = "fmi3SerializeFMUState";
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (!states_supported(s, where, 1)) LEAVE(s, fmi3Error);
    State* st = as_state(s, where, FMUState);
    PyObject* b = st ? state_bytes(s, where, st) : NULL;
    if (b == NULL) LEAVE(s, fmi3Error);
    size_t need = HEADER_SIZE + (size_t)PyBytes_Size(b);
    if (serializedState == NULL || size != need) {
        emitf(s, fmi3Error, "%s: size = %zu, but the state takes %zu bytes (fmi3SerializedFMUStateSize)", where,
              size, need);
        LEAVE(s, fmi3Error);
    }
    unsigned version = 1;
    int mode = st->mode, stop_defined = st->stop_defined;
    unsigned char* p = serializedState;
    memcpy(p, SERIAL_MAGIC, 4), p += 4;
    memcpy(p, &version, 4), p += 4;
    memcpy(p, &st->time, 8), p += 8;
    memcpy(p, &st->stop_time, 8), p += 8;
    memcpy(p, &mode, 4), p += 4;
    memcpy(p, &stop_defined, 4), p += 4;
    memcpy(p, PyBytes_AsString(b), (size_t)PyBytes_Size(b));
    LEAVE(s, fmi3OK);
}

EXPORT fmi3Status BRIDGE(fmi3DeserializeFMUState)(fmi3Instance instance, const fmi3Byte serializedState[],
                                                  size_t size, fmi3FMUState* FMUState)
{
    const char* where = "fmi3DeserializeFMUState";
    Slave* s = (Slave*)instance;
    ENTER(s);
    if (!states_supported(s, where, 1)) LEAVE(s, fmi3Error);
    unsigned version = 0;
    int mode = 0, stop_defined = 0;
    double time = 0.0, stop_time = 0.0;
    const unsigned char* p = serializedState;
    if (p == NULL || FMUState == NULL || size < HEADER_SIZE || memcmp(p, SERIAL_MAGIC, 4) != 0) {
        emitf(s, fmi3Error, "%s: these %zu bytes are not an FMU state serialised by this FMU", where, size);
        LEAVE(s, fmi3Error);
    }
    memcpy(&version, p + 4, 4);
    memcpy(&time, p + 8, 8);
    memcpy(&stop_time, p + 16, 8);
    memcpy(&mode, p + 24, 4);
    memcpy(&stop_defined, p + 28, 4);
    if (version != 1 || mode < M_INSTANTIATED || mode > M_TERMINATED) {
        emitf(s, fmi3Error, "%s: a serialised FMU state of format %u (mode %d); this FMU reads format 1", where,
              version, mode);
        LEAVE(s, fmi3Error);
    }
    PyObject* b = PyBytes_FromStringAndSize((const char*)p + HEADER_SIZE, (Py_ssize_t)(size - HEADER_SIZE));
    PyObject* snapshot = b ? PyObject_CallMethod(s->cls, "_fmu_state_from_bytes", "(O)", b) : NULL;
    Py_XDECREF(b);
    if (snapshot == NULL) {
        report_exception(s, where);
        LEAVE(s, fmi3Error);
    }
    State* st = calloc(1, sizeof(State));
    if (st == NULL) {
        Py_DECREF(snapshot);
        LEAVE(s, fmi3Error);
    }
    st->magic = STATE_MAGIC;
    st->state = snapshot;
    st->time = time;
    st->stop_time = stop_time;
    st->mode = mode;
    st->stop_defined = stop_defined;
    *FMUState = st;
    LEAVE(s, fmi3OK);
}

/* -------------------------------------------------------------- not supported */
static fmi3Status unsupported(fmi3Instance instance, const char* name, const char* why)
{
    Slave* s = (Slave*)instance;
    if (s == NULL) return fmi3Error;
    s->worst = fmi3OK;
    emitf(s, fmi3Error, "%s: not supported by this FMU (%s)", name, why);
    return fmi3Error;
}

#define CS_ONLY "a Co-Simulation FMU without event mode, clocks or model partitions"
#define UNSUPPORTED(name, params, why) \
    EXPORT fmi3Status BRIDGE(name) params { return unsupported(instance, #name, why); }

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
UNSUPPORTED(fmi3EnterEventMode, (fmi3Instance instance), CS_ONLY)
UNSUPPORTED(fmi3GetClock, (FMI3_VR_PARAMS, fmi3Clock values[]), "it has no clocks")
UNSUPPORTED(fmi3SetClock, (FMI3_VR_PARAMS, const fmi3Clock values[]), "it has no clocks")
UNSUPPORTED(fmi3GetNumberOfVariableDependencies, (fmi3Instance instance, fmi3ValueReference valueReference, size_t* nDependencies),
            "providesPerElementDependencies=\"false\": the dependencies are in the ModelStructure of its modelDescription.xml")
UNSUPPORTED(fmi3GetVariableDependencies, (fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies),
            "providesPerElementDependencies=\"false\": the dependencies are in the ModelStructure of its modelDescription.xml")
UNSUPPORTED(fmi3GetDirectionalDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity),
            "providesDirectionalDerivatives=\"false\"")
UNSUPPORTED(fmi3GetAdjointDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity),
            "providesAdjointDerivatives=\"false\"")
UNSUPPORTED(fmi3EnterConfigurationMode, (fmi3Instance instance), "it has no structural parameters")
UNSUPPORTED(fmi3ExitConfigurationMode, (fmi3Instance instance), "it has no structural parameters")
UNSUPPORTED(fmi3GetIntervalDecimal, (FMI3_VR_PARAMS, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]), "it has no clocks")
UNSUPPORTED(fmi3GetIntervalFraction, (FMI3_VR_PARAMS, fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]), "it has no clocks")
UNSUPPORTED(fmi3GetShiftDecimal, (FMI3_VR_PARAMS, fmi3Float64 shifts[]), "it has no clocks")
UNSUPPORTED(fmi3GetShiftFraction, (FMI3_VR_PARAMS, fmi3UInt64 counters[], fmi3UInt64 resolutions[]), "it has no clocks")
UNSUPPORTED(fmi3SetIntervalDecimal, (FMI3_VR_PARAMS, const fmi3Float64 intervals[]), "it has no clocks")
UNSUPPORTED(fmi3SetIntervalFraction, (FMI3_VR_PARAMS, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]), "it has no clocks")
UNSUPPORTED(fmi3SetShiftDecimal, (FMI3_VR_PARAMS, const fmi3Float64 shifts[]), "it has no clocks")
UNSUPPORTED(fmi3SetShiftFraction, (FMI3_VR_PARAMS, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]), "it has no clocks")
UNSUPPORTED(fmi3EvaluateDiscreteStates, (fmi3Instance instance), CS_ONLY)
UNSUPPORTED(fmi3UpdateDiscreteStates, (fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate, fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged, fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined, fmi3Float64* nextEventTime), CS_ONLY)
UNSUPPORTED(fmi3EnterContinuousTimeMode, (fmi3Instance instance), "Model Exchange: this is a Co-Simulation FMU")
UNSUPPORTED(fmi3CompletedIntegratorStep, (fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation), "Model Exchange: this is a Co-Simulation FMU")
UNSUPPORTED(fmi3SetTime, (fmi3Instance instance, fmi3Float64 time), "Model Exchange: this is a Co-Simulation FMU")
UNSUPPORTED(fmi3SetContinuousStates, (fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates), "Model Exchange: this is a Co-Simulation FMU")
UNSUPPORTED(fmi3GetContinuousStateDerivatives, (fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates), "Model Exchange: this is a Co-Simulation FMU")
UNSUPPORTED(fmi3GetEventIndicators, (fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators), "Model Exchange: this is a Co-Simulation FMU")
UNSUPPORTED(fmi3GetContinuousStates, (fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates), "Model Exchange: this is a Co-Simulation FMU")
UNSUPPORTED(fmi3GetNominalsOfContinuousStates, (fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates), "Model Exchange: this is a Co-Simulation FMU")
UNSUPPORTED(fmi3GetNumberOfEventIndicators, (fmi3Instance instance, size_t* nEventIndicators), "Model Exchange: this is a Co-Simulation FMU")
UNSUPPORTED(fmi3GetNumberOfContinuousStates, (fmi3Instance instance, size_t* nContinuousStates), "Model Exchange: this is a Co-Simulation FMU")
UNSUPPORTED(fmi3EnterStepMode, (fmi3Instance instance), CS_ONLY)
UNSUPPORTED(fmi3GetOutputDerivatives, (FMI3_VR_PARAMS, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues), "maxOutputDerivativeOrder=\"0\"")
UNSUPPORTED(fmi3ActivateModelPartition, (fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime), "Scheduled Execution: this is a Co-Simulation FMU")
#pragma GCC diagnostic pop
