"""ServoSlave's whole-vector get_real / set_real (fmu_sources/servo/fmi_slave.py).

The fast path (the whole input or output vector, or any subset of the outputs, served
from the ``in_values`` / ``out_values`` lists) must give exactly what pythonfmu's
per-variable getters and setters give, for every built-in model, in any order and
subset a master may ask for; anything else (parameters, mixed requests) keeps the
per-variable semantics, including the refusal of a fixed parameter after initialisation.
"""
from __future__ import annotations

import importlib
import math

import pytest
from pythonfmu import Fmi2Slave

MODELS = ["DCMotor", "AFSMC", "SMC", "PID", "Sensor", "SineSignal", "StepSignal", "RampSignal",
          "ConstantSignal", "TableSignal"]


def make(model):
    cls = getattr(importlib.import_module(f"fmu_sources.{model}"), model)
    return cls(instance_name="x")


def refs(slave, names):
    by_name = {v.name: vr for vr, v in slave.vars.items()}
    return [by_name[n] for n in names]


def per_variable(slave, vrs):
    """pythonfmu's own get_real (one getter call per variable)."""
    return Fmi2Slave.get_real(slave, vrs)


def drive(slave, steps, inputs):
    """Initialise, then step with inputs set as one vector; yield after each step."""
    slave.setup_experiment(0.0, None, None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    assert slave.failure is None
    in_vrs = refs(slave, [p.name for p in slave.INPUTS])
    for k in range(steps):
        if in_vrs:
            slave.set_real(in_vrs, inputs(k))
        yield k
        assert slave.do_step(k * 1e-3, 1e-3), slave.failure
        yield k


def inputs_for(slave):
    n = len(slave.INPUTS)
    return lambda k: [0.01 * (i + 1) * math.sin(0.3 * k + i) for i in range(n)]


@pytest.mark.parametrize("model", MODELS)
def test_vector_reads_equal_per_variable_reads(model):
    slave = make(model)
    outs = [p.name for p in slave.OUTPUTS]
    all_vrs = refs(slave, outs)
    subset = all_vrs[::-2]                      # reversed, every other one
    seen = set()
    for k in drive(slave, 30, inputs_for(slave)):
        fast = slave.get_real(all_vrs)
        assert fast == per_variable(slave, all_vrs)
        assert fast == [getattr(slave, n) for n in outs]
        assert slave.get_real(subset) == per_variable(slave, subset)
        assert slave.get_real([]) == []
        seen.add(tuple(fast))
        fast.append(1.0)                        # the caller's list is its own
        assert len(slave.get_real(all_vrs)) == len(outs)
    if slave.INPUTS:
        assert len(seen) > 10                   # the outputs really moved


@pytest.mark.parametrize("model", ["DCMotor", "AFSMC", "PID", "Sensor"])
def test_vector_set_equals_per_variable_set(model):
    """Two instances stepped with the same inputs, set as one vector into one and one
    variable at a time through pythonfmu's setters into the other: same outputs, same state."""
    a, b = make(model), make(model)
    for s in (a, b):
        s.setup_experiment(0.0, None, None)
        s.enter_initialization_mode()
        s.exit_initialization_mode()
    in_vrs = refs(a, [p.name for p in a.INPUTS])
    out_vrs = refs(a, [p.name for p in a.OUTPUTS])
    values = inputs_for(a)
    for k in range(30):
        a.set_real(in_vrs, values(k))
        for vr, v in zip(in_vrs, values(k)):
            Fmi2Slave.set_real(b, [vr], [v])
        assert a.in_values == b.in_values == values(k)
        assert a.get_real(out_vrs) == per_variable(b, out_vrs)
        assert a.do_step(k * 1e-3, 1e-3) and b.do_step(k * 1e-3, 1e-3)
        assert a.get_real(out_vrs) == per_variable(b, out_vrs)
        assert a.state == b.state


def test_input_set_refreshes_feedthrough_output():
    """A vector set makes the next vector read recompute the outputs (the controller's u
    depends on its inputs directly)."""
    slave = make("AFSMC")
    list(zip(range(1), drive(slave, 1, inputs_for(slave))))
    in_vrs = refs(slave, [p.name for p in slave.INPUTS])
    u_vr = refs(slave, ["u"])
    slave.set_real(in_vrs, [0.0, 0.0, 0.0, 0.0, 0.0])
    u0 = slave.get_real(u_vr)[0]
    slave.set_real(in_vrs, [0.05, 0.0, 0.0, 0.0, 0.0])
    u1 = slave.get_real(u_vr)[0]
    assert u1 != u0 and u1 > 0.0


def test_parameters_keep_their_semantics():
    """Parameters (and mixed requests) go through the per-variable path: readable, and
    refused with an error after initialisation even if listed with inputs."""
    slave = make("DCMotor")
    r_vr, u_vr = refs(slave, ["R"])[0], refs(slave, ["u"])[0]
    assert slave.get_real([r_vr]) == [slave.R]
    assert slave.get_real([u_vr, r_vr]) == [slave.u, slave.R]
    slave.setup_experiment(0.0, None, None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    old = slave.R
    slave.set_real([u_vr, r_vr], [1.0, 2.0 * old])
    assert slave.u == 1.0 and slave.R == old
    assert any("parameter R is fixed" in str(m.msg) for m in slave.log_queue)


def test_fmu_state_roundtrip_through_the_lists():
    """get/set FMU state sees the values held in in_values / out_values."""
    slave = make("DCMotor")
    gen = drive(slave, 10, inputs_for(slave))
    for _ in gen:
        pass
    out_vrs = refs(slave, [p.name for p in slave.OUTPUTS])
    snap = slave._get_fmu_state()
    before = slave.get_real(out_vrs)
    inputs = list(slave.in_values)
    slave.set_real(refs(slave, ["u", "T_load"]), [3.0, -2.0])
    assert slave.do_step(slave.time, 1e-3)
    assert slave.get_real(out_vrs) != before
    slave._set_fmu_state(snap)
    assert slave.in_values == inputs
    assert slave.get_real(out_vrs) == before


def test_plant_with_algebraic_current_refreshes_on_input_set():
    """L = 0: i_a = (u - K_b omega) / R follows a vector set of u at once (the plant marks
    its outputs for recomputation only when an output depends on an input)."""
    slave = make("DCMotor")
    slave.set_real(refs(slave, ["L"]), [0.0])
    slave.setup_experiment(0.0, None, None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    in_vrs, ia = refs(slave, ["u", "T_load"]), refs(slave, ["i_a"])
    slave.set_real(in_vrs, [2.0, 0.0])
    assert slave.get_real(ia) == [2.0 / slave.R]
    slave.set_real(in_vrs, [-4.0, 0.0])
    assert slave.get_real(ia) == [-4.0 / slave.R] == per_variable(slave, ia)


def test_within_limits_equals_the_elementwise_check():
    import random

    from cosim.fmu_loader import within_limits
    rnd = random.Random(5)
    specials = [math.nan, math.inf, -math.inf, -0.0, 0.0]
    for _ in range(20000):
        n = rnd.randint(0, 6)
        limits = [rnd.choice([1.0, 10.0, 1e6, 3.5]) for _ in range(n)]
        values = []
        for lim in limits:
            r = rnd.random()
            if r < 0.05:
                values.append(rnd.choice(specials))
            elif r < 0.3:   # at, just inside or just outside the bound
                values.append(rnd.choice([-1, 1]) * math.nextafter(lim, rnd.choice([0.0, math.inf, lim])))
            else:
                values.append(rnd.uniform(-1.2, 1.2) * lim)
        expected = all(abs(v) <= lim for v, lim in zip(values, limits))
        assert within_limits(values, limits, min(limits, default=math.inf)) == expected, (values, limits)


def test_pid_sample_overflow_is_reported():
    """pid_evaluate's finiteness check (fast path on the floats) still names the values."""
    from fmu_sources.servo.control_laws import pid_evaluate, pid_initial_state
    from fmu_sources.servo.controller_parameters import PID_PARAMETERS, defaults_of, pid_config
    cfg = pid_config(defaults_of(PID_PARAMETERS))
    ok = pid_evaluate(cfg, pid_initial_state(), 0.01, 0.0, 0.0, 0.0, 0.0)
    assert math.isfinite(ok["u"])
    with pytest.raises(FloatingPointError, match="PID: non-finite"):
        pid_evaluate(cfg, pid_initial_state(), 1e308, 0.0, 0.0, -1e308, 0.0)
