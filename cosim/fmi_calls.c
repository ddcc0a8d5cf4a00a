/*
 * fmi_calls.c - the master's per-step FMI 2.0 calls (fmi2SetReal of the inputs, fmi2GetReal
 * of the outputs, fmi2DoStep) made from C: a CPython extension module, ``_fmi_calls``.
 *
 * Why: through ctypes each of these calls costs about 0.9 us of argument marshalling (libffi)
 * before the FMU is reached, plus the copy between a Python list and a ctypes array; a step
 * of the paper system makes seven of them. Here one Python call converts the values and
 * calls the FMU's function pointer directly. The C calls, their arguments and their order
 * are exactly those of the ctypes path (cosim/fmu_loader.py), so the trajectories are the
 * same bytes; compiled on first use by cosim/fmi_calls.py, which falls back to ctypes when
 * it cannot be built or loaded.
 *
 * Contract of ``Calls(component, set_real, get_real, do_step, in_vrs, out_vrs[, version])``
 * (addresses as ints: the fmi2Component and the three functions; value references as
 * sequences of ints; ``version`` 2, the default, or 3: the same calls as fmi3SetFloat64,
 * fmi3GetFloat64 (nValues = the number of value references) and fmi3DoStep (its four
 * output arguments into locals; an FMU that asks for event handling, termination or an
 * early return makes the step's status fmi3Error, which these FMUs never do)):
 *   set(values) -> status      fmi2SetReal(component, in_vrs, n_in, values); ``values`` a
 *                              sequence of n_in numbers (TypeError / ValueError otherwise,
 *                              before any call)
 *   get() -> list | None       fmi2GetReal(component, out_vrs, n_out, buffer): a new list of
 *                              n_out floats, or None when the status is above fmi2Warning
 *                              (then ``status`` holds it)
 *   step(t, h) -> status       fmi2DoStep(component, t, h, fmi2True)
 *   status                     the status of the last call
 * ``Loop`` (below) runs whole blocks of co-simulation steps over such Calls objects.
 * The GIL stays held during the calls, as with a ctypes.PyDLL function: the master is
 * single-threaded, and a pythonfmu FMU takes the GIL itself in every call. As with PyDLL, a
 * Python exception that the FMU's code left set is raised after the call.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stddef.h>
#include <string.h>
#include <structmember.h>

typedef int (*set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*do_step_fn)(void *, double, double, int);
typedef int (*set_float64_fn)(void *, const unsigned int *, size_t, const double *, size_t);
typedef int (*get_float64_fn)(void *, const unsigned int *, size_t, double *, size_t);
typedef int (*do_step3_fn)(void *, double, double, _Bool, _Bool *, _Bool *, _Bool *, double *);

typedef struct {
    PyObject_HEAD
    void *component;
    set_real_fn set_real;
    get_real_fn get_real;
    do_step_fn do_step;
    Py_ssize_t n_in, n_out;
    unsigned int *in_vr, *out_vr;
    double *in_buf, *out_buf;
    int status;
    int version; /* 2: FMI 2.0 signatures, 3: FMI 3.0 */
} Calls;

/* The three calls, shared by the methods of Calls and by Loop: each stores and returns the status. */
static int call_set(Calls *self, const double *values) {
    if (self->version == 3)
        self->status = ((set_float64_fn)self->set_real)(self->component, self->in_vr, (size_t)self->n_in, values,
                                                        (size_t)self->n_in);
    else
        self->status = self->set_real(self->component, self->in_vr, (size_t)self->n_in, values);
    return self->status;
}

static int call_get(Calls *self, double *values) {
    if (self->version == 3)
        self->status = ((get_float64_fn)self->get_real)(self->component, self->out_vr, (size_t)self->n_out, values,
                                                        (size_t)self->n_out);
    else
        self->status = self->get_real(self->component, self->out_vr, (size_t)self->n_out, values);
    return self->status;
}

static int call_step(Calls *self, double t, double h) {
    if (self->version == 3) {
        _Bool event = 0, terminate = 0, early = 0;
        double last = t;
        self->status = ((do_step3_fn)self->do_step)(self->component, t, h, 1, &event, &terminate, &early, &last);
        if (self->status <= 1 && (event || terminate || early))
            self->status = 3; /* an event, a termination or an early return: not a step the master can take */
    } else {
        self->status = self->do_step(self->component, t, h, 1); /* noSetFMUStatePriorToCurrentPoint */
    }
    return self->status;
}

