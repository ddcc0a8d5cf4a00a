# C types for the compiled twin of afsmc_identified.py (cosim/build.py; the .py stays the source
# and the reference: the twin runs the same operations in the same order, with the scalars
# below as C doubles instead of Python floats and the kernel as an extension type).
cimport cython
from . cimport libm as math

@cython.locals(i=cython.Py_ssize_t)
cdef _fill(double[::1] target, values, str key)
cpdef bint applies(cfg)


cdef class IdentifiedKernel:
    cdef double lam, a, b, d, K_d, w, phi, u_max, z_c, tau_obs, tau_id, tau_low, T_id, T_noise, p_id
    cdef double s_gate, gate_hold, visc_max, coulomb_max, width, gain_h, alpha, k_obs, hold, p_hold
    cdef double zeta, theta_prev, has_prev, obs_p, obs_k, obs_m, obs_a, id_p, id_m
    cdef double s_u, s_s, s_f_hat, s_u_unsat, s_zeta, s_theta, s_e, s_omega, s_q, s_q1, s_f_F, s_T_L, s_y, s_y1
    cdef bint two_stage, has_ident
    cdef Py_ssize_t n_L
    cdef list theta_F
    cdef double[::1] centres, theta_L, xi_L, logs, lp, hp, lf, c, P, sig, g
    cdef double[::1] p_lp, p_hp, p_lf, p_c, p_P, p_sig, p_g, x, xh, xl, v

    @cython.locals(i=cython.Py_ssize_t, target=cython.double[::1])
    cpdef load(self, dict state)
    cpdef dict dump(self)
    cpdef dict dump_sample(self)
    @cython.locals(i=cython.Py_ssize_t, target=cython.double[::1])
    cpdef load_sample(self, dict sample)

    @cython.locals(n=cython.Py_ssize_t, i=cython.Py_ssize_t, j=cython.Py_ssize_t, k=cython.Py_ssize_t,
                   m=cython.Py_ssize_t, b=cython.Py_ssize_t, a_obs=cython.double, a_hp=cython.double,
                   a_lo=cython.double, lam=cython.double, a_sig=cython.double, h=cython.double, r=cython.double,
                   v=cython.double, e=cython.double, s2=cython.double, hold=cython.double, trace=cython.double,
                   limit=cython.double, t=cython.double, c_v=cython.double, floor=cython.double,
                   trace_factor=cython.double, order=cython.Py_ssize_t, lp=cython.double[::1],
                   hp=cython.double[::1], lf=cython.double[::1], c=cython.double[::1], P=cython.double[::1],
                   sig=cython.double[::1], x=cython.double[::1], xh=cython.double[::1], xl=cython.double[::1],
                   band=cython.double[::1])
    cdef _identify(self, double y, double omega, double zeta, double theta, double s)

    @cython.locals(n=cython.Py_ssize_t, i=cython.Py_ssize_t, j=cython.Py_ssize_t, acc=cython.double,
                   den=cython.double, g=cython.double, P=cython.double[::1], c=cython.double[::1],
                   v=cython.double[::1])
    cdef _rls(self, double[::1] phi, double e, double sigma2)

    @cython.locals(zeta=cython.double, q1=cython.double, q=cython.double, y1=cython.double, y=cython.double,
                   has=cython.bint, displacement=cython.double, sg=cython.double, lam=cython.double,
                   e=cython.double, de=cython.double, s=cython.double, alpha_r=cython.double, f_F=cython.double,
                   f_L=cython.double, f_hat=cython.double, top=cython.double, total=cython.double,
                   r=cython.double, width=cython.double, phi=cython.double, t=cython.double, sw=cython.double,
                   u_unsat=cython.double, u=cython.double, u_max=cython.double, i=cython.Py_ssize_t,
                   c=cython.double[::1], logs=cython.double[::1], xi=cython.double[::1])
    cpdef int sample(self, double theta_ref, double omega_ref, double alpha_ref, double theta,
                     double omega) except -1
    cpdef tuple evaluate(self, double theta_ref, double omega_ref, double alpha_ref, double theta, double omega)

    @cython.locals(alpha=cython.double, k=cython.double, b=cython.double, a=cython.double, u=cython.double,
                   omega=cython.double, q1=cython.double, y1=cython.double, n=cython.Py_ssize_t,
                   i=cython.Py_ssize_t, order=cython.Py_ssize_t)
    cpdef advance(self, double h)


# the AFSMC FMU's C per-step path (cosim/shim/fast_path.h): exported to the shim in __pyx_capi__
@cython.locals(k=IdentifiedKernel)
cdef int fast_outputs(object model, const double* inputs, double* state, double* outputs) except -1
@cython.locals(k=IdentifiedKernel)
cdef int fast_advance(object model, const double* inputs, double* state, double* outputs, double h) except -1
