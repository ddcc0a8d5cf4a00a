/*
 * fast_path.h - the C per-step path of this project's FMUs, included by the FMI 2.0 shim
 * (fmi2_shim.c) and the FMI 3.0 bridge (fmi3_bridge.c: fmi3SetFloat64, fmi3GetFloat64 and
 * fmi3DoStep, after the bridge's own checks of value references, mode and stop time).
 *
 * A model whose FMU ships its compiled twin exports two C functions in that twin's
 * __pyx_capi__ (fmu_sources/servo/fmi_slave.py, FAST_PATH_FUNCTIONS):
 *
 *   int fast_outputs(PyObject* model, const double* in, double* state, double* out);
 *   int fast_advance(PyObject* model, const double* in, double* state, double* out, double h);
 *
 * fast_outputs computes the outputs from the state and the inputs (ServoSlave.update_outputs);
 * fast_advance moves the state from t to t + h with the inputs held (ServoSlave.advance).
 * Both return 0 on success; anything else (another code, or -1 with a Python exception set)
 * means "not done here", with the state and the outputs unchanged.
 *
 * The shim takes the Python slave from the hand-off that ServoSlave.__init__ fills
 * (HANDOFF_MODULE.slaves[thread ident], a weak reference) right after the inner
 * fmi2Instantiate or fmi2Reset. When initialisation has ended, slave._fast_path_open() gives
 * the two functions, the model object, the ports' value references, the time, the flags, the
 * values of the ports and of the parameters, and the state: from then on fmi2SetReal of
 * inputs, fmi2GetReal of outputs and parameters and fmi2DoStep run here, on C arrays, with
 * ServoSlave's semantics (the same checks, the same lazy refresh of the outputs, the same
 * floating-point operations). Any other call, and any call whose check fails or whose model
 * function does not succeed, first hands the instance back (slave._fast_path_close(...))
 * and then goes to the Python path, which reports every failure with its usual message and
 * status: the Python slave stays the reference, and nothing a master sees differs except
 * the time the calls take. COSIM_FAST_PATH=0 in the environment keeps every call in Python.
 *
 * Every Python C-API function is looked up with dlsym (no Python.h needed, as in
 * python_runtime.h); the calls hold the GIL (PyGILState_Ensure).
 */
#ifndef COSIM_FAST_PATH_H
#define COSIM_FAST_PATH_H

#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>

typedef void FpObj; /* a PyObject */

/* ------------------------------------------------------------ Python C API */
static struct {
    int loaded; /* 1: all found; -1: some missing (the fast path stays off) */
    int (*gil_ensure)(void);
    void (*gil_release)(int);
    FpObj* (*module_dict)(void);
    FpObj* (*dict_get_string)(FpObj*, const char*);
    FpObj* (*dict_get)(FpObj*, FpObj*);
    int (*dict_del)(FpObj*, FpObj*);
    FpObj* (*get_attr)(FpObj*, const char*);
    FpObj* (*long_from_ulong)(unsigned long);
    unsigned long (*long_as_ulong)(FpObj*);
    unsigned long (*thread_ident)(void);
    FpObj* (*call_object)(FpObj*, FpObj*);
    FpObj* (*call_method)(FpObj*, const char*, const char*, ...);
    void (*incref)(FpObj*);
    void (*decref)(FpObj*);
    long (*tuple_size)(FpObj*);
    FpObj* (*tuple_item)(FpObj*, long);
    FpObj* (*tuple_new)(long);
    int (*tuple_set)(FpObj*, long, FpObj*);
    double (*float_as_double)(FpObj*);
    FpObj* (*float_from_double)(double);
    FpObj* (*bool_from_long)(long);
    int (*is_true)(FpObj*);
    void* (*capsule_pointer)(FpObj*, const char*);
    const char* (*capsule_name)(FpObj*);
    const char* (*str_utf8)(FpObj*);
    FpObj* (*err_occurred)(void);
    void (*err_clear)(void);
    FpObj* none;
} fp_api;