static void *address(PyObject *obj, const char *what) {
    void *p = PyLong_AsVoidPtr(obj);
    if (p == NULL && !PyErr_Occurred())
        PyErr_Format(PyExc_ValueError, "Calls: %s is a null pointer", what);
    return p;
}

/* a malloc'ed array of the value references in ``seq`` (n >= 0 items; NULL with an
   exception set on failure; a non-NULL pointer for n == 0) */
static unsigned int *value_refs(PyObject *seq, Py_ssize_t *n) {
    PyObject *fast = PySequence_Fast(seq, "Calls: value references must be a sequence");
    if (fast == NULL)
        return NULL;
    *n = PySequence_Fast_GET_SIZE(fast);
    unsigned int *out = PyMem_Malloc(sizeof(unsigned int) * (size_t)(*n > 0 ? *n : 1));
    if (out == NULL) {
        Py_DECREF(fast);
        PyErr_NoMemory();
        return NULL;
    }
    for (Py_ssize_t i = 0; i < *n; i++) {
        unsigned long v = PyLong_AsUnsignedLong(PySequence_Fast_GET_ITEM(fast, i));
        if ((v == (unsigned long)-1 && PyErr_Occurred()) || v > 0xFFFFFFFFUL) {
            if (!PyErr_Occurred())
                PyErr_SetString(PyExc_OverflowError, "Calls: a value reference exceeds 32 bits");
            PyMem_Free(out);
            Py_DECREF(fast);
            return NULL;
        }
        out[i] = (unsigned int)v;
    }
    Py_DECREF(fast);
    return out;
}

static void Calls_dealloc(Calls *self) {
    PyMem_Free(self->in_vr);
    PyMem_Free(self->out_vr);
    PyMem_Free(self->in_buf);
    PyMem_Free(self->out_buf);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int Calls_init(Calls *self, PyObject *args, PyObject *kwds) {
    PyObject *component, *set_real, *get_real, *do_step, *in_vrs, *out_vrs;
    int version = 2;
    if (self->in_vr != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Calls: already initialised");
        return -1;
    }
    if (kwds != NULL && PyDict_GET_SIZE(kwds) > 0) {
        PyErr_SetString(PyExc_TypeError, "Calls() takes no keyword arguments");
        return -1;
    }
    if (!PyArg_ParseTuple(args, "OOOOOO|i:Calls", &component, &set_real, &get_real, &do_step, &in_vrs, &out_vrs,
                          &version))
        return -1;
    if (version != 2 && version != 3) {
        PyErr_Format(PyExc_ValueError, "Calls: FMI version %d (2 or 3)", version);
        return -1;
    }
    self->version = version;
    self->component = address(component, "component");
    if (self->component == NULL)
        return -1;
    self->set_real = (set_real_fn)address(set_real, "fmi2SetReal");
    if (self->set_real == NULL)
        return -1;
    self->get_real = (get_real_fn)address(get_real, "fmi2GetReal");
    if (self->get_real == NULL)
        return -1;
    self->do_step = (do_step_fn)address(do_step, "fmi2DoStep");
    if (self->do_step == NULL)
        return -1;
    self->in_vr = value_refs(in_vrs, &self->n_in);
    if (self->in_vr == NULL)
        return -1;
    self->out_vr = value_refs(out_vrs, &self->n_out);
    if (self->out_vr == NULL)
        return -1;
    self->in_buf = PyMem_Malloc(sizeof(double) * (size_t)(self->n_in > 0 ? self->n_in : 1));
    self->out_buf = PyMem_Malloc(sizeof(double) * (size_t)(self->n_out > 0 ? self->n_out : 1));
    if (self->in_buf == NULL || self->out_buf == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    self->status = 0;
    return 0;
}

static PyObject *Calls_set(Calls *self, PyObject *values) {
    PyObject *fast = PySequence_Fast(values, "Calls.set: the values must be a sequence of numbers");
    if (fast == NULL)
        return NULL;
    if (PySequence_Fast_GET_SIZE(fast) != self->n_in) {
        PyErr_Format(PyExc_ValueError, "Calls.set: %zd values for %zd inputs", PySequence_Fast_GET_SIZE(fast),
                     self->n_in);
        Py_DECREF(fast);
        return NULL;
    }
    PyObject **items = PySequence_Fast_ITEMS(fast);
    for (Py_ssize_t i = 0; i < self->n_in; i++) {
        double v = PyFloat_AsDouble(items[i]);
        if (v == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return NULL;
        }
        self->in_buf[i] = v;
    }
    Py_DECREF(fast);
    call_set(self, self->in_buf);
    if (PyErr_Occurred()) /* left by code the FMU ran in this interpreter: raised, as ctypes.PyDLL does */
        return NULL;
    return PyLong_FromLong(self->status);
}

/* a new list of the n floats v (NULL with an exception) */
static PyObject *float_list(const double *v, Py_ssize_t n) {
    PyObject *list = PyList_New(n);
    if (list == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (f == NULL) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, i, f);
    }
    return list;
}

static PyObject *Calls_get(Calls *self, PyObject *Py_UNUSED(ignored)) {
    call_get(self, self->out_buf);
    if (PyErr_Occurred())
        return NULL;
    if (self->status > 1)
        Py_RETURN_NONE;
    return float_list(self->out_buf, self->n_out);
}

static PyObject *Calls_step(Calls *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "Calls.step(t, h) takes 2 arguments");
        return NULL;
    }
    double t = PyFloat_AsDouble(args[0]);
    if (t == -1.0 && PyErr_Occurred())
        return NULL;
    double h = PyFloat_AsDouble(args[1]);
    if (h == -1.0 && PyErr_Occurred())
        return NULL;
    call_step(self, t, h);
    if (PyErr_Occurred())
        return NULL;
    return PyLong_FromLong(self->status);
}

