/* _row_format: results.csv rows formatted in C, the same bytes as Python's '%.17g'.
 *
 * Contract (driven by cosim/row_format.py):
 *
 *   format_rows(values, n, width) -> str
 *       The first n rows of width values each, from values (a list of floats, or any
 *       object exporting a contiguous buffer of C doubles, format 'd'), as
 *       ",".join(["%.17g"] * width) + "\n" repeated n times and applied with Python's
 *       '%' operator would give them: the exact decimal value of each double rounded to
 *       17 significant digits (round half to even), in C's %g style (fixed notation for
 *       decimal exponents -4..16, else d.ddde+XX), trailing zeros dropped; "inf", "-inf",
 *       "nan" (any NaN, whatever its sign bit), "-0" for negative zero.
 *       TypeError if an element of a list is not a float or an int; ValueError if the
 *       values are fewer than n * width.
 *
 * Why: Python's '%.17g' (and C's printf) convert through multiple-precision arithmetic,
 * about half a microsecond per value, and a row of the paper system has 17 values: the
 * formatting cost more than the step it records. Here a double x = m * 2^e
 * (m < 2^53) in 1e-11 <= |x| < 1e17 is converted exactly in 128-bit integers:
 * with k = floor(log10 |x|) and j = 16 - k in 0..27, x * 10^j = m * 5^j * 2^(e + j), where
 * m * 5^j < 2^53 * 5^27 < 2^116, so the 17 digits are that product shifted right by
 * -(e + j) bits and rounded half to even on the exact remainder. Any other value (zero
 * excepted) goes to PyOS_double_to_string(x, 'g', 17, 0, NULL), the function Python's
 * '%' operator calls, so every value is formatted exactly as Python formats it. The tests
 * compare both on millions of doubles (tests/test_row_format.py).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define DIGITS 17
/* the longest value: "-" + 17 digits + "." + "e-308" or "0.0000" + 17 digits, with margin */
#define MAX_VALUE_CHARS 32

typedef unsigned __int128 u128;

static const uint64_t POW10[DIGITS + 1] = {
    1ULL, 10ULL, 100ULL, 1000ULL, 10000ULL, 100000ULL, 1000000ULL, 10000000ULL,
    100000000ULL, 1000000000ULL, 10000000000ULL, 100000000000ULL, 1000000000000ULL,
    10000000000000ULL, 100000000000000ULL, 1000000000000000ULL, 10000000000000000ULL,
    100000000000000000ULL};

/* "00" "01" ... "99" */
static const char PAIRS[] =
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
    "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
    "8081828384858687888990919293949596979899";

/* 5^j for j = 0..27 (5^27 < 2^63) */
static uint64_t POW5[28];

static void init_pow5(void) {
    POW5[0] = 1;
    for (int j = 1; j < 28; j++)
        POW5[j] = POW5[j - 1] * 5;
}

/* The 17 significant digits of x (> 0, finite) as an integer in [10^16, 10^17) and the
 * decimal exponent of the first, exactly rounded half to even; 0 where x is outside the
 * exact range (the caller then uses Python's conversion). */
static int exact_digits(double x, uint64_t *digits, int *exponent) {
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    int biased = (int)((bits >> 52) & 0x7ff);
    uint64_t m = bits & ((1ULL << 52) - 1);
    int e;
    if (biased == 0) {
        e = -1074;                      /* subnormal: far below the exact range anyway */
    } else {
        m |= 1ULL << 52;
        e = biased - 1075;
    }
    /* floor(log10 x) from the binary exponent: floor(log2 x) * log10(2) (78913 / 2^18) is
     * k or k - 1 (corrected below on the exact value); cheaper than log10() */
    int k = ((e + 52) * 78913) >> 18;
    for (int tries = 0; tries < 3; tries++) {
        int j = 16 - k;
        if (j < 0 || j > 27)
            return 0;
        u128 p = (u128)m * POW5[j];
        int s = e + j;                  /* x * 10^j = p * 2^s */
        u128 q, rem = 0, half = 0;
        if (s >= 0) {
            if (s > 60)
                return 0;
            q = p << s;                 /* p < 2^116 and x * 10^j < 10^18 here: no overflow */
        } else {
            if (-s >= 127)
                return 0;
            q = p >> (-s);
            rem = p & (((u128)1 << (-s)) - 1);
            half = (u128)1 << (-s - 1);
        }
        if (q < POW10[16]) {            /* k was one too high */
            k--;
            continue;
        }
        if (q >= POW10[17]) {           /* k was one too low */
            k++;
            continue;
        }
        uint64_t d = (uint64_t)q;
        if (rem > half || (rem == half && half != 0 && (d & 1)))
            d++;
        if (d == POW10[17])             /* rounded up to the next power of ten: no double */
            return 0;                   /* in the range does (checked), Python's if one did */
        *digits = d;
        *exponent = k;
        return 1;
    }
    return 0;
}

/* e+XX / e-XX: two digits, as |x| <= 17 in the exact range */
static char *write_exponent(char *out, int x) {
    *out++ = 'e';
    if (x < 0) {
        *out++ = '-';
        x = -x;
    } else {
        *out++ = '+';
    }
    *out++ = (char)('0' + x / 10);
    *out++ = (char)('0' + x % 10);
    return out;
}

