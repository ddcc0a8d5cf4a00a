# C types for the compiled twin of plant_model.py (cosim/build.py; the .py stays the source).
from . cimport libm as math


cdef class Stepper:
    cdef readonly object p
    cdef readonly double max_substep
    cdef readonly double R, L, K_m, K_b, J, beta, s0, s1, s2, F_c, dF, v_s, inv_vs, inv_J
    cdef readonly double dt_max, inv_gain, lam, inv_L, Kb_L, KmJ, inv_R
    cdef readonly bint exponential
    cdef readonly int kind
    cdef readonly long taken, limit
    cdef readonly double step_h, step_u, step_T
    cdef dict _cache
    cdef double c_dt, cE, cE2, cQ, cf1, cf2, cf3

    cdef double _n_substeps(self, double om, double remaining) except? -1.0
    cdef _coefficients(self, double dt)
    cdef tuple _step_reduced(self, object x, double u, double T_load, double h)
    cdef tuple _step_rk4(self, object x, double u, double T_load, double h)
    cdef tuple _step_exponential(self, object x, double u, double T_load, double h)
