# C types for the compiled twin of friction_id.py (cosim/build.py; the .py stays the source
# and the reference: the twin runs the same operations in the same order, with the scalars
# below as C doubles instead of Python floats).
cimport cython
from . cimport libm as math

cpdef list step_gains(cfg, double h)
cpdef double friction_part(list c, double omega, double zeta)

@cython.locals(a_hp=cython.double, a_lf=cython.double, lam_h=cython.double, lam_v=cython.double,
               c_c=cython.double, c_s=cython.double, c_v=cython.double, Pv=cython.double, v=cython.double,
               e=cython.double, P00=cython.double, P01=cython.double, P11=cython.double, v0=cython.double,
               v1=cython.double, den=cython.double, trace=cython.double, limit=cython.double,
               p1=cython.double, p2=cython.double, p3=cython.double, yh=cython.double, rem=cython.double,
               rem_h=cython.double, w_h=cython.double, gate=cython.bint, i=cython.Py_ssize_t,
               j=cython.Py_ssize_t, h=cython.double, hold=cython.double, lp=list, hp=list, lf=list, g=list,
               x=list)
cpdef dict identify(cfg, dict st, double a_obs, double y, double omega, double zeta, double omega_ref, double s)