static PyObject *Calls_get_status(Calls *self, void *Py_UNUSED(closure)) {
    return PyLong_FromLong(self->status);
}

static PyMethodDef Calls_methods[] = {
    {"set", (PyCFunction)Calls_set, METH_O, "set(values) -> status: one fmi2SetReal of all inputs"},
    {"get", (PyCFunction)Calls_get, METH_NOARGS,
     "get() -> list | None: one fmi2GetReal of all outputs (None when the status is above warning)"},
    {"step", (PyCFunction)(void (*)(void))Calls_step, METH_FASTCALL, "step(t, h) -> status: fmi2DoStep"},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Calls_getset[] = {
    {"status", (getter)Calls_get_status, NULL, "status of the last call", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject CallsType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "_fmi_calls.Calls",
    .tp_basicsize = sizeof(Calls),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The per-step FMI 2.0 calls of one instance, made from C (see the module's source).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Calls_init,
    .tp_dealloc = (destructor)Calls_dealloc,
    .tp_methods = Calls_methods,
    .tp_getset = Calls_getset,
};

/* ------------------------------------------------------------------ the compiled loop
 *
 * ``Loop(calls, wiring, order, jacobi, width, n_sources, start, h)``: the steps of
 * cosim.loop.CoSimulation (its module docstring is the contract) for instances whose per-step
 * calls are all ``Calls``; cosim/compiled_loop.py builds it and drives it block by block.
 *   calls     a sequence of Calls, one per instance in system declaration order
 *   wiring    per instance (declaration order) a tuple (default_in, latest, limits, conn, src, ft,
 *             all_ft, records_as_fed, read_before_step, in_off, out_off): the input start values,
 *             the outputs known now, each output's bound on |value|, (input, producer, output)
 *             triples, (input, source column) pairs, the indices of the feedthrough outputs,
 *             three flags and the instance's first input and output column in a row
 *   order     the Gauss-Seidel step order (instance indices); Jacobi steps in declaration order
 *   width     values per row; n_sources: values per row of the source block
 *   start, h  t_k = start + k*h
 * ``run(k0, k1, do_step, src, src_k0, buf, buf_off) -> steps done``: steps k0..k1-1 (with
 * ``do_step`` false: the last row, inputs set and outputs read, no doStep), row k written into
 * the list ``buf`` at ``buf_off + (k - k0)*width`` (``buf`` None: no recording), the sources of
 * step k from row ``k - src_k0`` of ``src`` (a C-contiguous float64 buffer of n_sources values a
 * row). Before each step it runs Python's pending signal handlers and stops if ``interrupted``
 * is set. It stops at the first call whose status is above warning or whose outputs are not
 * finite or beyond their bound: ``failure`` is then (k, instance, call, status, values) with call
 * 1 set, 2 get, 3 step, 4 an output beyond its bound (values: the outputs read, else None), and
 * the steps before k are done; None otherwise. A Python exception (from a signal handler or
 * left by the FMU's code) is raised with ``done`` holding the steps completed before it.
 * ``latest(i)``, ``set_latest(i, values)``, ``time(i)``: instance i's outputs known now and its
 * communication time (as FmuInstance.time). The calls are those of the Python loop, in its
 * order, with the same values: the rows are the same bytes.
 */
enum { CALL_SET = 1, CALL_GET = 2, CALL_STEP = 3, CALL_LIMIT = 4 };

typedef struct {
    Calls *calls;
    Py_ssize_t n_in, n_out, n_conn, n_src, n_ft;
    int *conn; /* triples: input index, producer, output index */
    int *src;  /* pairs: input index, source column */
    int *ft;
    double *def_in, *u, *latest, *before, *limit;
    int all_ft, records_as_fed, read_before_step;
    Py_ssize_t in_off, out_off;
    double time;
} LoopInst;

typedef struct {
    PyObject_HEAD
    Py_ssize_t n;
    LoopInst *inst;
    int *order;
    int jacobi, interrupted;
    Py_ssize_t width, n_sources, done;
    double start, h;
    PyObject *failure;
    PyObject *buf;        /* during run: the recorder's list (borrowed), or NULL */
    Py_ssize_t row;       /* offset of the row being filled, -1 when not recording */
} Loop;

static void Loop_free_insts(Loop *self) {
    if (self->inst != NULL) {
        for (Py_ssize_t i = 0; i < self->n; i++) {
            LoopInst *I = &self->inst[i];
            Py_XDECREF(I->calls);
            PyMem_Free(I->conn);
            PyMem_Free(I->src);
            PyMem_Free(I->ft);
            PyMem_Free(I->def_in);
            PyMem_Free(I->u);
            PyMem_Free(I->latest);
            PyMem_Free(I->before);
            PyMem_Free(I->limit);
        }
        PyMem_Free(self->inst);
        self->inst = NULL;
    }
    PyMem_Free(self->order);
    self->order = NULL;
}

static void Loop_dealloc(Loop *self) {
    Loop_free_insts(self);
    Py_XDECREF(self->failure);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* n doubles from a sequence of exactly n numbers into a new array (NULL with an exception) */
static double *doubles(PyObject *seq, Py_ssize_t n, const char *what) {
    PyObject *fast = PySequence_Fast(seq, "Loop: a sequence of numbers expected");
    if (fast == NULL)
        return NULL;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "Loop: %s has %zd values, expected %zd", what, PySequence_Fast_GET_SIZE(fast),
                     n);
        Py_DECREF(fast);
        return NULL;
    }
    double *out = PyMem_Malloc(sizeof(double) * (size_t)(n > 0 ? n : 1));
    if (out == NULL) {
        Py_DECREF(fast);
        PyErr_NoMemory();
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            PyMem_Free(out);
            Py_DECREF(fast);
            return NULL;
        }
    }
    Py_DECREF(fast);
    return out;
}

/* a flat array of the ints of a sequence of ``arity``-tuples (or of ints, arity 1), each below
   its bound in ``limit`` (limit[j] for position j; -1: checked by the caller); NULL on error */
static int *ints(PyObject *seq, int arity, const Py_ssize_t *limit, Py_ssize_t *count) {
    PyObject *fast = PySequence_Fast(seq, "Loop: a sequence expected");
    if (fast == NULL)
        return NULL;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(fast);
    int *out = PyMem_Malloc(sizeof(int) * (size_t)(n * arity > 0 ? n * arity : 1));
    if (out == NULL) {
        Py_DECREF(fast);
        PyErr_NoMemory();
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PySequence_Fast_GET_ITEM(fast, i);
        for (int j = 0; j < arity; j++) {
            PyObject *v = item;
            if (arity > 1) {
                if (!PyTuple_Check(item) || PyTuple_GET_SIZE(item) != arity) {
                    PyErr_Format(PyExc_TypeError, "Loop: tuples of %d ints expected", arity);
                    goto fail;
                }
                v = PyTuple_GET_ITEM(item, j);
            }
            long x = PyLong_AsLong(v);
            if (x == -1 && PyErr_Occurred())
                goto fail;
            if (x < 0 || (limit[j] >= 0 && x >= limit[j])) {
                PyErr_Format(PyExc_ValueError, "Loop: index %ld out of range", x);
                goto fail;
            }
            out[i * arity + j] = (int)x;
        }
    }
    Py_DECREF(fast);
    *count = n;
    return out;
fail:
    PyMem_Free(out);
    Py_DECREF(fast);
    return NULL;
}

static int Loop_init(Loop *self, PyObject *args, PyObject *kwds) {
    PyObject *calls, *wiring, *order;
    int jacobi;
    Py_ssize_t width, n_sources;
    double start, h;
    if (self->inst != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Loop: already initialised");
        return -1;
    }
    if (kwds != NULL && PyDict_GET_SIZE(kwds) > 0) {
        PyErr_SetString(PyExc_TypeError, "Loop() takes no keyword arguments");
        return -1;
    }
    if (!PyArg_ParseTuple(args, "OOOpnndd:Loop", &calls, &wiring, &order, &jacobi, &width, &n_sources, &start, &h))
        return -1;
    PyObject *cf = PySequence_Fast(calls, "Loop: calls must be a sequence");
    if (cf == NULL)
        return -1;
    PyObject *wf = PySequence_Fast(wiring, "Loop: wiring must be a sequence");
    if (wf == NULL) {
        Py_DECREF(cf);
        return -1;
    }
    Py_ssize_t n = PySequence_Fast_GET_SIZE(cf);
    if (PySequence_Fast_GET_SIZE(wf) != n || width < 1 || n_sources < 0) {
        PyErr_SetString(PyExc_ValueError, "Loop: one wiring tuple per Calls, width >= 1, n_sources >= 0");
        goto fail;
    }
    self->inst = PyMem_Calloc((size_t)(n > 0 ? n : 1), sizeof(LoopInst));
    if (self->inst == NULL) {
        PyErr_NoMemory();
        goto fail;
    }
    self->n = n;
    self->jacobi = jacobi;
    self->width = width;
    self->n_sources = n_sources;
    self->start = start;
    self->h = h;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *c = PySequence_Fast_GET_ITEM(cf, i);
        if (!PyObject_TypeCheck(c, &CallsType) || ((Calls *)c)->in_vr == NULL) {
            PyErr_SetString(PyExc_TypeError, "Loop: calls must be initialised _fmi_calls.Calls objects");
            goto fail;
        }
        LoopInst *I = &self->inst[i];
        Py_INCREF(c);
        I->calls = (Calls *)c;
        I->n_in = I->calls->n_in;
        I->n_out = I->calls->n_out;
        I->time = NAN;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        LoopInst *I = &self->inst[i];
        PyObject *def_in, *latest, *limits, *conn, *src, *ft;
        int all_ft, raf, rbs;
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(wf, i), "OOOOOOpppnn:Loop wiring", &def_in, &latest, &limits,
                              &conn, &src, &ft, &all_ft, &raf, &rbs, &I->in_off, &I->out_off))
            goto fail;
        I->all_ft = all_ft;
        I->records_as_fed = raf;
        I->read_before_step = rbs;
        if (I->in_off < 1 || I->in_off + I->n_in > width || I->out_off < 1 || I->out_off + I->n_out > width) {
            PyErr_SetString(PyExc_ValueError, "Loop: columns beyond the row");
            goto fail;
        }
        if ((I->def_in = doubles(def_in, I->n_in, "default_in")) == NULL ||
            (I->latest = doubles(latest, I->n_out, "latest")) == NULL ||
            (I->limit = doubles(limits, I->n_out, "limits")) == NULL)
            goto fail;
        I->u = PyMem_Malloc(sizeof(double) * (size_t)(I->n_in > 0 ? I->n_in : 1));
        I->before = PyMem_Malloc(sizeof(double) * (size_t)(I->n_out > 0 ? I->n_out : 1));
        if (I->u == NULL || I->before == NULL) {
            PyErr_NoMemory();
            goto fail;
        }
        Py_ssize_t conn_limit[3] = {I->n_in, n, -1}, src_limit[2] = {I->n_in, n_sources}, ft_limit[1] = {I->n_out};
        if ((I->conn = ints(conn, 3, conn_limit, &I->n_conn)) == NULL ||
            (I->src = ints(src, 2, src_limit, &I->n_src)) == NULL ||
            (I->ft = ints(ft, 1, ft_limit, &I->n_ft)) == NULL)
            goto fail;
    }
    for (Py_ssize_t i = 0; i < n; i++) { /* a producer's output index: known once all are read */
        LoopInst *I = &self->inst[i];
        for (Py_ssize_t c = 0; c < I->n_conn; c++)
            if (I->conn[3 * c + 2] >= self->inst[I->conn[3 * c + 1]].n_out) {
                PyErr_SetString(PyExc_ValueError, "Loop: a connection from an output the producer does not have");
                goto fail;
            }
    }
    Py_ssize_t n_order, order_limit[1] = {n};
    self->order = ints(order, 1, order_limit, &n_order);
    if (self->order == NULL)
        goto fail;
    if (n_order != n) {
        PyErr_SetString(PyExc_ValueError, "Loop: the order names every instance once");
        goto fail;
    }
    Py_DECREF(cf);
    Py_DECREF(wf);
    Py_INCREF(Py_None);
    self->failure = Py_None;
    return 0;