/* C's %.17g layout of the digits d (17 of them) with decimal exponent x; returns the end. */
static char *layout(char *out, uint64_t d, int x) {
    char digit[DIGITS];
    /* two digits at a time, from two 32-bit halves (d < 10^17): fewer 64-bit divisions */
    uint32_t hi = (uint32_t)(d / 100000000ULL), lo = (uint32_t)(d % 100000000ULL);
    for (int i = DIGITS - 1; i >= DIGITS - 8; i -= 2) {
        memcpy(digit + i - 1, PAIRS + 2 * (lo % 100), 2);
        lo /= 100;
    }
    for (int i = DIGITS - 9; i >= 1; i -= 2) {
        memcpy(digit + i - 1, PAIRS + 2 * (hi % 100), 2);
        hi /= 100;
    }
    digit[0] = (char)('0' + hi);
    int last = DIGITS - 1;              /* trailing zeros are dropped (no '#' flag) */
    while (last > 0 && digit[last] == '0')
        last--;
    if (x >= -4 && x < DIGITS) {
        if (x >= 0) {
            memcpy(out, digit, (size_t)x + 1);
            out += x + 1;
            if (last > x) {
                *out++ = '.';
                memcpy(out, digit + x + 1, (size_t)(last - x));
                out += last - x;
            }
        } else {
            *out++ = '0';
            *out++ = '.';
            for (int i = 0; i < -x - 1; i++)
                *out++ = '0';
            memcpy(out, digit, (size_t)last + 1);
            out += last + 1;
        }
    } else {
        *out++ = digit[0];
        if (last > 0) {
            *out++ = '.';
            memcpy(out, digit + 1, (size_t)last);
            out += last;
        }
        out = write_exponent(out, x);
    }
    return out;
}

/* x as '%.17g' formats it, written at out; the end, or NULL with a Python error set. */
static char *format_value(char *out, double x) {
    if (x == 0.0) {
        if (signbit(x))
            *out++ = '-';
        *out++ = '0';
        return out;
    }
    uint64_t d;
    int k;
    if (isfinite(x) && exact_digits(fabs(x), &d, &k)) {
        if (x < 0)
            *out++ = '-';
        return layout(out, d, k);
    }
    char *text = PyOS_double_to_string(x, 'g', DIGITS, 0, NULL);
    if (text == NULL)
        return NULL;
    size_t len = strlen(text);
    if (len > MAX_VALUE_CHARS) {        /* cannot happen for a double; never overrun */
        PyMem_Free(text);
        PyErr_SetString(PyExc_SystemError, "a formatted value is longer than expected");
        return NULL;
    }
    memcpy(out, text, len);
    PyMem_Free(text);
    return out + len;
}

static PyObject *format_rows(PyObject *self, PyObject *args) {
    PyObject *values;
    Py_ssize_t n, width;
    if (!PyArg_ParseTuple(args, "Onn", &values, &n, &width))
        return NULL;
    if (n < 0 || width < 1) {
        PyErr_SetString(PyExc_ValueError, "format_rows: n must be >= 0 and width >= 1");
        return NULL;
    }
    if (n > PY_SSIZE_T_MAX / width / (MAX_VALUE_CHARS + 1)) {
        PyErr_SetString(PyExc_OverflowError, "format_rows: too many values");
        return NULL;
    }
    Py_ssize_t count = n * width;
    Py_buffer view;
    const double *doubles = NULL;
    int have_view = 0;
    if (PyList_Check(values)) {
        if (PyList_GET_SIZE(values) < count) {
            PyErr_Format(PyExc_ValueError, "format_rows: %zd values for %zd rows of %zd",
                         PyList_GET_SIZE(values), n, width);
            return NULL;
        }
    } else {
        if (PyObject_GetBuffer(values, &view, PyBUF_FORMAT | PyBUF_C_CONTIGUOUS) < 0)
            return NULL;
        have_view = 1;
        if (view.itemsize != sizeof(double) || view.format == NULL || strcmp(view.format, "d") != 0) {
            PyBuffer_Release(&view);
            PyErr_SetString(PyExc_TypeError, "format_rows: a buffer of doubles (format 'd') is needed");
            return NULL;
        }
        if (view.len / (Py_ssize_t)sizeof(double) < count) {
            PyBuffer_Release(&view);
            PyErr_Format(PyExc_ValueError, "format_rows: %zd values for %zd rows of %zd",
                         view.len / (Py_ssize_t)sizeof(double), n, width);
            return NULL;
        }
        doubles = (const double *)view.buf;
    }
    char *text = PyMem_Malloc((size_t)count * (MAX_VALUE_CHARS + 1) + 1);
    PyObject *result = NULL;
    if (text == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    char *out = text;
    for (Py_ssize_t i = 0; i < count; i++) {
        double x;
        if (doubles != NULL) {
            x = doubles[i];
        } else {
            PyObject *item = PyList_GET_ITEM(values, i);
            if (PyFloat_CheckExact(item)) {
                x = PyFloat_AS_DOUBLE(item);
            } else if (PyFloat_Check(item) || PyLong_Check(item)) {
                x = PyFloat_AsDouble(item);     /* an int: as '%' converts it (OverflowError if huge) */
                if (x == -1.0 && PyErr_Occurred())
                    goto done;
            } else {
                PyErr_Format(PyExc_TypeError, "format_rows: value %zd is %.100s, not a number",
                             i, Py_TYPE(item)->tp_name);
                goto done;
            }
        }
        out = format_value(out, x);
        if (out == NULL)
            goto done;
        *out++ = (i % width == width - 1) ? '\n' : ',';
    }
    result = PyUnicode_DecodeASCII(text, out - text, "strict");
done:
    PyMem_Free(text);
    if (have_view)
        PyBuffer_Release(&view);
    return result;
}

static PyMethodDef methods[] = {
    {"format_rows", format_rows, METH_VARARGS,
     "format_rows(values, n, width) -> str: n rows of width values as '%.17g' formats them"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_row_format",
    "results.csv rows formatted in C, byte for byte as Python's '%.17g' (see the source).",
    -1, methods,
};

PyMODINIT_FUNC PyInit__row_format(void) {
    init_pow5();
    return PyModule_Create(&module);
}
