"""Every parameter default, pinned to where it is documented (docs/design.md, the paper,
docs/controller_design.md), and carried unchanged from the tables into the configs the
FMUs run with.

A default is a design decision: changing one must be a deliberate edit of this file and of
the document that justifies it, never a slip in a table. The values below are written out
by hand from the documents named beside them, not read from the tables.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from fmu_sources.servo.friction_id import FrictionIdConfig

from fmu_sources.servo import controller_parameters as cp
from fmu_sources.servo.controller_parameters import (AFSMC_PARAMETERS, PID_PARAMETERS, SMC_PARAMETERS,
                                                     afsmc_config, defaults_of, pid_config)
from fmu_sources.servo.plant_model import INITIAL_STATE_PARAMETERS, INTEGRATOR_PARAMETERS, PLANT_PARAMETERS, PlantParams

ROOT = Path(__file__).resolve().parents[1]

#: docs/design.md section 2, "Default plant parameters" (friction values from the paper).
PLANT_DOCUMENTED = dict(R=0.5, L=1e-4, K_m=1.0, K_b=1.0, J=1.0, beta=0.01, sigma0=260.0, sigma1=2.5,
                        sigma2=2.5, F_c=2.5, F_s=2.3, v_s=0.01)
#: The plant starts at rest; integrator settings of benchmarks/results/perf.md.
INITIAL_DOCUMENTED = dict(theta0=0.0, omega0=0.0, i_a0=0.0, z0=0.0)
INTEGRATOR_DOCUMENTED = dict(max_substep=2.5e-4, integrator=1.0)

# reduced model of the documented plant: a = (beta R + K_m K_b)/(J R), b = K_m/(J R), d = 1/J
A_DOC, B_DOC, D_DOC = (0.01 * 0.5 + 1.0) / 0.5, 1.0 / 0.5, 1.0

#: Sliding-mode part: the paper's K_d, lambda (docs/design.md section 3), no voltage limit.
SLIDING_DOCUMENTED = dict(K_d=10.0, **{"lambda": 20.0}, a=A_DOC, b=B_DOC, u_max=0.0)

#: AFSMC: paper w and eta; memberships, rates and the load observer of docs/design.md
#: section 3.2 and docs/controller_design.md (load rules on the observer output q, the
#: earlier theta rules kept for load_input = 0); z_c = F_c / sigma0; boundary layer phi = 4/3 w h (1 ms).
AFSMC_DOCUMENTED = dict(SLIDING_DOCUMENTED, w=1.5, phi=2e-3, eta=1e-4, d=D_DOC, friction_rate=0.1, load_input=1.0,
                        tau_obs=4.5e-3, obs_order=2.0, load_rate=0.0, sigma_mod=0.0,
                        theta_max=0.0, z_c=2.5 / 260.0, n_omega=7.0, omega_span=1.0, n_zeta=5.0,
                        n_theta=9.0, theta_span=0.06, n_q=17.0, q_span=40.0, mf_overlap=0.8,
                        # the identified friction part (docs/controller_design.md, "The split")
                        estimator=1.0, tau_id=0.015, T_id=20.0, tau_low=0.2, T_noise=0.5, p_id=30.0,
                        s_gate=0.01, visc_max=20.0, gate_hold=0.2, coulomb_max=20.0)

#: SMC: switching gain 20 >= 1.5 x the measured bound 12.6 of |f| (docs/controller_design.md), sgn(s).
SMC_DOCUMENTED = dict(SLIDING_DOCUMENTED, w=20.0, phi=0.0)

#: PID: triple pole at -80 rad/s, filter at 10 omega_0 (docs/controller_design.md), for b/(s(s+a)):
#: K_der = (3 w0 - a)/b, K_p = 3 w0^2/b, K_i = w0^3/b, T_f = 1/(N w0), T_t = sqrt(K_der/K_i).
_KDER, _KI = (240.0 - A_DOC) / B_DOC, 80.0 ** 3 / B_DOC
PID_DOCUMENTED = dict(K_p=3 * 6400.0 / B_DOC, K_i=_KI, K_der=_KDER, T_f=1.0 / 800.0,
                      T_t=math.sqrt(_KDER / _KI), u_max=0.0, k_ff=1.0, a=A_DOC, b=B_DOC)


@pytest.mark.parametrize("table, documented", [
    (PLANT_PARAMETERS, PLANT_DOCUMENTED), (INITIAL_STATE_PARAMETERS, INITIAL_DOCUMENTED),
    (INTEGRATOR_PARAMETERS, INTEGRATOR_DOCUMENTED), (AFSMC_PARAMETERS, AFSMC_DOCUMENTED),
    (SMC_PARAMETERS, SMC_DOCUMENTED), (PID_PARAMETERS, PID_DOCUMENTED),
], ids=["plant", "initial", "integrator", "afsmc", "smc", "pid"])
def test_table_defaults_are_the_documented_ones(table, documented):
    got = defaults_of(table)
    assert set(got) == set(documented)
    for name, value in documented.items():
        assert got[name] == pytest.approx(value, rel=1e-12, abs=0.0), name
        assert table_entry(table, name).check(value) is None, name  # the default is in its own range


def table_entry(table, name):
    return next(p for p in table if p.name == name)


def test_plant_dataclass_defaults_equal_the_table():
    assert PlantParams() == PlantParams.from_mapping(PLANT_DOCUMENTED)


def test_configs_carry_the_table_values():
    """afsmc_config / pid_config from the defaults: every documented value reaches the law."""
    cfg = afsmc_config(defaults_of(AFSMC_PARAMETERS))
    v = AFSMC_DOCUMENTED
    assert (cfg.K_d, cfg.w, cfg.lam, cfg.eta, cfg.a, cfg.b, cfg.d) == pytest.approx(
        (v["K_d"], v["w"], v["lambda"], v["eta"], v["a"], v["b"], v["d"]))
    assert (cfg.friction_rate, cfg.z_c, cfg.phi, cfg.sigma_mod, cfg.theta_max, cfg.u_max) == pytest.approx(
        (0.1, 2.5 / 260.0, 2e-3, 0.0, 0.0, 0.0))
    assert (cfg.load_input, cfg.tau_obs, cfg.obs_order, cfg.load_rate) == pytest.approx((1, 4.5e-3, 2, 0.0))
    assert cfg.adaptive and cfg.friction_odd and cfg.estimator == 1
    fid = cfg.friction_id
    assert (fid.tau_id, fid.T_id, fid.tau_low, fid.T_noise, fid.p_id, fid.s_gate, fid.visc_max,
            fid.gate_hold, fid.coulomb_max) == pytest.approx(
        tuple(v[k] for k in ("tau_id", "T_id", "tau_low", "T_noise", "p_id", "s_gate", "visc_max", "gate_hold",
                                 "coulomb_max")))
    assert FrictionIdConfig() == fid       # the dataclass defaults are the table's
    assert afsmc_config({**defaults_of(AFSMC_PARAMETERS), "estimator": 0.0}).estimator == 0
    assert cfg.friction_grid.shape == (7, 5) and cfg.load_grid.shape == (17,)
    assert cfg.friction_grid.centres[0][0] == -1.0 and cfg.friction_grid.centres[0][-1] == 1.0
    assert cfg.friction_grid.centres[1].tolist() == [-1.0, -0.5, 0.0, 0.5, 1.0]
    assert cfg.load_grid.centres[0][0] == pytest.approx(-40.0) and cfg.load_grid.centres[0][-1] == pytest.approx(40.0)
    # width = overlap x spacing
    assert cfg.friction_grid.widths == pytest.approx((0.8 * 2.0 / 6, 0.8 * 0.5))
    assert cfg.load_grid.widths == pytest.approx((0.8 * 80.0 / 16,))
    earlier = afsmc_config({**defaults_of(AFSMC_PARAMETERS), "load_input": 0.0})   # load rules on theta
    assert earlier.load_grid.shape == (9,) and earlier.load_grid.centres[0][-1] == pytest.approx(0.06)
    assert earlier.load_grid.widths == pytest.approx((0.8 * 0.12 / 8,))
    smc = afsmc_config(defaults_of(SMC_PARAMETERS), adaptive=False)
    assert smc.w == 20.0 and not smc.adaptive and smc.friction_grid.size == 1
    pid = pid_config(defaults_of(PID_PARAMETERS))
    assert (pid.K_p, pid.K_i, pid.K_der, pid.T_f, pid.T_t, pid.k_ff) == pytest.approx(
        tuple(PID_DOCUMENTED[k] for k in ("K_p", "K_i", "K_der", "T_f", "T_t", "k_ff")))


def test_measured_choices_match_the_design_document():
    """The measured defaults stated in docs/controller_design.md are the tables' values."""
    text = (ROOT / "docs" / "controller_design.md").read_text()
    rate = re.search(r"friction_rate = ([0-9.]+)", text)
    assert rate and float(rate.group(1)) == defaults_of(AFSMC_PARAMETERS)["friction_rate"]
    assert cp.SMC_W_DEFAULT >= cp.SMC_MARGIN * cp.F_BOUND_MEASURED
    assert (cp.PID_OMEGA_0, cp.PID_N) == (80.0, 10.0)


