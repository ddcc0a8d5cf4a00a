"""The default AFSMC (identified friction part, ``estimator = 1``) as one object that owns its state.

The FMU's hot path for the configurations of :func:`applies` (the defaults among them):
:class:`IdentifiedKernel` runs :func:`~.control_laws.afsmc_evaluate`,
:func:`~.friction_id.identify` and :func:`~.control_laws.afsmc_advance` with the same
floating-point operations in the same order, so every value equals the reference's to the
last bit (tests/test_afsmc_identified.py compares :meth:`~IdentifiedKernel.dump` with the
reference's state after every step). It is fast because it does per configuration and per
step size what the reference does per call, and keeps its state as scalars and lists updated
in place instead of dicts of new lists: ``array("d")`` buffers, which the compiled twin
(``afsmc_identified.pxd``) reads as C arrays of doubles, its scalars as C doubles. Units as in :mod:`.control_laws`.

Contract: ``load(state)`` takes a state of :func:`~.control_laws.afsmc_initial_state`'s
form; ``evaluate(theta_ref, omega_ref, alpha_ref, theta, omega)`` samples at ``t`` and
returns ``(u, s, f_hat, T_friction_hat, T_load_hat)``, as often as the inputs change, without
changing the state; ``advance(h)`` moves the state to ``t + h`` with the last sample held.
``dump()`` and ``dump_sample()`` give the reference's state and sample dicts (an FMU state
snapshot), ``load_sample(sample)`` takes such a sample back.
"""
# cython: boundscheck=False, wraparound=False
from __future__ import annotations

import math
from array import array

from .control_laws import ESTIMATOR_IDENTIFIED, LOAD_OBSERVER, AfsmcConfig, _check_finite
from .friction_id import HP_ORDER, N_COEF, P_TRACE_FACTOR, SIGMA2_FLOOR

def _zeros(n: int) -> array:
    """A buffer of ``n`` doubles, all 0.0."""
    return array("d", [0.0] * n)


def _fill(target, values, key: str) -> None:
    """Copy the list ``values`` (state key ``key``) into the buffer ``target``, same length."""
    if len(values) != len(target):
        raise ValueError(f"IdentifiedKernel: {key} has {len(values)} values, expected {len(target)}")
    for i in range(len(target)):
        target[i] = float(values[i])


def applies(cfg: AfsmcConfig) -> bool:
    """True where :class:`IdentifiedKernel` computes the whole law: identified friction part,
    load rules on the observer output q with fixed consequents (``load_rate = 0``), one input."""
    return (cfg.adaptive and cfg.estimator == ESTIMATOR_IDENTIFIED and cfg.load_input == LOAD_OBSERVER
            and not cfg.load_rate > 0.0 and len(cfg.load_grid.centres) == 1)


