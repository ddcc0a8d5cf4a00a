# C types for the compiled twin of afsmc_fast.py (cosim/build.py; the .py stays the source
# and the reference: the twin runs the same operations in the same order, with the locals
# below as C doubles instead of Python floats).
cimport cython
from . cimport libm as math
from .libm cimport unary

@cython.locals(r=cython.double, c=cython.double, top=cython.double, total=cython.double, m=cython.double,
               v=cython.double)
cdef list _memberships(double xv, tuple centres, double width, unary exp=*)


cdef class AfsmcKernel:
    cdef public object cfg
    cdef public tuple _parts_F
    cdef public tuple _parts_L
    cdef public bint _fast
    cdef public double _eta_F
    cdef public double _eta_L
    cdef public bint _plain_update
    cdef public bint _observer
    cdef public bint _two_stage
    cdef public object _gain_h
    cdef public tuple _gain

    @cython.locals(zeta=cython.double, q1=cython.double, q=cython.double, displacement=cython.double,
                   sg=cython.double, lam=cython.double, e=cython.double, de=cython.double, s=cython.double,
                   alpha_r=cython.double, w_om=cython.double, w_z=cython.double, w_l=cython.double,
                   f_F=cython.double, f_L=cython.double, f_hat=cython.double, phi=cython.double,
                   sw=cython.double, u_unsat=cython.double, u_max=cython.double, u=cython.double,
                   d=cython.double, a=cython.double, m=cython.double, x=cython.double, y=cython.double,
                   mu_om=list, mu_z=list, xi_F=list, xi_L=list)
    cpdef dict evaluate(self, dict state, double theta_ref, double omega_ref, double alpha_ref, double theta,
                        double omega)

    @cython.locals(alpha=cython.double, k=cython.double, q1=cython.double, s=cython.double,
                   sig=cython.double, decay=cython.double, gain=cython.double, w=cython.double,
                   r=cython.double, a=cython.double, b=cython.double, frozen=cython.bint, new=dict)
    cpdef dict advance(self, dict state, dict sample, double h)
