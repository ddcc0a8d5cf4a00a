# C types for the compiled twin of plant_model.py (cosim/build.py; the .py stays the source).
cimport cython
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
    cdef readonly double n_th, n_om, n_ia, n_z, o_th, o_om, o_ia, o_Tf

    cdef double _n_substeps(self, double om, double remaining) except? -1.0
    cdef _coefficients(self, double dt)
    cpdef int run(self, double th, double om, double ia, double z, double u, double T_load, double h) except -1
    cpdef int output_values(self, double th, double om, double ia, double z, double u) except -1
    cdef int _step_reduced(self, double th, double om, double z, double u, double T_load, double h) except -1
    cdef int _step_rk4(self, double th, double om, double ia, double z, double u, double T_load,
                       double h) except -1
    cdef int _step_exponential(self, double th, double om, double ia, double z, double u, double T_load,
                               double h) except -1


# the DCMotor FMU's C per-step path (cosim/shim/fast_path.h): exported to the shim in __pyx_capi__
@cython.locals(st=Stepper)
cdef int fast_outputs(object model, const double* inputs, double* state, double* outputs) except -1
@cython.locals(st=Stepper)
cdef int fast_advance(object model, const double* inputs, double* state, double* outputs, double h) except -1