fail:
    Loop_free_insts(self);
    Py_DECREF(cf);
    Py_DECREF(wf);
    return -1;
}

/* one value into the row being filled: 0, or -1 with an exception */
static int put(Loop *L, Py_ssize_t col, double v) {
    Py_ssize_t idx = L->row + col;
    if (idx >= PyList_GET_SIZE(L->buf)) {
        PyErr_SetString(PyExc_IndexError, "Loop: a row beyond the recorder's buffer");
        return -1;
    }
    PyObject *f = PyFloat_FromDouble(v);
    if (f == NULL)
        return -1;
    PyObject **items = ((PyListObject *)L->buf)->ob_item;
    PyObject *old = items[idx];
    items[idx] = f;
    Py_XDECREF(old);
    return 0;
}

static int put_all(Loop *L, Py_ssize_t col, const double *v, Py_ssize_t n) {
    for (Py_ssize_t i = 0; i < n; i++)
        if (put(L, col + i, v[i]) < 0)
            return -1;
    return 0;
}

/* record a failure of instance i in step k; returns 1 (or -1 with an exception) */
static int fail(Loop *L, Py_ssize_t k, Py_ssize_t i, int call, int status) {
    PyObject *values = Py_None;
    Py_INCREF(values);
    if (call == CALL_LIMIT) {
        Calls *c = L->inst[i].calls;
        Py_DECREF(values);
        values = float_list(c->out_buf, c->n_out);
        if (values == NULL)
            return -1;
    }
    PyObject *f = Py_BuildValue("(nniiN)", k, i, call, status, values);
    if (f == NULL)
        return -1;
    Py_XSETREF(L->failure, f);
    return 1;
}