def test_relation_problems():
    assert cp.relation_problems({"b": 0.0}) == [
        "parameter b = 0 rad/(V.s2) is out of range; allowed range: b != 0 (u = .../b)"]
    assert cp.relation_problems({"b": 2.0}) == [] and cp.relation_problems({}) == []


def test_parameter_range_text_and_check_by_hand():
    """Every form of range: both bounds exclusive, upper only, none; the messages word for word."""
    from fmu_sources.servo.parameters import Parameter
    open_ = Parameter("x", "", 0.5, "d", low=0.0, high=1.0, low_inclusive=False, high_inclusive=False)
    assert open_.range_text() == "0 < x < 1"
    assert open_.check(0.5) is None and open_.check(1.0) is not None and open_.check(0.0) is not None
    assert open_.check(1.5) == "parameter x = 1.5 is out of range; allowed range: 0 < x < 1"
    upper = Parameter("y", "V", 1.0, "d", high=5.0)
    assert upper.range_text() == "y <= 5" and upper.check(5.0) is None
    assert upper.check(6.0) == "parameter y = 6 V is out of range; allowed range: y <= 5"
    strict = Parameter("y", "V", 1.0, "d", high=5.0, high_inclusive=False)
    assert strict.range_text() == "y < 5" and strict.check(5.0) is not None and strict.check(4.9) is None
    assert Parameter("w", "1", 0.0, "d").range_text() == "w finite"
    assert Parameter("w", "1", 0.0, "d").check(math.inf) == "parameter w = inf 1 is out of range; allowed range: w finite"
    assert Parameter("w", "1", 0.0, "d").check("abc") == "parameter w = 'abc' is not a number; allowed range: w finite"
    closed = Parameter("n", "1", 1.0, "d", low=1.0, high=3.0)
    assert closed.range_text() == "1 <= n <= 3" and closed.check(3.0) is None and closed.check(1.0) is None
    assert (closed.xml_min, closed.xml_max) == (1.0, 3.0)


