"""Parameter and port tables of the controllers (AFSMC, SMC, PID): the one source of truth.

The FMU scripts register their variables from these tables, the range checks come from
them and the documentation is rendered from them. Model coefficients ``a``, ``b``, ``d``
default to the values implied by the plant's defaults
(:meth:`~.plant_model.PlantParams.reduced_coefficients`), so they are defined once.

Values marked "measured" are design choices justified by ``benchmarks/controller_design.py``
(numbers in docs/controller_design.md).
"""
from __future__ import annotations


from .control_laws import ESTIMATOR_IDENTIFIED, LOAD_OBSERVER, AfsmcConfig, PidConfig, pid_tuning
from .friction_id import FrictionIdConfig
from .fmi_slave import Port
from .fuzzy import GaussianGrid
from .parameters import Parameter, finite, nonnegative, positive
from .plant_model import PlantParams

_PLANT = PlantParams()
A_DEFAULT, B_DEFAULT, C_DEFAULT, D_DEFAULT = _PLANT.reduced_coefficients()
#: Presliding displacement implied by the plant defaults, F_c / sigma0 [rad].
Z_C_DEFAULT = _PLANT.F_c / _PLANT.sigma0
#: Smallest half-range of a membership grid and smallest overlap: below them the Gaussians'
#: ((x - c) / width)^2 overflows for ordinary inputs and every membership becomes nan.
SPAN_MIN = 1e-6
OVERLAP_MIN = 1e-3

#: Measured bound of |f| = |c T_load + d T_friction| on the paper scenario [rad/s2]
#: (benchmarks/controller_design.py, "smc" section: 12.6) and the margin applied to it.
F_BOUND_MEASURED = 12.6
SMC_MARGIN = 1.5
SMC_W_DEFAULT = 20.0  # >= SMC_MARGIN * F_BOUND_MEASURED = 18.9, rounded up

#: PID tuning: triple closed-loop pole at -PID_OMEGA_0, derivative filter at N omega_0.
PID_OMEGA_0 = 80.0
PID_N = 10.0
_PID = pid_tuning(A_DEFAULT, B_DEFAULT, PID_OMEGA_0, PID_N)

_MODEL = "value implied by the plant defaults (PlantParams().reduced_coefficients())"

CONTROLLER_INPUTS = (
    Port("theta_ref", "rad", "reference shaft angle"),
    Port("omega_ref", "rad/s", "reference angular velocity (derivative of theta_ref)"),
    Port("alpha_ref", "rad/s2", "reference angular acceleration (derivative of omega_ref)"),
    Port("theta", "rad", "measured shaft angle"),
    Port("omega", "rad/s", "measured shaft angular velocity"),
)


def controller_outputs(estimates: bool, s_text: str = "sliding variable s = de + lambda e") -> tuple:
    """The five outputs of every controller (all depend directly on the inputs)."""
    tail = "" if estimates else " (always 0: this controller has no estimator)"
    return (
        Port("u", "V", "armature voltage command, held over the step"),
        Port("s", "rad/s", s_text),
        Port("f_hat", "rad/s2", "estimate of the lumped term f = c T_load + d T_friction" + tail),
        Port("T_friction_hat", "N.m", "friction part of the fuzzy compensation, in torque" + tail),
        Port("T_load_hat", "N.m", "load part of the fuzzy compensation, in torque" + tail),
    )


def _count(name, default, high, description) -> Parameter:
    return Parameter(name, "1", float(default), description + " (integer)", low=1.0, high=float(high), integer=True)


SLIDING_PARAMETERS = (
    positive("K_d", "1/s", 10.0, "reaching-law gain: ds/dt = -K_d s - w sw(s)", source="paper"),
    positive("lambda", "1/s", 20.0, "sliding-surface slope: s = de + lambda e", source="paper"),
    finite("a", "1/s", A_DEFAULT, "reduced model: domega/dt = -a omega + b u - f; " + _MODEL),
    finite("b", "rad/(V.s2)", B_DEFAULT, "reduced model input gain (must be nonzero); " + _MODEL),
)
VOLTAGE_LIMIT = nonnegative("u_max", "V", 0.0, "voltage limit |u| <= u_max; 0 = off")