/* inputs of instance I from the sources' row and the producers' latest outputs */
static void build_inputs(Loop *L, LoopInst *I, const double *src) {
    for (Py_ssize_t j = 0; j < I->n_in; j++)
        I->u[j] = I->def_in[j];
    for (Py_ssize_t c = 0; c < I->n_conn; c++)
        I->u[I->conn[3 * c]] = L->inst[I->conn[3 * c + 1]].latest[I->conn[3 * c + 2]];
    for (Py_ssize_t s = 0; s < I->n_src; s++)
        I->u[I->src[2 * s]] = src[I->src[2 * s + 1]];
}

/* one fmi2GetReal of instance i's outputs into its Calls' buffer, checked as
   FmuInstance.get_outputs checks them: 0, 1 (a failure recorded) or -1 (an exception) */
static int get_checked(Loop *L, Py_ssize_t k, Py_ssize_t i) {
    Calls *c = L->inst[i].calls;
    int status = call_get(c, c->out_buf);
    if (PyErr_Occurred())
        return -1;
    if (status > 1)
        return fail(L, k, i, CALL_GET, status);
    const double *limit = L->inst[i].limit;
    for (Py_ssize_t j = 0; j < c->n_out; j++)
        if (!(fabs(c->out_buf[j]) <= limit[j])) /* NaN fails too */
            return fail(L, k, i, CALL_LIMIT, status);
    return 0;
}