class IdentifiedKernel:
    """Exact, stateful evaluate/advance of one :class:`AfsmcConfig` (see the module docstring)."""

    def __init__(self, cfg: AfsmcConfig):
        if not applies(cfg):
            raise ValueError("IdentifiedKernel: the configuration is not the identified law on the observer")
        fid = cfg.friction_id
        self.lam = cfg.lam
        self.a = cfg.a
        self.b = cfg.b
        self.d = cfg.d
        self.K_d = cfg.K_d
        self.w = cfg.w
        self.phi = cfg.phi
        self.u_max = cfg.u_max
        self.z_c = cfg.z_c
        self.tau_obs = cfg.tau_obs
        self.two_stage = cfg.obs_order == 2
        self.tau_id = fid.tau_id
        self.tau_low = fid.tau_low
        self.T_id = fid.T_id
        self.T_noise = fid.T_noise
        self.p_id = fid.p_id
        self.s_gate = fid.s_gate
        self.gate_hold = fid.gate_hold
        self.visc_max = fid.visc_max
        self.coulomb_max = fid.coulomb_max
        self.centres = array("d", [float(c) for c in cfg.load_grid.centres[0]])
        self.width = float(cfg.load_grid.widths[0])
        self.n_L = len(self.centres)
        self.gain_h = -1.0          # the step size the cached gains are for (none yet)
        self.alpha = 0.0
        self.k_obs = 0.0
        self.theta_F = []
        self.theta_L = _zeros(self.n_L)
        self.xi_L = _zeros(self.n_L)
        self.logs = _zeros(self.n_L)
        # the state (reference keys), and the identification's result pending for advance
        self.lp = _zeros(2 * N_COEF)
        self.hp = _zeros((N_COEF + 1) * HP_ORDER)
        self.lf = _zeros(N_COEF + 1)
        self.c = _zeros(N_COEF)
        self.P = _zeros(N_COEF * N_COEF)
        self.sig = _zeros(2)
        self.g = _zeros(5)
        self.p_lp = _zeros(2 * N_COEF)
        self.p_hp = _zeros((N_COEF + 1) * HP_ORDER)
        self.p_lf = _zeros(N_COEF + 1)
        self.p_c = _zeros(N_COEF)
        self.p_P = _zeros(N_COEF * N_COEF)
        self.p_sig = _zeros(2)
        self.p_g = _zeros(5)
        self.x = _zeros(N_COEF + 1)
        self.xh = _zeros(N_COEF + 1)
        self.xl = _zeros(N_COEF + 1)
        self.v = _zeros(N_COEF)
        self.hold = 0.0
        self.p_hold = 0.0
        self.zeta = 0.0
        self.theta_prev = 0.0
        self.has_prev = 0.0
        self.obs_p = self.obs_k = self.obs_m = self.obs_a = 0.0
        self.id_p = self.id_m = 0.0
        # the held sample
        self.has_ident = False
        self.s_u = self.s_s = self.s_f_hat = self.s_u_unsat = self.s_zeta = self.s_theta = 0.0
        self.s_e = self.s_omega = self.s_q = self.s_q1 = self.s_f_F = self.s_T_L = self.s_y = self.s_y1 = 0.0

    # ------------------------------------------------------------------ state
    def load(self, state: dict) -> None:
        """Take a state of the reference's form (:func:`~.control_laws.afsmc_initial_state`)."""
        self.theta_F = [float(v) for v in state["theta_F"]]
        theta_L = state["theta_L"]
        if len(theta_L) != self.n_L:
            raise ValueError(f"IdentifiedKernel: theta_L has {len(theta_L)} weights, the load grid {self.n_L}")
        for i in range(self.n_L):
            self.theta_L[i] = float(theta_L[i])
        self.zeta = float(state["zeta"])
        self.theta_prev = float(state["theta_prev"])
        self.has_prev = float(state["has_prev"])
        self.obs_p = float(state["obs_p"])
        self.obs_k = float(state["obs_k"])
        self.obs_m = float(state["obs_m"])
        self.obs_a = float(state["obs_a"])
        self.id_p = float(state["id_p"])
        self.id_m = float(state["id_m"])
        for key, target in (("id_lp", self.lp), ("id_hp", self.hp), ("id_lf", self.lf), ("id_c", self.c),
                            ("id_P", self.P), ("id_sig", self.sig), ("id_g", self.g)):
            _fill(target, state[key], key)
        self.hold = float(state["id_hold"][0])
        self.gain_h = -1.0              # the loaded id_g stands until the next step recomputes it

    def dump(self) -> dict:
        """The state as :func:`~.control_laws.afsmc_advance` returns it (new lists)."""
        return {"theta_F": list(self.theta_F), "theta_L": list(self.theta_L), "zeta": self.zeta,
                "theta_prev": self.theta_prev, "has_prev": self.has_prev, "obs_p": self.obs_p,
                "obs_k": self.obs_k, "obs_m": self.obs_m, "obs_a": self.obs_a, "id_lp": list(self.lp),
                "id_hp": list(self.hp), "id_lf": list(self.lf), "id_c": list(self.c), "id_P": list(self.P),
                "id_sig": list(self.sig), "id_g": list(self.g), "id_hold": [self.hold], "id_p": self.id_p,
                "id_m": self.id_m}

    def dump_sample(self) -> dict:
        """The last sample as :func:`~.control_laws.afsmc_evaluate` returns it."""
        ident = None
        if self.has_ident:
            ident = {"id_lp": list(self.p_lp), "id_hp": list(self.p_hp), "id_lf": list(self.p_lf),
                     "id_c": list(self.p_c), "id_P": list(self.p_P), "id_sig": list(self.p_sig),
                     "id_g": list(self.p_g), "id_hold": [self.p_hold]}
        return {"u": self.s_u, "s": self.s_s, "f_hat": self.s_f_hat, "T_friction_hat": self.s_f_F / self.d,
                "T_load_hat": self.s_T_L, "u_unsat": self.s_u_unsat, "zeta": self.s_zeta,
                "theta": self.s_theta, "e": self.s_e, "omega": self.s_omega, "q": self.s_q, "q1": self.s_q1,
                "f_F": self.s_f_F, "xi_F": [], "xi_L": list(self.xi_L), "y": self.s_y, "y1": self.s_y1,
                "ident": ident}

    def load_sample(self, sample: dict) -> None:
        """Take a sample of :meth:`dump_sample`'s form back (an empty one: nothing held yet)."""
        if not sample:
            return
        self.s_u = float(sample["u"])
        self.s_s = float(sample["s"])
        self.s_f_hat = float(sample["f_hat"])
        self.s_u_unsat = float(sample["u_unsat"])
        self.s_zeta = float(sample["zeta"])
        self.s_theta = float(sample["theta"])
        self.s_e = float(sample["e"])
        self.s_omega = float(sample["omega"])
        self.s_q = float(sample["q"])
        self.s_q1 = float(sample["q1"])
        self.s_f_F = float(sample["f_F"])
        self.s_T_L = float(sample["T_load_hat"])
        self.s_y = float(sample["y"])
        self.s_y1 = float(sample["y1"])
        xi_L = sample["xi_L"]
        for i in range(self.n_L):
            self.xi_L[i] = float(xi_L[i])
        ident = sample["ident"]
        self.has_ident = ident is not None
        if ident is not None:
            for key, target in (("id_lp", self.p_lp), ("id_hp", self.p_hp), ("id_lf", self.p_lf),
                                ("id_c", self.p_c), ("id_P", self.p_P), ("id_sig", self.p_sig), ("id_g", self.p_g)):
                _fill(target, ident[key], key)
            self.p_hold = float(ident["id_hold"][0])

    # ------------------------------------------------------------------ evaluate
    def _identify(self, y: float, omega: float, zeta: float, theta: float, s: float) -> None:
        """:func:`~.friction_id.identify` of the current state into the pending lists."""
        n = N_COEF
        order = HP_ORDER
        a_obs = self.obs_a
        a_hp = self.g[0]
        a_lo = self.g[1]
        lam = self.g[2]
        a_sig = self.g[3]
        h = self.g[4]
        lp = self.p_lp
        hp = self.p_hp
        lf = self.p_lf
        c = self.p_c
        P = self.p_P
        sig = self.p_sig
        x = self.x
        xh = self.xh
        xl = self.xl
        for i in range(2 * n):
            lp[i] = self.lp[i]
        for i in range((n + 1) * order):
            hp[i] = self.hp[i]
        for i in range(n + 1):
            lf[i] = self.lf[i]
        for i in range(n):
            c[i] = self.c[i]
        for i in range(n * n):
            P[i] = self.P[i]
        sig[0] = self.sig[0]
        sig[1] = self.sig[1]
        for i in range(5):
            self.p_g[i] = self.g[i]
        for i in range(n):
            if i == 0:
                r = zeta
            elif i == 1:
                r = abs(omega) * zeta
            elif i == 2:
                r = omega
            else:
                r = theta
            lp[2 * i] = lp[2 * i] + a_obs * (r - lp[2 * i])
            lp[2 * i + 1] = lp[2 * i + 1] + a_obs * (lp[2 * i] - lp[2 * i + 1])
            x[i] = lp[2 * i + 1]
        x[n] = y
        for j in range(n + 1):
            v = x[j]
            for k in range(order):
                m = j * order + k
                hp[m] = hp[m] + a_hp * (v - hp[m])
                v = v - hp[m]
            xh[j] = v
            lf[j] = lf[j] + a_lo * (x[j] - lf[j])
            xl[j] = x[j] - lf[j]
        hold = self.hold
        if abs(s) < self.s_gate:
            hold = hold - h
        else:
            hold = self.gate_hold
        if hold <= 0.0 and abs(s) < self.s_gate:
            floor = SIGMA2_FLOOR
            for b in range(2):
                band = xh if b == 0 else xl
                e = band[n]
                for i in range(n):
                    e -= band[i] * c[i]
                s2 = e * e if sig[b] < 0.0 else sig[b] + a_sig * (e * e - sig[b])
                if s2 < floor:
                    s2 = floor
                sig[b] = s2
                self._rls(band, e, s2)
            trace = 0.0
            trace_factor = P_TRACE_FACTOR
            for i in range(n * n):
                P[i] = P[i] / lam
            for i in range(n):
                trace += P[i * n + i]
            limit = trace_factor * self.p_id
            if trace > limit:
                for i in range(n * n):
                    P[i] = P[i] * (limit / trace)
            for i in range(n):
                if not P[i * n + i] > 0.0:
                    for j in range(n * n):
                        P[j] = self.p_id if j % (n + 1) == 0 else 0.0
                    break
            # friction_id.project, with Python's min/max comparisons
            t = c[2] if c[2] < self.visc_max else self.visc_max
            c_v = t if t > 0.0 else 0.0
            t = c[0] if c[0] < self.coulomb_max else self.coulomb_max
            c[0] = t if t > 0.0 else 0.0
            t = c[1] if c[1] < 0.0 else 0.0
            c[1] = t if t > -c_v else -c_v
            c[2] = c_v
        self.p_hold = hold

    def _rls(self, phi, e: float, sigma2: float) -> None:
        """:func:`~.friction_id.rls_update` on the pending coefficients and covariance, in place."""
        n = N_COEF
        P = self.p_P
        c = self.p_c
        v = self.v
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += P[i * n + j] * phi[j]
            v[i] = acc
        den = sigma2
        for i in range(n):
            den += phi[i] * v[i]
        g = e / den
        for i in range(n):
            c[i] = c[i] + v[i] * g
        for i in range(n):
            for j in range(n):
                P[i * n + j] = P[i * n + j] - v[i] * v[j] / den

    def evaluate(self, theta_ref: float, omega_ref: float, alpha_ref: float, theta: float, omega: float) -> tuple:
        """The sample at ``t``: ``(u, s, f_hat, T_friction_hat, T_load_hat)`` (the state is kept)."""
        self.sample(theta_ref, omega_ref, alpha_ref, theta, omega)
        return self.s_u, self.s_s, self.s_f_hat, self.s_f_F / self.d, self.s_T_L

    def sample(self, theta_ref: float, omega_ref: float, alpha_ref: float, theta: float, omega: float) -> int:
        """:meth:`evaluate`, its sample left in the ``s_*`` attributes only (the form the
        FMU's C per-step path calls, :func:`fast_outputs`). Returns 0."""
        zeta = self.zeta
        q1 = q = y1 = y = 0.0
        has = self.has_prev != 0.0
        if has:
            displacement = theta - self.theta_prev          # bristle_update
            if displacement != 0.0:
                sg = 1.0 if displacement > 0.0 else -1.0
                zeta = sg + (zeta - sg) * math.exp(-abs(displacement) / self.z_c)
            q1 = q = self.obs_p - self.obs_k * omega
            if self.two_stage:
                q = self.obs_m + self.obs_a * (q1 - self.obs_m)
            y1 = y = self.id_p - self.obs_k * omega
            if self.two_stage:
                y = self.id_m + self.obs_a * (y1 - self.id_m)
        lam = self.lam                                      # sliding_variables
        e = theta - theta_ref
        de = omega - omega_ref
        s = de + lam * e
        alpha_r = alpha_ref - lam * de
        if has:
            self._identify(y, omega, zeta, theta, s)
            c = self.p_c
        else:
            c = self.c
        self.has_ident = has
        f_F = c[0] * zeta + c[1] * abs(omega) * zeta + c[2] * omega
        # the load rules' memberships of q (GaussianGrid.basis of one input) and f_L = theta_L' xi_L
        logs = self.logs
        xi = self.xi_L
        width = self.width
        top = 0.0
        for i in range(self.n_L):
            r = (q - self.centres[i]) / width
            logs[i] = -0.5 * r * r
            if i == 0 or logs[i] > top:
                top = logs[i]
        total = 0.0
        for i in range(self.n_L):
            xi[i] = math.exp(logs[i] - top)
            total += xi[i]
        f_L = 0.0
        for i in range(self.n_L):
            xi[i] = xi[i] / total
            f_L += self.theta_L[i] * xi[i]
        f_hat = f_F + f_L
        phi = self.phi                                      # switching_function
        if phi > 0.0:
            t = s / phi
            t = t if t < 1.0 else 1.0
            sw = t if t > -1.0 else -1.0
        else:
            sw = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        u_unsat = (self.a * omega + f_hat + alpha_r - self.K_d * s - self.w * sw) / self.b
        u = u_unsat
        u_max = self.u_max
        if u_max > 0.0:                                     # saturate
            t = u if u < u_max else u_max
            u = t if t > -u_max else -u_max
        self.s_u = u
        self.s_s = s
        self.s_f_hat = f_hat
        self.s_u_unsat = u_unsat
        self.s_zeta = zeta
        self.s_theta = theta
        self.s_e = e
        self.s_omega = omega
        self.s_q = q
        self.s_q1 = q1
        self.s_f_F = f_F
        self.s_T_L = f_L / self.d
        self.s_y = y
        self.s_y1 = y1
        if not (math.isfinite(u) and math.isfinite(s) and math.isfinite(f_hat) and math.isfinite(u_unsat)
                and math.isfinite(zeta) and math.isfinite(e) and math.isfinite(f_F) and math.isfinite(f_L)
                and math.isfinite(theta) and math.isfinite(q) and math.isfinite(y)):
            _check_finite("AFSMC", {k: v for k, v in self.dump_sample().items() if isinstance(v, float)})
        return 0

    # ------------------------------------------------------------------ advance
    def advance(self, h: float) -> None:
        """The state at ``t + h`` from the held sample (:func:`~.control_laws.afsmc_advance`)."""
        if h != self.gain_h:            # observer_update's and step_gains' gains, once per step size
            self.alpha = -math.expm1(-h / self.tau_obs)
            self.k_obs = self.alpha / h
            self.g[0] = -math.expm1(-h / self.tau_id)
            self.g[1] = -math.expm1(-h / self.tau_low)
            self.g[2] = math.exp(-h / self.T_id)
            self.g[3] = -math.expm1(-h / self.T_noise)
            self.g[4] = h
            self.gain_h = h
        alpha = self.alpha
        k = self.k_obs
        b = self.b
        a = self.a
        u = self.s_u
        omega = self.s_omega
        self.zeta = self.s_zeta
        self.theta_prev = self.s_theta
        self.has_prev = 1.0
        q1 = self.s_q1
        self.obs_p = q1 + alpha * (b * u - a * omega - self.s_f_F - q1) + k * omega
        self.obs_k = k
        self.obs_m = self.s_q
        self.obs_a = alpha
        y1 = self.s_y1
        self.id_p = y1 + alpha * (b * u - a * omega - 0.0 - y1) + k * omega
        self.id_m = self.s_y
        if self.has_ident:
            n = N_COEF
            order = HP_ORDER
            for i in range(2 * n):
                self.lp[i] = self.p_lp[i]
            for i in range((n + 1) * order):
                self.hp[i] = self.p_hp[i]
            for i in range(n + 1):
                self.lf[i] = self.p_lf[i]
            for i in range(n):
                self.c[i] = self.p_c[i]
            for i in range(n * n):
                self.P[i] = self.p_P[i]
            self.sig[0] = self.p_sig[0]
            self.sig[1] = self.p_sig[1]
            self.hold = self.p_hold