static int fp_load_api(void)
{
    if (fp_api.loaded) return fp_api.loaded > 0;
#define FP_SYM(field, name) if ((*(void**)&fp_api.field = dlsym(RTLD_DEFAULT, name)) == NULL) ok = 0;
    int ok = 1;
    FP_SYM(gil_ensure, "PyGILState_Ensure")
    FP_SYM(gil_release, "PyGILState_Release")
    FP_SYM(module_dict, "PyImport_GetModuleDict")
    FP_SYM(dict_get_string, "PyDict_GetItemString")
    FP_SYM(dict_get, "PyDict_GetItem")
    FP_SYM(dict_del, "PyDict_DelItem")
    FP_SYM(get_attr, "PyObject_GetAttrString")
    FP_SYM(long_from_ulong, "PyLong_FromUnsignedLong")
    FP_SYM(long_as_ulong, "PyLong_AsUnsignedLong")
    FP_SYM(thread_ident, "PyThread_get_thread_ident")
    FP_SYM(call_object, "PyObject_CallObject")
    FP_SYM(call_method, "PyObject_CallMethod")
    FP_SYM(incref, "Py_IncRef")
    FP_SYM(decref, "Py_DecRef")
    FP_SYM(tuple_size, "PyTuple_Size")
    FP_SYM(tuple_item, "PyTuple_GetItem")
    FP_SYM(tuple_new, "PyTuple_New")
    FP_SYM(tuple_set, "PyTuple_SetItem")
    FP_SYM(float_as_double, "PyFloat_AsDouble")
    FP_SYM(float_from_double, "PyFloat_FromDouble")
    FP_SYM(bool_from_long, "PyBool_FromLong")
    FP_SYM(is_true, "PyObject_IsTrue")
    FP_SYM(capsule_pointer, "PyCapsule_GetPointer")
    FP_SYM(capsule_name, "PyCapsule_GetName")
    FP_SYM(str_utf8, "PyUnicode_AsUTF8")
    FP_SYM(err_occurred, "PyErr_Occurred")
    FP_SYM(err_clear, "PyErr_Clear")
    FP_SYM(none, "_Py_NoneStruct")
#undef FP_SYM
    fp_api.loaded = ok ? 1 : -1;
    return ok;
}

/* ------------------------------------------------------------ the instance's view */
#define FP_HANDOFF_MODULE "servo_cosim_fast_path"
/* a session of the C path shorter than this many calls counts as short; after this many
 * short ones in a row (a master that interleaves other calls with every step) the instance
 * stays on its Python path, where such a master runs as fast as it can */
#define FP_SHORT_SESSION 8
#define FP_SHORT_LIMIT 16

typedef int (*FpOutputs)(FpObj*, const double*, double*, double*);
typedef int (*FpAdvance)(FpObj*, const double*, double*, double*, double);

typedef struct {
    FpObj* slave;    /* strong reference, or NULL: no C path for this instance */
    FpObj* model;    /* strong reference while open */
    FpOutputs outputs;
    FpAdvance advance;
    int active;      /* the values below are the instance's (the Python slave's are stale) */
    int may_open;    /* the Python slave may have changed since the last attempt to open */
    int disabled;
    int short_sessions;
    long calls;      /* calls served in the current session */
    size_t n_in, n_out, n_par, n_state;
    unsigned* in_vrs;
    unsigned* out_vrs;
    unsigned* par_vrs;
    double* in;
    double* out;
    double* par;
    double* state;
    double time, tolerance;
    int dirty, feeds, sampled;
} FastPath;

static void fp_free_arrays(FastPath* f)
{
    free(f->in_vrs); free(f->out_vrs); free(f->par_vrs);
    free(f->in); free(f->out); free(f->par); free(f->state);
    f->in_vrs = f->out_vrs = f->par_vrs = NULL;
    f->in = f->out = f->par = f->state = NULL;
    f->n_in = f->n_out = f->n_par = f->n_state = 0;
}

/* Forget the slave (its instance was freed or replaced); the GIL is held. */
static void fp_drop_locked(FastPath* f)
{
    if (f->model) fp_api.decref(f->model);
    if (f->slave) fp_api.decref(f->slave);
    f->model = f->slave = NULL;
    f->active = f->may_open = 0;
    fp_free_arrays(f);
}