#: AFSMC boundary layer [rad/s], 4/3 of w h at the paper's w = 1.5 rad/s2 and the default 1 ms
#: sample time. A sampled sgn(s) cannot hold |s| below about w h: inside that band s changes sign
#: every sample and u flips by 2 w / b. sat(s/phi) equals sgn(s) outside the layer; inside, the
#: switching term is the linear gain w / phi, which per sample multiplies s by 1 - w h / phi = 0.25,
#: and stays stable with a one-sample measurement delay (z^2 - z + w h / phi = 0: |z| = 0.87; at
#: phi = w h the roots would be on the unit circle). Larger layers speed up the friction weights'
#: drift (docs/controller_design.md).
AFSMC_PHI_DEFAULT = 2e-3


def boundary_layer(default: float, why: str) -> Parameter:
    """The boundary-layer width ``phi`` of the switching function sw(s) [rad/s]."""
    return nonnegative("phi", "rad/s", default, "boundary layer: sw(s) = sat(s/phi); 0 = sgn(s) as in the paper; "
                       + why)

AFSMC_PARAMETERS = SLIDING_PARAMETERS[:1] + (
    nonnegative("w", "rad/s2", 1.5, "switching gain of the reaching law", source="paper"),
) + SLIDING_PARAMETERS[1:] + (
    boundary_layer(AFSMC_PHI_DEFAULT, "default 4/3 w h at the paper's w and the 1 ms sample time (measured "
                   "choice: no sample-to-sample chattering, same worst-case tracking, stable with a one-sample "
                   "delay)"),
    VOLTAGE_LIMIT,
    positive("d", "1/(kg.m2)", D_DEFAULT, "reduced model: f = c T_load + d T_friction with c = d = 1/J; "
             "converts the fuzzy parts to N.m; " + _MODEL),
    positive("eta", "s2", 1e-4, "learning rate of the adaptive law dtheta/dt = -(1/eta) s xi (load rules; "
             "friction rules with estimator = 0)", source="paper"),
    Parameter("estimator", "1", 1.0, "friction part: 1 = LuGre-structured f_F = c_c zeta + c_s |omega| zeta + "
              "c_v omega identified from the reduced model's residual (default; the split of friction and load "
              "converges and stays), 0 = the fuzzy friction rules of (omega, zeta) adapted by the paper's law "
              "dtheta/dt = -(1/eta_F) s xi alone (the earlier default)", low=0.0, high=1.0, integer=True),
    positive("tau_id", "s", 0.015, "estimator = 1: time constant of each of the 3 high-pass stages that "
             "separate the friction's reversals from the load (corner about 10 Hz; measured choice)"),
    positive("T_id", "s", 20.0, "estimator = 1: memory (forgetting time) of the least squares of the "
             "coefficients (c_c, c_s, c_v and the position-load coefficient k_theta)"),
    positive("tau_low", "s", 0.2, "estimator = 1: time constant of the one high-pass stage of the low band "
             "(drops constant loads; measured choice)"),
    positive("T_noise", "s", 0.5, "estimator = 1: memory of each band's residual variance, whose inverse "
             "weights the band's update (measured choice)"),
    positive("p_id", "1", 30.0, "estimator = 1: initial covariance of each coefficient (trace bound "
             "10 p_id; a prior spread of about 5.5 rad/s2 around zero, the scale of d F_c and d (sigma1 + "
             "sigma2); measured choice)"),
    positive("s_gate", "rad/s", 0.01, "estimator = 1: the coefficients adapt only while |s| < s_gate (not in "
             "the transient of a load step or of the start)"),
    nonnegative("visc_max", "1/s", 20.0, "estimator = 1: projection 0 <= c_v <= visc_max of the viscous "
                "coefficient (and -c_v <= c_s <= 0: LuGre's signs)"),
    nonnegative("coulomb_max", "rad/s2", 20.0, "estimator = 1: projection 0 <= c_c <= coulomb_max of the Coulomb "
                "coefficient (8 x the nominal d F_c)"),
    nonnegative("gate_hold", "s", 0.2, "estimator = 1: after |s| was above s_gate the coefficients wait this long "
                "before they adapt again (the high band's response to a load step dies out; measured choice)"),
    Parameter("friction_rate", "1", 0.1, "estimator = 0: adaptation gain of the friction rules relative to 1/eta: "
              "eta_F = eta / friction_rate (1 = the paper's uniform eta; measured choice)", low=0.0, high=10.0,
              low_inclusive=False),
    Parameter("load_input", "1", 1.0, "input of the load rules: 1 = load observer q (default; follows any load), "
              "0 = shaft angle theta (earlier design, exact only where the load is a function of position; "
              "use with load_rate = 1, friction_rate = 0.3, omega_span = 0.4)", low=0.0, high=1.0, integer=True),
    positive("tau_obs", "s", 0.0045, "time constant of each stage of the load observer "
             "tau_obs dq1/dt + q1 = b u - a omega - f_F - domega/dt, tau_obs dq/dt + q = q1 (load_input = 1; "
             "measured choice)"),
    Parameter("obs_order", "1", 2.0, "stages of the load observer: 1 (q = q1) or 2 (default; less noise from the "
              "measured omega at the same lag budget; measured choice)", low=1.0, high=2.0, integer=True),
    Parameter("load_rate", "1", 0.0, "adaptation gain of the load rules relative to 1/eta: eta_L = eta / load_rate; "
              "0 = consequents fixed at their start values (identity map of q for load_input = 1; measured choice)",
              low=0.0, high=10.0),
    nonnegative("sigma_mod", "1/s", 0.0, "sigma-modification (leakage) of the adaptive law; 0 = off (the paper's "
                "law); 0.01 keeps the friction weights from drifting on long runs (docs/controller_design.md)"),
    nonnegative("theta_max", "rad/s2", 0.0, "projection bound |theta_i| <= theta_max of every rule consequent; 0 = off"),
    positive("z_c", "rad", Z_C_DEFAULT, "presliding displacement of the internal bristle state "
             "dzeta/dtheta = (1 - sgn(dtheta) zeta)/z_c; default F_c/sigma0 of the plant defaults"),
    _count("n_omega", 7, 15, "friction rules: memberships of omega, evenly spaced on [-omega_span, omega_span]"),
    Parameter("omega_span", "rad/s", 1.0, "friction rules: half-range of the omega memberships", low=SPAN_MIN),
    _count("n_zeta", 5, 15, "friction rules: memberships of the bristle state zeta, evenly spaced on [-1, 1]"),
    _count("n_theta", 9, 25, "load rules (load_input = 0): memberships of theta, evenly spaced on "
           "[-theta_span, theta_span]"),
    Parameter("theta_span", "rad", 0.06, "load rules (load_input = 0): half-range of the theta memberships",
              low=SPAN_MIN),
    _count("n_q", 17, 41, "load rules (load_input = 1): memberships of the observer output q, evenly spaced on "
           "[-q_span, q_span]"),
    Parameter("q_span", "rad/s2", 40.0, "load rules (load_input = 1): half-range of the q memberships; the load "
              "part saturates beyond it", low=SPAN_MIN),
    Parameter("mf_overlap", "1", 0.8, "Gaussian width of every membership / spacing of the centres",
              low=OVERLAP_MIN),
)