static int set_inputs(Loop *L, Py_ssize_t k, Py_ssize_t i) {
    LoopInst *I = &L->inst[i];
    if (!I->n_in)
        return 0;
    int status = call_set(I->calls, I->u);
    if (PyErr_Occurred())
        return -1;
    return status > 1 ? fail(L, k, i, CALL_SET, status) : 0;
}

/* the outputs read once the inputs are set (unless recorded as fed and stepping next) */
static int read_feedthrough(Loop *L, Py_ssize_t k, Py_ssize_t i, int do_step) {
    LoopInst *I = &L->inst[i];
    int r;
    if (do_step && !I->read_before_step)
        return 0;
    if (I->all_ft) {
        if (I->n_out) {
            if ((r = get_checked(L, k, i)) != 0)
                return r;
            memcpy(I->latest, I->calls->out_buf, sizeof(double) * (size_t)I->n_out);
        }
    } else if (I->n_ft) {
        if ((r = get_checked(L, k, i)) != 0)
            return r;
        for (Py_ssize_t j = 0; j < I->n_ft; j++)
            I->latest[I->ft[j]] = I->calls->out_buf[I->ft[j]];
    }
    return 0;
}

static int step_and_read(Loop *L, Py_ssize_t k, Py_ssize_t i, double t) {
    LoopInst *I = &L->inst[i];
    int status = call_step(I->calls, t, L->h);
    if (PyErr_Occurred())
        return -1;
    if (status > 1)
        return fail(L, k, i, CALL_STEP, status);
    return 0;
}