def fast_outputs(model, inputs, state, outputs) -> int:
    """The AFSMC FMU's outputs on its C per-step path (``cosim/shim/fast_path.h``).

    ``model``: the FMU's :class:`IdentifiedKernel`, which holds the whole state (``state`` is
    empty); ``inputs`` (theta_ref, omega_ref, alpha_ref, theta, omega) and ``outputs`` (u,
    s, f_hat, T_friction_hat, T_load_hat) are C arrays of doubles in the compiled twin (lists
    here): the sample of :meth:`IdentifiedKernel.evaluate`. Returns 0; raises what
    :meth:`~IdentifiedKernel.evaluate` raises, with ``outputs`` unchanged (the FMU then
    replays the call on its Python path, which reports it)."""
    k = model
    k.sample(inputs[0], inputs[1], inputs[2], inputs[3], inputs[4])
    outputs[0] = k.s_u
    outputs[1] = k.s_s
    outputs[2] = k.s_f_hat
    outputs[3] = k.s_f_F / k.d
    outputs[4] = k.s_T_L
    return 0


def fast_advance(model, inputs, state, outputs, h) -> int:
    """The AFSMC FMU's step over ``h`` [s] on its C per-step path: :meth:`IdentifiedKernel.advance`
    from the held sample; the outputs stay those sampled at ``t`` (held over the step). Returns 0."""
    k = model
    k.advance(h)
    return 0


__all__ = ["applies", "IdentifiedKernel", "fast_outputs", "fast_advance"]