SMC_PARAMETERS = SLIDING_PARAMETERS[:1] + (
    nonnegative("w", "rad/s2", SMC_W_DEFAULT,
                f"switching gain; default >= {SMC_MARGIN:g} x the measured bound {F_BOUND_MEASURED:g} of |f| "
                "on the paper scenario, rounded up (measured choice)"),
) + SLIDING_PARAMETERS[1:] + (
    boundary_layer(0.0, "default 0: classical SMC (at its w a layer of 2e-3 rad/s is crossed within one sample "
                   "and changes its TV by about 2 %)"),
    VOLTAGE_LIMIT,
)

PID_PARAMETERS = (
    nonnegative("K_p", "V/rad", _PID["K_p"], f"proportional gain (triple pole at -{PID_OMEGA_0:g} rad/s)"),
    nonnegative("K_i", "V/(rad.s)", _PID["K_i"], "integral gain"),
    nonnegative("K_der", "V.s/rad", _PID["K_der"], "derivative gain, acting on the measured velocity error"),
    positive("T_f", "s", _PID["T_f"], f"derivative filter time constant (1/({PID_N:g} omega_0))"),
    positive("T_t", "s", _PID["T_t"], "anti-windup back-calculation time constant (sqrt(T_i T_d))"),
    nonnegative("u_max", "V", 0.0, "voltage limit |u| <= u_max, with anti-windup; 0 = off"),
    Parameter("k_ff", "1", 1.0, "reference feedforward gain: u_ff = k_ff (alpha_ref + a omega_ref)/b; 0 = off",
              low=0.0, high=1.0),
    finite("a", "1/s", A_DEFAULT, "reduced model coefficient used by the feedforward; " + _MODEL),
    finite("b", "rad/(V.s2)", B_DEFAULT, "reduced model input gain used by the feedforward (nonzero); " + _MODEL),
)

