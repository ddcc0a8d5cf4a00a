# C types for the compiled twin of control_laws.py (cosim/build.py; the .py stays the source
# and the reference: the twin runs the same operations in the same order, with the scalars
# below as C doubles instead of Python floats; the FMUs call these with floats only).
cimport cython
from . cimport libm as math

@cython.locals(e=cython.double, de=cython.double)
cpdef tuple sliding_variables(double theta_ref, double omega_ref, double alpha_ref, double theta, double omega,
                              double lam)
cpdef double switching_function(double s, double phi)
cpdef double sliding_mode_voltage(double omega, double s, double alpha_r, double f_hat, double a, double b,
                                  double K_d, double w, double phi)
cpdef double saturate(double u, double u_max)
@cython.locals(sg=cython.double)
cpdef double bristle_update(double zeta, double displacement, double z_c)
@cython.locals(total=cython.double, x=cython.double, y=cython.double)
cpdef double _dot(a, b)
@cython.locals(alpha=cython.double, k=cython.double)
cpdef tuple observer_update(double q, double omega, double u, double f_F, double a, double b, double h,
                            double tau)
@cython.locals(push=cython.double)
cpdef bint adaptation_frozen(double s, double b, double u_unsat, double u_max)

@cython.locals(zeta=cython.double, identified=cython.bint, q1=cython.double, q=cython.double,
               y1=cython.double, y=cython.double, e=cython.double, de=cython.double, s=cython.double,
               alpha_r=cython.double, f_F=cython.double, f_L=cython.double, f_hat=cython.double,
               u_unsat=cython.double, u=cython.double, sample=dict)
cpdef dict afsmc_evaluate(cfg, state, double theta_ref, double omega_ref, double alpha_ref, double theta,
                          double omega)

@cython.locals(new=dict, identified=cython.bint, frozen=cython.bint)
cpdef dict afsmc_advance(cfg, state, sample, double h)
