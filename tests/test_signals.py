"""Signals against closed forms; table CSV errors."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cosim.errors import ConfigError
from cosim.signals import Ramp, Sine, Step, make_signal

T = np.linspace(-0.5, 3.0, 351)


def test_sine_and_exact_derivatives():
    s = make_signal({"kind": "sine", "amplitude": 0.05, "frequency": 1.0, "phase": 0.3, "offset": 0.1})
    w = 2 * math.pi
    np.testing.assert_allclose(s.value(T), 0.1 + 0.05 * np.sin(w * T + 0.3), atol=1e-15)
    np.testing.assert_allclose(s.value(T, 1), 0.05 * w * np.cos(w * T + 0.3), atol=1e-14)
    np.testing.assert_allclose(s.value(T, 2), -0.05 * w * w * np.sin(w * T + 0.3), atol=1e-13)
    assert isinstance(s.value(0.25), float) and s.value(0.25, 0) == pytest.approx(0.1 + 0.05 * math.cos(0.3))


@settings(max_examples=50, deadline=None)
@given(a=st.floats(-10, 10), f=st.floats(0.01, 5), ph=st.floats(-3, 3), t=st.floats(0, 10))
def test_sine_derivatives_match_finite_differences(a, f, ph, t):
    s = Sine(a, f, ph)
    d = 1e-6
    assert s.value(t, 1) == pytest.approx((s.value(t + d) - s.value(t - d)) / (2 * d), abs=1e-5 * (1 + abs(a) * f * f * 40))
    assert s.value(t, 2) == pytest.approx((s.value(t + d, 1) - s.value(t - d, 1)) / (2 * d), abs=1e-4 * (1 + abs(a) * f ** 3 * 250))


def test_step():
    s = Step(time=1.0, before=-2.0, after=3.0)
    np.testing.assert_array_equal(s.value(np.array([0.0, 0.999, 1.0, 2.0])), [-2, -2, 3, 3])
    assert s.value(5.0, 1) == 0.0 and s.value(5.0, 2) == 0.0


def test_ramp_with_and_without_stop():
    r = Ramp(start=1.0, slope=2.0, offset=0.5, stop=2.0)
    np.testing.assert_allclose(r.value(np.array([0.0, 1.0, 1.5, 2.0, 3.0])), [0.5, 0.5, 1.5, 2.5, 2.5])
    np.testing.assert_allclose(r.value(np.array([0.0, 1.0, 1.5, 2.0, 3.0]), 1), [0, 2, 2, 0, 0])
    assert make_signal({"kind": "ramp", "slope": 3.0}).value(2.0) == 6.0
    with pytest.raises(ConfigError):
        make_signal({"kind": "ramp", "start": 2.0, "slope": 1.0, "stop": 1.0})


def test_constant():
    c = make_signal({"kind": "constant", "value": 4.5})
    np.testing.assert_array_equal(c.value(T), np.full_like(T, 4.5))
    assert c.value(1.0, 1) == 0.0


def write(tmp_path, text, name="tab.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_table_linear_and_hold(tmp_path):
    write(tmp_path, "time,value\n0,0\n1,2\n3,0\n")
    lin = make_signal({"kind": "table", "file": "tab.csv", "interpolation": "linear"}, base_dir=tmp_path)
    np.testing.assert_allclose(lin.value(np.array([-1, 0, 0.5, 1, 2, 3, 4.0])), [0, 0, 1, 2, 1, 0, 0])
    np.testing.assert_allclose(lin.value(np.array([-1, 0.5, 2, 4.0]), 1), [0, 2, -1, 0])
    hold = make_signal({"kind": "table", "file": str(tmp_path / "tab.csv"), "interpolation": "hold"})
    np.testing.assert_allclose(hold.value(np.array([-1, 0, 0.99, 1, 2.5, 3, 9.0])), [0, 0, 0, 2, 2, 0, 0])


@pytest.mark.parametrize("text,needle", [
    ("time,value\n0,1\n0,2\n", ":3: time 0.0 is not greater"),
    ("time,value\n0,1\n2,1\n1,1\n", ":4: time 1.0 is not greater"),
    ("time,value\n0,nan\n", ":2: non-finite"),
    ("time,value\n", "no data rows"),
    ("", "no data rows"),
    ("time,value\n0,1\n1,x\n", ":3: malformed row"),
    ("time,value\n0,1,2\n", ":2: expected 2 columns"),
])
def test_table_errors_one_line_with_file_and_line(tmp_path, text, needle):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        make_signal({"kind": "table", "file": str(p), "interpolation": "linear"})
    msg = str(ei.value)
    assert "\n" not in msg and str(p) in msg and needle in msg


def test_spec_errors():
    for spec, needle in [({"kind": "sinus"}, "did you mean 'sine'"),
                         ({"kind": "sine", "amplitud": 1}, "did you mean 'amplitude'"),
                         ({"kind": "sine", "amplitude": "big", "frequency": 1.0}, "must be a number"),
                         ({"kind": "table"}, "'file'")]:
        with pytest.raises(ConfigError, match=needle):
            make_signal(spec)
    with pytest.raises(ConfigError, match="order"):
        Sine().value(0.0, 3)


# ---------------------------------------------------------------------- multisine, moves, inline tables
def _fd_check(sig, t, h=1e-6, rtol=1e-5, atol=1e-8):
    """First and second derivatives against central differences of the lower order."""
    for order in (1, 2):
        fd = (sig.value(t + h, order - 1) - sig.value(t - h, order - 1)) / (2 * h)
        scale = np.max(np.abs(sig.value(t, order))) + 1.0
        np.testing.assert_allclose(sig.value(t, order), fd, rtol=rtol, atol=atol * scale * 1e3)


def test_multisine_against_closed_form_and_finite_differences():
    amps, freqs, phases = [0.02, -0.01, 0.005], [0.2, 1.3, 2.9], [0.1, -1.0, 2.0]
    s = make_signal({"kind": "multisine", "offset": 0.3, "amplitudes": amps, "frequencies": freqs, "phases": phases})
    w = 2 * math.pi * np.array(freqs)
    arg = np.outer(T, w) + phases
    np.testing.assert_allclose(s.value(T), 0.3 + np.sin(arg) @ amps, atol=1e-15)
    np.testing.assert_allclose(s.value(T, 1), np.cos(arg) @ (np.array(amps) * w), atol=1e-14)
    np.testing.assert_allclose(s.value(T, 2), -np.sin(arg) @ (np.array(amps) * w * w), atol=1e-13)
    assert isinstance(s.value(0.7), float)
    assert s.value(0.7, 2) == pytest.approx(float(s.value(np.array([0.7]), 2)[0]))
    _fd_check(s, np.linspace(0.1, 5, 97))
    # one component equals the sine kind; phases default to zero
    one = make_signal({"kind": "multisine", "amplitudes": [0.05], "frequencies": [1.0]})
    ref = Sine(0.05, 1.0)
    for order in (0, 1, 2):
        np.testing.assert_allclose(one.value(T, order), ref.value(T, order), atol=1e-14)


def test_moves_hit_the_points_with_zero_velocity_and_acceleration():
    times, pos = [1.0, 2.0, 2.5, 4.0], [0.0, 0.08, -0.03, -0.03]
    m = make_signal({"kind": "moves", "times": times, "positions": pos})
    np.testing.assert_allclose(m.value(np.array(times)), pos, atol=1e-15)
    for order in (1, 2):
        np.testing.assert_allclose(m.value(np.array(times), order), 0.0, atol=1e-12)
    # constant before the first and after the last point
    np.testing.assert_array_equal(m.value(np.array([-1.0, 0.5, 4.0, 10.0])), [0.0, 0.0, -0.03, -0.03])
    assert m.value(7.0, 1) == 0.0 and m.value(0.2, 2) == 0.0
    # midpoint of a segment: half way, peak velocity 15/8 dp/T, zero acceleration
    assert m.value(1.5) == pytest.approx(0.04)
    assert m.value(1.5, 1) == pytest.approx(15 / 8 * 0.08 / 1.0)
    assert m.value(1.5, 2) == pytest.approx(0.0, abs=1e-12)
    # quarter point: s(1/4) = 10/64 - 15/256 + 6/1024, s''(1/4) = 15 - 11.25 + 1.875
    assert m.value(2.125) == pytest.approx(0.08 - 0.11 * (10 / 64 - 15 / 256 + 6 / 1024))
    assert m.value(2.125, 2) == pytest.approx(-0.11 * (15 - 11.25 + 1.875) / 0.25)
    inside = np.concatenate([np.linspace(1.01, 1.99, 30), np.linspace(2.01, 2.49, 20), np.linspace(2.51, 3.99, 30)])
    _fd_check(m, inside)
    single = make_signal({"kind": "moves", "times": [3.0], "positions": [0.2]})
    assert single.value(0.0) == 0.2 and single.value(5.0, 1) == 0.0


def test_inline_table_equals_the_same_table_from_a_file(tmp_path):
    p = write(tmp_path, "time,value\n0,0\n1,2\n3,-1\n")
    for interp in ("linear", "hold"):
        a = make_signal({"kind": "table", "file": str(p), "interpolation": interp})
        b = make_signal({"kind": "table", "times": [0, 1, 3], "values": [0, 2, -1], "interpolation": interp})
        for order in (0, 1, 2):
            np.testing.assert_array_equal(a.value(T, order), b.value(T, order))


@pytest.mark.parametrize("spec, words", [
    ({"kind": "multisine", "frequencies": [1.0]}, "'amplitudes'"),
    ({"kind": "multisine", "amplitudes": [1.0, 2.0], "frequencies": [1.0]}, "'frequencies' has 1 entries"),
    ({"kind": "multisine", "amplitudes": [1.0], "frequencies": [1.0], "phases": [0, 1]}, "'phases' has 2"),
    ({"kind": "multisine", "amplitudes": [1.0], "frequencies": [-1.0]}, ">= 0 Hz"),
    ({"kind": "multisine", "amplitudes": [], "frequencies": []}, "non-empty list"),
    ({"kind": "multisine", "amplitudes": ["a"], "frequencies": [1.0]}, "'amplitudes[0]' must be a number"),
    ({"kind": "multisine", "amplitudes": [float("nan")], "frequencies": [1.0]}, "finite"),
    ({"kind": "multisine", "amplitudes": 1.0, "frequencies": [1.0]}, "list of numbers"),
    ({"kind": "multisine", "amplitudes": [1.0], "frequencies": [1.0], "offset": "x"}, "'offset' must be a number"),
    ({"kind": "multisine", "amplitudes": [1.0], "frequencies": [1.0], "phase": [0.0]}, "unknown field 'phase'"),
    ({"kind": "moves", "times": [0.0, 1.0]}, "'positions'"),
    ({"kind": "moves", "times": [0.0, 1.0], "positions": [0.0]}, "'positions' has 1 entries"),
    ({"kind": "moves", "times": [0.0, 1.0, 1.0], "positions": [0, 1, 2]}, "times[2] = 1.0 is not greater"),
    ({"kind": "moves", "times": [0.0, True], "positions": [0, 1]}, "'times[1]' must be a number"),
    ({"kind": "table", "times": [0, 1]}, "both 'times' and 'values'"),
    ({"kind": "table", "times": [0, 1], "values": [1, 2], "file": "x.csv"}, "not both"),
    ({"kind": "table", "times": [1, 0], "values": [1, 2]}, "strictly increasing"),
])
def test_bad_list_kinds_are_one_line_config_errors(spec, words):
    with pytest.raises(ConfigError) as ei:
        make_signal(spec)
    msg = str(ei.value)
    assert words in msg and "\n" not in msg


def test_new_kinds_run_in_a_system_and_round_trip_through_to_dict():
    from cosim.system import system_from_dict
    from cosim.system_files import load_builtin_system
    base = load_builtin_system("paper").to_dict()
    base["sources"] = [
        {"kind": "moves", "times": [0.0, 1.0], "positions": [0.0, 0.05],
         "targets": {"controller.theta_ref": 0, "controller.omega_ref": 1, "controller.alpha_ref": 2}},
        {"kind": "table", "times": [0.0, 0.5], "values": [1.0, -2.0], "interpolation": "hold",
         "targets": {"plant.T_load": 0}}]
    s = system_from_dict(base)
    again = system_from_dict(s.to_dict())
    assert again.sources[1].make().value(0.7) == -2.0
    assert again.sources[0].make().value(0.5, 1) == pytest.approx(15 / 8 * 0.05)


def test_export_ssp_refuses_kinds_without_a_signal_fmu_in_one_line():
    from cosim.ssp import signal_models
    from cosim.system_files import load_builtin_system
    s = load_builtin_system("paper")
    s.sources[1].spec = {"kind": "multisine", "amplitudes": [1.0], "frequencies": [0.5]}
    with pytest.raises(ConfigError, match=r"source #2 is a multisine source, which has no signal FMU"):
        signal_models(s)