static int read_all(Loop *L, Py_ssize_t k, Py_ssize_t i) {
    LoopInst *I = &L->inst[i];
    int r;
    if (!I->n_out)
        return 0;
    if ((r = get_checked(L, k, i)) != 0)
        return r;
    memcpy(I->latest, I->calls->out_buf, sizeof(double) * (size_t)I->n_out);
    return 0;
}

/* one step (or the last row) of each algorithm: 0, 1 (a failure recorded) or -1 (an exception) */
static int step_gauss_seidel(Loop *L, Py_ssize_t k, double t, const double *src, int do_step) {
    int r;
    for (Py_ssize_t p = 0; p < L->n; p++) {
        Py_ssize_t i = L->order[p];
        LoopInst *I = &L->inst[i];
        I->time = t;
        build_inputs(L, I, src);
        if ((r = set_inputs(L, k, i)) != 0 || (r = read_feedthrough(L, k, i, do_step)) != 0)
            return r;
        if (L->row >= 0 && (put_all(L, I->in_off, I->u, I->n_in) < 0 ||
                            (!I->records_as_fed && put_all(L, I->out_off, I->latest, I->n_out) < 0)))
            return -1;
        if (do_step && ((r = step_and_read(L, k, i, t)) != 0 || (r = read_all(L, k, i)) != 0))
            return r;
        if (L->row >= 0 && I->records_as_fed && put_all(L, I->out_off, I->latest, I->n_out) < 0)
            return -1;
    }
    return 0;
}

static int step_jacobi(Loop *L, Py_ssize_t k, double t, const double *src, int do_step) {
    int r;
    for (Py_ssize_t i = 0; i < L->n; i++) /* every input from the values after step k-1 */
        build_inputs(L, &L->inst[i], src);
    for (Py_ssize_t i = 0; i < L->n; i++) {
        LoopInst *I = &L->inst[i];
        I->time = t;
        if (I->n_out)
            memcpy(I->before, I->latest, sizeof(double) * (size_t)I->n_out);
        if ((r = set_inputs(L, k, i)) != 0 || (r = read_feedthrough(L, k, i, do_step)) != 0)
            return r;
        if (L->row >= 0 && (put_all(L, I->in_off, I->u, I->n_in) < 0 ||
                            put_all(L, I->out_off, I->records_as_fed ? I->before : I->latest, I->n_out) < 0))
            return -1;
    }
    if (do_step) {
        for (Py_ssize_t i = 0; i < L->n; i++)
            if ((r = step_and_read(L, k, i, t)) != 0)
                return r;
        for (Py_ssize_t i = 0; i < L->n; i++)
            if ((r = read_all(L, k, i)) != 0)
                return r;
    }
    return 0;
}