def test_parameter_factories_and_port_tables():
    """positive / nonnegative / finite / counts build the ranges their names say; the controllers'
    five outputs with their units, and the baselines' 'always 0' note."""
    from fmu_sources.servo.parameters import Parameter, finite, nonnegative, positive
    assert positive("a", "m", 2.0, "d", source="paper") == Parameter(
        "a", "m", 2.0, "d", low=0.0, low_inclusive=False, source="paper")
    assert positive("a", "m", 2.0, "d").source == "chosen"
    assert nonnegative("b", "s", 0.0, "d", source="paper") == Parameter("b", "s", 0.0, "d", low=0.0, source="paper")
    assert nonnegative("b", "s", 0.0, "d").source == "chosen"
    assert finite("c", "rad", -1.0, "d", source="paper") == Parameter("c", "rad", -1.0, "d", source="paper")
    assert finite("c", "rad", -1.0, "d").source == "chosen"
    assert cp._count("n", 7, 15, "rules") == Parameter("n", "1", 7.0, "rules (integer)", low=1.0, high=15.0,
                                                       integer=True)
    ports = cp.controller_outputs(estimates=True)
    assert [(p.name, p.unit) for p in ports] == [("u", "V"), ("s", "rad/s"), ("f_hat", "rad/s2"),
                                                 ("T_friction_hat", "N.m"), ("T_load_hat", "N.m")]
    assert ports[0].description == "armature voltage command, held over the step"
    assert ports[1].description == "sliding variable s = de + lambda e"
    assert ports[2].description == "estimate of the lumped term f = c T_load + d T_friction"
    assert ports[3].description == "friction part of the fuzzy compensation, in torque"
    assert ports[4].description == "load part of the fuzzy compensation, in torque"
    base = cp.controller_outputs(estimates=False, s_text="for comparison")
    assert base[1].description == "for comparison"
    note = " (always 0: this controller has no estimator)"
    assert [p.description for p in base[2:]] == [p.description + note for p in ports[2:]]
    assert all(p.start == 0.0 and p.depends_on is None for p in ports + base)
    assert cp.boundary_layer(0.25, "why") == Parameter(
        "phi", "rad/s", 0.25, "boundary layer: sw(s) = sat(s/phi); 0 = sgn(s) as in the paper; why", low=0.0)
    # the AFSMC's layer is 4/3 of w h at the paper's w and the 1 ms sample time; SMC keeps sgn(s)
    afsmc_phi = {p.name: p for p in AFSMC_PARAMETERS}["phi"]
    assert afsmc_phi.default == pytest.approx(4.0 / 3.0 * 1.5 * 1e-3) and afsmc_phi.source == "chosen"
    assert {p.name: p for p in SMC_PARAMETERS}["phi"].default == 0.0


