# C's libm functions that the compiled modules call for ``math.<name>`` (cimported "as math" by
# their augmenting .pxd; any other math.<name> stays Python's). Python's math.exp and
# math.expm1 call these same libm functions and return their result unchanged (they differ
# only by raising OverflowError where C returns inf; every call in this package has an
# argument <= 0 or NaN, where neither overflows). math.copysign and math.isfinite give the
# same results in both; math.ceil returns the same whole number (an int in Python, a double here).
cdef extern from "<math.h>" nogil:
    double exp(double x)
    double expm1(double x)
    double ceil(double x)
    double copysign(double x, double y)
    bint _c_isfinite "isfinite"(double x)

ctypedef double (*unary)(double) noexcept nogil


cdef inline bint isfinite(double x) noexcept nogil:
    return _c_isfinite(x)