static PyObject *Loop_run(Loop *self, PyObject *args) {
    Py_ssize_t k0, k1, src_k0, buf_off;
    int do_step;
    PyObject *src, *buf;
    if (self->inst == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Loop: not initialised");
        return NULL;
    }
    if (!PyArg_ParseTuple(args, "nnpOnOn:run", &k0, &k1, &do_step, &src, &src_k0, &buf, &buf_off))
        return NULL;
    if (k1 < k0 || k0 < src_k0) {
        PyErr_SetString(PyExc_ValueError, "Loop.run: k0 <= k1 and src_k0 <= k0");
        return NULL;
    }
    if (buf != Py_None && (!PyList_Check(buf) || buf_off < 0)) {
        PyErr_SetString(PyExc_TypeError, "Loop.run: buf must be a list (or None), buf_off >= 0");
        return NULL;
    }
    Py_buffer view = {0};
    const double *rows = NULL;
    if (self->n_sources > 0) {
        if (PyObject_GetBuffer(src, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
            return NULL;
        if (view.itemsize != sizeof(double) || view.format == NULL || strcmp(view.format, "d") != 0 ||
            view.len < (Py_ssize_t)sizeof(double) * (k1 - src_k0) * self->n_sources) {
            PyBuffer_Release(&view);
            PyErr_SetString(PyExc_ValueError, "Loop.run: src must hold float64 source rows up to step k1");
            return NULL;
        }
        rows = (const double *)view.buf;
    }
    Py_INCREF(Py_None);
    Py_XSETREF(self->failure, Py_None);
    self->buf = buf == Py_None ? NULL : buf;
    self->done = 0;
    Py_ssize_t k = k0;
    int r = 0;
    for (; k < k1; k++) {
        if (PyErr_CheckSignals() < 0) {
            r = -1;
            break;
        }
        if (self->interrupted)
            break;
        double t = self->start + (double)k * self->h;
        self->row = -1;
        if (self->buf != NULL) {
            self->row = buf_off + (k - k0) * self->width;
            if (put(self, 0, t) < 0) {
                r = -1;
                break;
            }
        }
        const double *s = rows != NULL ? rows + (k - src_k0) * self->n_sources : NULL;
        r = self->jacobi ? step_jacobi(self, k, t, s, do_step) : step_gauss_seidel(self, k, t, s, do_step);
        if (r != 0)
            break;
        self->done = k - k0 + 1;
    }
    self->buf = NULL;
    if (rows != NULL)
        PyBuffer_Release(&view);
    if (r < 0)
        return NULL;
    return PyLong_FromSsize_t(k - k0);
}

static LoopInst *loop_inst(Loop *self, PyObject *index) {
    Py_ssize_t i = PyNumber_AsSsize_t(index, PyExc_IndexError);
    if (i == -1 && PyErr_Occurred())
        return NULL;
    if (self->inst == NULL || i < 0 || i >= self->n) {
        PyErr_SetString(PyExc_IndexError, "Loop: no such instance");
        return NULL;
    }
    return &self->inst[i];
}

static PyObject *Loop_latest(Loop *self, PyObject *index) {
    LoopInst *I = loop_inst(self, index);
    return I == NULL ? NULL : float_list(I->latest, I->n_out);
}

static PyObject *Loop_set_latest(Loop *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "Loop.set_latest(i, values) takes 2 arguments");
        return NULL;
    }
    LoopInst *I = loop_inst(self, args[0]);
    if (I == NULL)
        return NULL;
    double *v = doubles(args[1], I->n_out, "latest");
    if (v == NULL)
        return NULL;
    memcpy(I->latest, v, sizeof(double) * (size_t)I->n_out);
    PyMem_Free(v);
    Py_RETURN_NONE;
}

static PyObject *Loop_time(Loop *self, PyObject *index) {
    LoopInst *I = loop_inst(self, index);
    return I == NULL ? NULL : PyFloat_FromDouble(I->time);
}

static PyMethodDef Loop_methods[] = {
    {"run", (PyCFunction)Loop_run, METH_VARARGS,
     "run(k0, k1, do_step, src, src_k0, buf, buf_off) -> steps done (see the module's source)"},
    {"latest", (PyCFunction)Loop_latest, METH_O, "latest(i) -> list: instance i's outputs known now"},
    {"set_latest", (PyCFunction)(void (*)(void))Loop_set_latest, METH_FASTCALL,
     "set_latest(i, values): instance i's outputs known now"},
    {"time", (PyCFunction)Loop_time, METH_O, "time(i) -> float: instance i's communication time"},
    {NULL, NULL, 0, NULL},
};

static PyMemberDef Loop_members[] = {
    {"interrupted", T_INT, offsetof(Loop, interrupted), 0, "nonzero: stop before the next step"},
    {"done", T_PYSSIZET, offsetof(Loop, done), READONLY, "steps completed by the last run"},
    {"failure", T_OBJECT, offsetof(Loop, failure), READONLY,
     "(k, instance, call, status, values) of the last run's failure, or None"},
    {NULL, 0, 0, 0, NULL},
};

static PyTypeObject LoopType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "_fmi_calls.Loop",
    .tp_basicsize = sizeof(Loop),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The fixed-step loop over instances whose per-step calls are Calls (see the module's source).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Loop_init,
    .tp_dealloc = (destructor)Loop_dealloc,
    .tp_methods = Loop_methods,
    .tp_members = Loop_members,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_fmi_calls", "The master's per-step FMI 2.0 calls made from C.", -1,
    NULL, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__fmi_calls(void) {
    if (PyType_Ready(&CallsType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    Py_INCREF(&CallsType);
    if (PyModule_AddObject(m, "Calls", (PyObject *)&CallsType) < 0) {
        Py_DECREF(&CallsType);
        Py_DECREF(m);
        return NULL;
    }
    if (PyType_Ready(&LoopType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&LoopType);
    if (PyModule_AddObject(m, "Loop", (PyObject *)&LoopType) < 0) {
        Py_DECREF(&LoopType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