static void fp_drop(FastPath* f)
{
    if (!f->slave && !f->model) return;
    int g = fp_api.gil_ensure();
    fp_drop_locked(f);
    fp_api.gil_release(g);
}

/* Take the slave that the inner library's constructor call on this thread handed off. */
static void fp_take_slave(FastPath* f)
{
    if (!fp_load_api()) return;
    int g = fp_api.gil_ensure();
    fp_drop_locked(f);
    FpObj* module = fp_api.dict_get_string(fp_api.module_dict(), FP_HANDOFF_MODULE); /* borrowed */
    FpObj* slaves = module ? fp_api.get_attr(module, "slaves") : NULL;
    FpObj* key = slaves ? fp_api.long_from_ulong(fp_api.thread_ident()) : NULL;
    FpObj* ref = key ? fp_api.dict_get(slaves, key) : NULL; /* borrowed */
    if (ref) {
        FpObj* slave = fp_api.call_object(ref, NULL);
        if (slave && slave != fp_api.none) f->slave = slave;
        else if (slave) fp_api.decref(slave);
        fp_api.dict_del(slaves, key);
    }
    if (key) fp_api.decref(key);
    if (slaves) fp_api.decref(slaves);
    if (fp_api.err_occurred()) fp_api.err_clear();
    f->may_open = 0;
    f->disabled = 0;
    f->short_sessions = 0;
    fp_api.gil_release(g);
}

static int fp_tuple_doubles(FpObj* t, double** out, size_t* n)
{
    long m = fp_api.tuple_size(t);
    if (m < 0) return 0;
    *out = calloc(m > 0 ? (size_t)m : 1, sizeof(double));
    if (!*out) return 0;
    for (long i = 0; i < m; i++) {
        (*out)[i] = fp_api.float_as_double(fp_api.tuple_item(t, i));
        if ((*out)[i] == -1.0 && fp_api.err_occurred()) return 0;
    }
    *n = (size_t)m;
    return 1;
}

static int fp_tuple_vrs(FpObj* t, unsigned** out, size_t* n)
{
    long m = fp_api.tuple_size(t);
    if (m < 0) return 0;
    *out = calloc(m > 0 ? (size_t)m : 1, sizeof(unsigned));
    if (!*out) return 0;
    for (long i = 0; i < m; i++) {
        unsigned long v = fp_api.long_as_ulong(fp_api.tuple_item(t, i));
        if (v == (unsigned long)-1 && fp_api.err_occurred()) return 0;
        (*out)[i] = (unsigned)v;
    }
    *n = (size_t)m;
    return 1;
}

static void* fp_function(FpObj* capsule, FpObj* signature)
{
    const char* want = fp_api.str_utf8(signature);
    const char* name = fp_api.capsule_name(capsule);
    if (!want || !name || strcmp(want, name) != 0) return NULL; /* another C signature: not ours */
    return fp_api.capsule_pointer(capsule, name);
}

