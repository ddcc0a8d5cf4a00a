# C types for the compiled twin of friction_id.py (cosim/build.py; the .py stays the source
# and the reference: the twin runs the same operations in the same order, with the scalars
# below as C doubles instead of Python floats).
cimport cython
from . cimport libm as math

cpdef list step_gains(cfg, double h)
cpdef double friction_part(list c, double omega, double zeta)

@cython.locals(c_v=cython.double)
cpdef list project(list c, double visc_max, double coulomb_max)

@cython.locals(n=cython.Py_ssize_t, i=cython.Py_ssize_t, j=cython.Py_ssize_t, acc=cython.double,
               den=cython.double, g=cython.double, v=list)
cpdef tuple rls_update(list c, list P, list phi, double e, double sigma2)

@cython.locals(n=cython.Py_ssize_t, i=cython.Py_ssize_t, trace=cython.double, limit=cython.double, v=cython.double)
cpdef tuple bound_and_project(cfg, list c, list P)

@cython.locals(a_hp=cython.double, a_lo=cython.double, lam=cython.double, a_sig=cython.double, h=cython.double,
               n=cython.Py_ssize_t, i=cython.Py_ssize_t, j=cython.Py_ssize_t, k=cython.Py_ssize_t,
               m=cython.Py_ssize_t, b=cython.Py_ssize_t, v=cython.double, e=cython.double, s2=cython.double,
               hold=cython.double, lp=list, hp=list, lf=list, sig=list,
               c=list, P=list, x=list, xh=list, xl=list, band=list)
cpdef dict identify(cfg, dict st, double a_obs, double y, double omega, double zeta, double theta, double s)