def test_afsmc_config_carries_every_value():
    """Non-default values for every AFSMC parameter reach the config (none falls back to a default)."""
    v = dict(defaults_of(AFSMC_PARAMETERS), K_d=7.0, w=0.8, a=1.5, b=3.0, phi=0.05, u_max=12.0, d=0.5,
             eta=2e-4, friction_rate=0.5, sigma_mod=0.1, theta_max=50.0, z_c=0.02, n_omega=5.0,
             omega_span=0.3, n_zeta=3.0, n_theta=7.0, theta_span=0.1, mf_overlap=0.6, load_input=0.0,
             tau_obs=0.007, obs_order=1.0, load_rate=0.2, **{"lambda": 15.0})
    cfg = afsmc_config(v)
    assert (cfg.K_d, cfg.w, cfg.lam, cfg.a, cfg.b, cfg.phi, cfg.u_max, cfg.d, cfg.eta, cfg.friction_rate,
            cfg.sigma_mod, cfg.theta_max, cfg.z_c) == (7.0, 0.8, 15.0, 1.5, 3.0, 0.05, 12.0, 0.5, 2e-4, 0.5,
                                                       0.1, 50.0, 0.02)
    assert (cfg.load_input, cfg.tau_obs, cfg.obs_order, cfg.load_rate) == (0, 0.007, 1, 0.2)
    # the observer input: n_q memberships on [-q_span, q_span]
    q_cfg = afsmc_config(dict(v, load_input=1.0, n_q=5.0, q_span=20.0))
    assert q_cfg.load_grid.centres[0].tolist() == pytest.approx([-20.0, -10.0, 0.0, 10.0, 20.0])
    assert cfg.adaptive and cfg.friction_odd and cfg.estimator == 1
    fid = cfg.friction_id
    assert (fid.tau_id, fid.T_id, fid.tau_low, fid.T_noise, fid.p_id, fid.s_gate, fid.visc_max,
            fid.gate_hold, fid.coulomb_max) == pytest.approx(
        tuple(v[k] for k in ("tau_id", "T_id", "tau_low", "T_noise", "p_id", "s_gate", "visc_max", "gate_hold",
                                 "coulomb_max")))
    assert FrictionIdConfig() == fid       # the dataclass defaults are the table's
    assert afsmc_config({**defaults_of(AFSMC_PARAMETERS), "estimator": 0.0}).estimator == 0
    assert cfg.friction_grid.shape == (5, 3) and cfg.load_grid.shape == (7,)
    assert cfg.friction_grid.centres[0].tolist() == pytest.approx([-0.3, -0.15, 0.0, 0.15, 0.3])
    assert cfg.friction_grid.centres[1].tolist() == [-1.0, 0.0, 1.0]
    assert cfg.load_grid.centres[0][0] == pytest.approx(-0.1) and cfg.load_grid.centres[0][-1] == pytest.approx(0.1)
    assert cfg.friction_grid.widths == pytest.approx((0.6 * 0.15, 0.6 * 1.0))
    assert cfg.load_grid.widths == pytest.approx((0.6 * 0.2 / 6,))
    smc = afsmc_config(dict(defaults_of(SMC_PARAMETERS), phi=0.02, u_max=3.0), adaptive=False)
    assert (smc.phi, smc.u_max, smc.adaptive) == (0.02, 3.0, False)
