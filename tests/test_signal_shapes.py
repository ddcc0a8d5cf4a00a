"""The signal FMUs' shapes (fmu_sources/servo/signal_shapes.py), in-process, by hand.

Values are worked out by hand at chosen times (edges included) or compared with numpy's
interpolation; error messages word for word. The FMU tests and tests/test_libcosim.py check
the same shapes through built FMUs and against cosim/signals.py.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_sources.servo import signal_shapes as sh


@pytest.mark.parametrize("bad", [3, -1, 0.5, "1", None])
def test_order_other_than_0_1_2_is_refused_in_words(bad):
    for call in (lambda: sh.sine(0.0, 1, 1, 0, 0, bad), lambda: sh.step(0.0, 1, 0, 1, bad),
                 lambda: sh.ramp(0.0, 0, 1, 0, order=bad), lambda: sh.constant(0.0, 1, bad),
                 lambda: sh.table(0.0, [0, 1], [0, 1], order=bad)):
        with pytest.raises(ValueError) as exc:
            call()
        assert str(exc.value) == f"derivative order must be 0, 1 or 2, got {bad!r}"
    for order in (0, 1, 2):
        assert sh._order(order) == order


def test_sine_by_hand():
    # A = 2, f = 0.25 Hz (w = pi/2), phase 0.5, offset 1, at t = 1: the argument is pi/2 + 0.5
    args = (1.0, 2.0, 0.25, 0.5, 1.0)
    assert sh.sine(*args) == pytest.approx(1.0 + 2.0 * math.cos(0.5), rel=1e-15)
    assert sh.sine(*args, 0) == pytest.approx(1.0 + 2.0 * math.cos(0.5), rel=1e-15)
    assert sh.sine(*args, 1) == pytest.approx(-math.pi * math.sin(0.5), rel=1e-14)
    assert sh.sine(*args, 2) == pytest.approx(-math.pi ** 2 / 2 * math.cos(0.5), rel=1e-14)
    # at t = 0 the argument is the phase alone; the offset enters the value only
    assert sh.sine(0.0, 3.0, 2.0, 0.0, 5.0) == 5.0
    assert sh.sine(0.0, 3.0, 2.0, 0.0, 5.0, 1) == pytest.approx(3.0 * 4 * math.pi, rel=1e-15)
    assert sh.sine(0.125, 3.0, 2.0, 0.0, 5.0, 2) == pytest.approx(-3.0 * 16 * math.pi ** 2, rel=1e-14)


def test_step_by_hand():
    assert sh.step(0.999, 1.0, -2.0, 3.0) == -2.0
    assert sh.step(1.0, 1.0, -2.0, 3.0) == 3.0          # after from the edge on
    assert sh.step(1.0, 1.0, -2.0, 3.0, 0) == 3.0
    assert sh.step(7.0, 1.0, -2.0, 3.0) == 3.0
    for order in (1, 2):
        assert sh.step(1.0, 1.0, -2.0, 3.0, order) == 0.0
        assert sh.step(0.0, 1.0, -2.0, 3.0, order) == 0.0


def test_ramp_by_hand():
    # start 1 s, slope 2, offset 0.5, stop 2 s
    r = lambda t, order=0: sh.ramp(t, 1.0, 2.0, 0.5, 2.0, order)     # noqa: E731
    assert [r(t) for t in (0.0, 1.0, 1.25, 2.0, 3.0)] == [0.5, 0.5, 1.0, 2.5, 2.5]
    assert [r(t, 1) for t in (0.0, 1.0, 1.25, 1.999, 2.0, 3.0)] == [0.0, 2.0, 2.0, 2.0, 0.0, 0.0]
    assert [r(t, 2) for t in (0.0, 1.0, 1.25, 2.0, 3.0)] == [0.0] * 5
    # no stop (the default): it never stops, not even far beyond any run
    assert sh.ramp(1e6, 1.0, 2.0, 0.5) == 0.5 + 2.0 * (1e6 - 1.0)
    assert sh.ramp(1e6, 1.0, 2.0, 0.5, order=1) == 2.0
    assert sh.ramp(1e6, 1.0, 2.0, 0.5, sh.NO_STOP, 0) == 0.5 + 2.0 * (1e6 - 1.0)
    # NO_STOP is 1e300, the value the RampSignal FMU documents ("1e300: never")
    assert sh.ramp(2e300, 0.0, 1.0, 0.0) == 1e300
    assert sh.ramp(1e300, 0.0, 1.0, 0.0, order=1) == 0.0
    assert sh.ramp(0.99e300, 0.0, 1.0, 0.0, order=1) == 1.0


def test_constant_by_hand():
    assert sh.constant(3.0, -1.5) == -1.5
    assert sh.constant(3.0, -1.5, 0) == -1.5
    assert sh.constant(3.0, -1.5, 1) == 0.0
    assert sh.constant(3.0, -1.5, 2) == 0.0


TIMES = [0.0, 1.0, 1.5, 3.0]
VALUES = [1, 3, 2, 2.5]          # ints on purpose: the value is returned as a float


def test_linear_table_by_hand_and_against_numpy():
    t = lambda x, order=0: sh.table(x, TIMES, VALUES, False, order)  # noqa: E731
    assert [t(x) for x in (-1.0, 0.0, 0.5, 1.0, 1.25, 1.5, 2.25, 3.0, 9.0)] == \
        [1.0, 1.0, 2.0, 3.0, 2.5, 2.0, 2.25, 2.5, 2.5]
    assert all(type(t(x)) is float for x in (-1.0, 0.0, 9.0))
    assert [t(x, 1) for x in (-1.0, 0.0, 0.5, 1.0, 1.25, 1.5, 2.25, 2.999, 3.0, 9.0)] == \
        [0.0, 2.0, 2.0, -2.0, -2.0, 1 / 3, 1 / 3, 1 / 3, 0.0, 0.0]
    assert [t(x, 2) for x in (-1.0, 0.5, 3.0)] == [0.0, 0.0, 0.0]
    grid = np.linspace(-0.5, 3.5, 401)
    np.testing.assert_array_equal([t(x) for x in grid], np.interp(grid, TIMES, VALUES))
    assert sh.table(0.25, TIMES, VALUES) == 1.5           # hold and order default to linear, value


def test_hold_table_by_hand():
    t = lambda x, order=0: sh.table(x, TIMES, VALUES, True, order)   # noqa: E731
    assert [t(x) for x in (-1.0, 0.0, 0.5, 1.0, 1.25, 1.5, 2.999, 3.0, 9.0)] == \
        [1.0, 1.0, 1.0, 3.0, 3.0, 2.0, 2.0, 2.5, 2.5]
    assert all(type(t(x)) is float for x in (-1.0, 0.5, 9.0))
    assert [t(x, o) for x in (-1.0, 0.5, 1.0, 9.0) for o in (1, 2)] == [0.0] * 8


def test_tables_of_one_and_two_points():
    assert [sh.table(x, [2.0], [7], False, o) for x in (0.0, 2.0, 5.0) for o in (0, 1, 2)] == \
        [7.0, 0.0, 0.0] * 3
    assert [sh.table(x, [2.0], [7], True, 0) for x in (0.0, 2.0, 5.0)] == [7.0] * 3
    two = ([1.0, 3.0], [0.0, 4.0])
    assert [sh.table(x, *two, False, 0) for x in (0.0, 1.0, 2.0, 3.0, 4.0)] == [0.0, 0.0, 2.0, 4.0, 4.0]
    assert [sh.table(x, *two, False, 1) for x in (0.0, 1.0, 2.0, 3.0, 4.0)] == [0.0, 2.0, 2.0, 0.0, 0.0]


def test_parse_table_separators_and_round_trip():
    expected = ([0.0, 0.5, 2.0], [1.0, -2.5, 3.0])
    for text in ("0 1; 0.5 -2.5; 2 3", "0,1;0.5,-2.5;2,3", "0 1\n0.5 -2.5\n2 3\n", " 0  1 ;; 0.5\t-2.5 ;\n2, 3;",
                 "0, 1; 0.5 , -2.5; 2 3;"):
        assert sh.parse_table(text) == expected
    times, values = [0.1, 1 / 3, 2.0], [-1e-300, 2 / 3, 5.0]
    text = sh.format_table(times, values)
    assert text == "0.1 -1e-300; 0.3333333333333333 0.6666666666666666; 2.0 5.0"
    assert sh.parse_table(text) == (times, values)
    assert sh.format_table([1], [2]) == "1.0 2.0"
    assert sh.format_table([], []) == ""


@pytest.mark.parametrize("text, message", [
    ("", "table has no points"),
    (" ; \n ;", "table has no points"),
    ("0 1; 2", "table point #2 '2': expected 'time value'"),
    ("0 1; 1 2 3", "table point #2 '1 2 3': expected 'time value'"),
    ("0 1;; 1 x", "table point #3 '1 x': numbers expected"),
    ("y 1", "table point #1 'y 1': numbers expected"),
    ("0 1\n1 nan", "table point #2 '1 nan': non-finite value"),
    ("inf 1", "table point #1 'inf 1': non-finite value"),
    ("0 1; -inf 1", "table point #2 '-inf 1': non-finite value"),
    ("0 1; 1 2; 1 3", "table point #3: time 1.0 is not greater than the previous time 1.0"),
    ("0 1; 2 2; 1.5 3", "table point #3: time 1.5 is not greater than the previous time 2.0"),
    ("0 1; 1 2; 2 3; 1.5 4", "table point #4: time 1.5 is not greater than the previous time 2.0"),
])
def test_parse_table_errors_word_for_word(text, message):
    with pytest.raises(ValueError) as exc:
        sh.parse_table(text)
    assert str(exc.value) == message
    assert exc.value.__cause__ is None and exc.value.__suppress_context__ is ("numbers" in message)
