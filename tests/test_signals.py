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
        make_signal({"kind": "ramp", "start": 2.0, "stop": 1.0})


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
    lin = make_signal({"kind": "table", "file": "tab.csv"}, base_dir=tmp_path)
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
        make_signal({"kind": "table", "file": str(p)})
    msg = str(ei.value)
    assert "\n" not in msg and str(p) in msg and needle in msg


def test_spec_errors():
    for spec, needle in [({"kind": "sinus"}, "did you mean 'sine'"),
                         ({"kind": "sine", "amplitud": 1}, "did you mean 'amplitude'"),
                         ({"kind": "sine", "amplitude": "big"}, "must be a number"),
                         ({"kind": "table"}, "'file'")]:
        with pytest.raises(ConfigError, match=needle):
            make_signal(spec)
    with pytest.raises(ConfigError, match="order"):
        Sine().value(0.0, 3)