/* Open the C path if the slave offers it now; the GIL is held. 1: open. */
static int fp_open_locked(FastPath* f)
{
    f->may_open = 0;
    if (!f->slave || f->disabled) return 0;
    FpObj* view = fp_api.call_method(f->slave, "_fast_path_open", NULL);
    int ok = 0;
    if (view && view != fp_api.none && fp_api.tuple_size(view) == 10) {
        FpObj* fns = fp_api.tuple_item(view, 0);
        FpObj* sigs = fp_api.tuple_item(view, 1);
        FpObj* vrs = fp_api.tuple_item(view, 3);
        FpObj* values = fp_api.tuple_item(view, 8);
        size_t n_vr_in = 0, n_vr_out = 0, n_vr_par = 0;
        fp_free_arrays(f);
        f->outputs = (FpOutputs)fp_function(fp_api.tuple_item(fns, 0), fp_api.tuple_item(sigs, 0));
        f->advance = (FpAdvance)fp_function(fp_api.tuple_item(fns, 1), fp_api.tuple_item(sigs, 1));
        ok = f->outputs && f->advance
             && fp_tuple_vrs(fp_api.tuple_item(vrs, 0), &f->in_vrs, &n_vr_in)
             && fp_tuple_vrs(fp_api.tuple_item(vrs, 1), &f->out_vrs, &n_vr_out)
             && fp_tuple_vrs(fp_api.tuple_item(vrs, 2), &f->par_vrs, &n_vr_par)
             && fp_tuple_doubles(fp_api.tuple_item(values, 0), &f->in, &f->n_in)
             && fp_tuple_doubles(fp_api.tuple_item(values, 1), &f->out, &f->n_out)
             && fp_tuple_doubles(fp_api.tuple_item(values, 2), &f->par, &f->n_par)
             && fp_tuple_doubles(fp_api.tuple_item(view, 9), &f->state, &f->n_state)
             && n_vr_in == f->n_in && n_vr_out == f->n_out && n_vr_par == f->n_par;
        if (ok) {
            f->time = fp_api.float_as_double(fp_api.tuple_item(view, 4));
            f->tolerance = fp_api.float_as_double(fp_api.tuple_item(view, 5));
            f->dirty = fp_api.is_true(fp_api.tuple_item(view, 6)) == 1;
            f->feeds = fp_api.is_true(fp_api.tuple_item(view, 7)) == 1;
            ok = !fp_api.err_occurred();
        }
        if (ok) {
            f->model = fp_api.tuple_item(view, 2);
            fp_api.incref(f->model);
            f->sampled = 0;
            f->calls = 0;
        } else {
            fp_free_arrays(f);
            f->disabled = 1; /* a view this shim cannot use (another C signature): the Python path */
        }
    } else if (view && view != fp_api.none && fp_api.is_true(view) == 0) {
        f->disabled = 1; /* False: never for this instance */
    }
    if (view) fp_api.decref(view);
    if (fp_api.err_occurred()) fp_api.err_clear();
    f->active = ok;
    return ok;
}

/* Hand the instance back to the Python slave before any call its Python path takes. */
static void fp_close(FastPath* f)
{
    if (!f->slave) return;
    if (!f->active) {
        f->may_open = !f->disabled;
        return;
    }
    int g = fp_api.gil_ensure();
    {
        FpObj* t_in = fp_api.tuple_new((long)f->n_in);
        FpObj* t_out = fp_api.tuple_new((long)f->n_out);
        FpObj* t_state = fp_api.tuple_new((long)f->n_state);
        for (size_t i = 0; t_in && i < f->n_in; i++) fp_api.tuple_set(t_in, (long)i, fp_api.float_from_double(f->in[i]));
        for (size_t i = 0; t_out && i < f->n_out; i++) fp_api.tuple_set(t_out, (long)i, fp_api.float_from_double(f->out[i]));
        for (size_t i = 0; t_state && i < f->n_state; i++)
            fp_api.tuple_set(t_state, (long)i, fp_api.float_from_double(f->state[i]));
        FpObj* r = (t_in && t_out && t_state)
            ? fp_api.call_method(f->slave, "_fast_path_close", "dNNNNN", f->time, fp_api.bool_from_long(f->dirty),
                                 t_in, t_out, t_state, fp_api.bool_from_long(f->sampled))
            : NULL;
        if (r) fp_api.decref(r);
        else {
            /* cannot happen with ServoSlave; the instance must never run on stale values */
            f->disabled = 1;
        }
        if (fp_api.err_occurred()) fp_api.err_clear();
        if (f->model) fp_api.decref(f->model);
        f->model = NULL;
        f->active = 0;
        if (f->calls < FP_SHORT_SESSION) {
            if (++f->short_sessions >= FP_SHORT_LIMIT) f->disabled = 1;
        } else {
            f->short_sessions = 0;
        }
    }
    f->may_open = !f->disabled;
    fp_api.gil_release(g);
}

/* Before a call the C path may serve: open it if the slave may offer it; 1 if open. The
 * caller holds the GIL. */
static int fp_ready(FastPath* f)
{
    if (f->active) return 1;
    if (!f->may_open) return 0;
    return fp_open_locked(f);
}

static long fp_index(const unsigned* vrs, size_t n, unsigned vr)
{
    for (size_t i = 0; i < n; i++)
        if (vrs[i] == vr) return (long)i;
    return -1;
}