def relation_problems(values: dict) -> list:
    """Checks that a single range cannot express; returns messages."""
    problems = []
    if "b" in values and values["b"] == 0.0:
        problems.append("parameter b = 0 rad/(V.s2) is out of range; allowed range: b != 0 (u = .../b)")
    return problems


#: the AFSMC parameters that configure :class:`~.friction_id.FrictionIdConfig` (same names)
FRICTION_ID_PARAMETERS = ("tau_id", "T_id", "tau_low", "T_noise", "p_id", "s_gate", "visc_max", "gate_hold",
                          "coulomb_max")


def afsmc_config(values: dict, adaptive: bool = True) -> AfsmcConfig:
    """:class:`AfsmcConfig` from a parameter mapping (the FMU's values, or defaults)."""
    v = dict(values)
    if adaptive:
        ov = v["mf_overlap"]
        friction = GaussianGrid.uniform([(-v["omega_span"], v["omega_span"]), (-1.0, 1.0)],
                                        [int(v["n_omega"]), int(v["n_zeta"])], ov)
        if int(v["load_input"]) == LOAD_OBSERVER:
            load = GaussianGrid.uniform([(-v["q_span"], v["q_span"])], [int(v["n_q"])], ov)
        else:
            load = GaussianGrid.uniform([(-v["theta_span"], v["theta_span"])], [int(v["n_theta"])], ov)
    else:
        friction = load = GaussianGrid((), ())
    return AfsmcConfig(K_d=v["K_d"], w=v["w"], lam=v["lambda"], eta=v.get("eta", 1.0), a=v["a"], b=v["b"],
                       d=v.get("d", 1.0), friction_grid=friction, load_grid=load,
                       z_c=v.get("z_c", 1.0), friction_odd=True,
                       friction_rate=v.get("friction_rate", 1.0),
                       load_input=int(v.get("load_input", LOAD_OBSERVER)), tau_obs=v.get("tau_obs", 0.0045),
                       obs_order=int(v.get("obs_order", 2)),
                       load_rate=v.get("load_rate", 0.0), phi=v["phi"],
                       sigma_mod=v.get("sigma_mod", 0.0), theta_max=v.get("theta_max", 0.0),
                       u_max=v["u_max"], adaptive=adaptive,
                       estimator=int(v.get("estimator", ESTIMATOR_IDENTIFIED)),
                       friction_id=FrictionIdConfig(**{k: float(v[k]) for k in FRICTION_ID_PARAMETERS if k in v}))


def pid_config(values: dict) -> PidConfig:
    """:class:`PidConfig` from a parameter mapping."""
    return PidConfig(**{k: float(values[k]) for k in ("K_p", "K_i", "K_der", "T_f", "T_t", "u_max",
                                                      "k_ff", "a", "b")})


def defaults_of(table) -> dict:
    """Parameter name -> default value."""
    return {p.name: p.default for p in table}
