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
 * The GIL stays held during the calls, as with a ctypes.PyDLL function: the master is
 * single-threaded, and a pythonfmu FMU takes the GIL itself in every call. As with PyDLL, a
 * Python exception that the FMU's code left set is raised after the call.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>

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
    if (self->version == 3)
        self->status = ((set_float64_fn)self->set_real)(self->component, self->in_vr, (size_t)self->n_in,
                                                        self->in_buf, (size_t)self->n_in);
    else
        self->status = self->set_real(self->component, self->in_vr, (size_t)self->n_in, self->in_buf);
    if (PyErr_Occurred()) /* left by code the FMU ran in this interpreter: raised, as ctypes.PyDLL does */
        return NULL;
    return PyLong_FromLong(self->status);
}

static PyObject *Calls_get(Calls *self, PyObject *Py_UNUSED(ignored)) {
    if (self->version == 3)
        self->status = ((get_float64_fn)self->get_real)(self->component, self->out_vr, (size_t)self->n_out,
                                                        self->out_buf, (size_t)self->n_out);
    else
        self->status = self->get_real(self->component, self->out_vr, (size_t)self->n_out, self->out_buf);
    if (PyErr_Occurred())
        return NULL;
    if (self->status > 1)
        Py_RETURN_NONE;
    PyObject *list = PyList_New(self->n_out);
    if (list == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < self->n_out; i++) {
        PyObject *v = PyFloat_FromDouble(self->out_buf[i]);
        if (v == NULL) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, i, v);
    }
    return list;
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
    if (self->version == 3) {
        _Bool event = 0, terminate = 0, early = 0;
        double last = t;
        self->status = ((do_step3_fn)self->do_step)(self->component, t, h, 1, &event, &terminate, &early, &last);
        if (self->status <= 1 && (event || terminate || early))
            self->status = 3; /* an event, a termination or an early return: not a step the master can take */
    } else {
        self->status = self->do_step(self->component, t, h, 1); /* noSetFMUStatePriorToCurrentPoint */
    }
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
    return m;
}