/* The outputs, recomputed first if an input changed (ServoSlave._current_outputs); 0 when the
 * model's function did not succeed (the Python path then replays the call). GIL held. */
static int fp_current_outputs(FastPath* f)
{
    if (!f->dirty) return 1;
    if (f->outputs(f->model, f->in, f->state, f->out) != 0) {
        if (fp_api.err_occurred()) fp_api.err_clear();
        return 0;
    }
    f->dirty = 0;
    f->sampled = 1;
    return 1;
}

/* fmi2SetReal of inputs (ServoSlave.set_real): 1 if served here. */
static int fp_set_real(FastPath* f, const unsigned vr[], size_t n, const double v[])
{
    if (!f->slave || (!f->active && !f->may_open)) return 0;
    int g = fp_api.gil_ensure();
    int done = 0;
    if (fp_ready(f)) {
        int whole = n == f->n_in;
        for (size_t i = 0; whole && i < n; i++) whole = vr[i] == f->in_vrs[i];
        if (whole) {
            memcpy(f->in, v, n * sizeof(double));
            if (f->feeds) f->dirty = 1;
            done = 1;
        } else {
            done = 1;
            for (size_t i = 0; done && i < n; i++) done = fp_index(f->in_vrs, f->n_in, vr[i]) >= 0;
            if (done && n > 0) { /* a part of the inputs: pythonfmu's per-variable setters mark the outputs */
                for (size_t i = 0; i < n; i++) f->in[fp_index(f->in_vrs, f->n_in, vr[i])] = v[i];
                f->dirty = 1;
            }
        }
        if (done) f->calls++;
    }
    fp_api.gil_release(g);
    return done;
}

/* fmi2GetReal of outputs and parameters (ServoSlave.get_real): 1 if served here. */
static int fp_get_real(FastPath* f, const unsigned vr[], size_t n, double v[])
{
    if (!f->slave || (!f->active && !f->may_open)) return 0;
    int g = fp_api.gil_ensure();
    int done = 0;
    if (fp_ready(f)) {
        int whole = n == f->n_out;
        for (size_t i = 0; whole && i < n; i++) whole = vr[i] == f->out_vrs[i];
        done = 1;
        for (size_t i = 0; !whole && done && i < n; i++)
            done = fp_index(f->out_vrs, f->n_out, vr[i]) >= 0 || fp_index(f->par_vrs, f->n_par, vr[i]) >= 0;
        int any_output = whole;
        for (size_t i = 0; !whole && done && i < n; i++) any_output |= fp_index(f->out_vrs, f->n_out, vr[i]) >= 0;
        if (done && any_output) done = fp_current_outputs(f);
        if (done && whole) {
            memcpy(v, f->out, n * sizeof(double));
        } else if (done) {
            for (size_t i = 0; i < n; i++) {
                long k = fp_index(f->out_vrs, f->n_out, vr[i]);
                v[i] = k >= 0 ? f->out[k] : f->par[fp_index(f->par_vrs, f->n_par, vr[i])];
            }
        }
        if (done) f->calls++;
    }
    fp_api.gil_release(g);
    return done;
}

/* fmi2DoStep (ServoSlave.do_step): 1 if the step was taken here; 0 when a check fails or the
 * model's function does not succeed, with nothing changed: the Python path then takes it. */
static int fp_do_step(FastPath* f, double t, double h)
{
    if (!f->slave || (!f->active && !f->may_open)) return 0;
    int g = fp_api.gil_ensure();
    int done = 0;
    if (fp_ready(f)) {
        double now = f->time;
        double tol = f->tolerance * (now > 1.0 ? now : (now < -1.0 ? -now : 1.0));
        done = 0.0 < h && h < INFINITY && -tol <= t - now && t - now <= tol;
        for (size_t i = 0; done && i < f->n_in; i++) done = isfinite(f->in[i]);
        if (done) done = fp_current_outputs(f);
        if (done) {
            if (f->advance(f->model, f->in, f->state, f->out, h) != 0) {
                if (fp_api.err_occurred()) fp_api.err_clear();
                done = 0;
            } else {
                f->time = t + h;
                f->dirty = 0;
                f->calls++;
            }
        }
    }
    fp_api.gil_release(g);
    return done;
}

#endif
