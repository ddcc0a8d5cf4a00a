"""cosim.row_format: the C conversion of results.csv rows (cosim/row_format.c) gives exactly
the characters of Python's '%.17g' (the reference, and the fallback), for every kind of
double: random bit patterns, every decimal magnitude, the neighbours of powers of ten, exact
halfway cases (round half to even), zeros, infinities, NaNs; and the recorder and the
results writer write those characters."""
from __future__ import annotations

import math
import os
import random
import struct
import subprocess
import sys
from array import array
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim import row_format
from cosim.recorder import CsvRecorder
from cosim.results_writer import ENV_WRITER

ROOT = Path(__file__).resolve().parents[1]
FAST = row_format.formatter()
needs_extension = pytest.mark.skipif(FAST is None, reason="cosim/row_format.c cannot be compiled here")


def reference(values, n, width):
    return (row_format.row_template(width) * n) % tuple(values[: n * width])


def _bits(rng, n):
    return [struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0] for _ in range(n)]


def _cases():
    rng = random.Random(20261225)
    values = _bits(rng, 20000)
    values += [(rng.random() - 0.5) * 10.0 ** rng.randint(-14, 19) for _ in range(60000)]
    for k in range(-330, 310):
        p = float(f"1e{k}")
        values += [p, -p, math.nextafter(p, 0.0), math.nextafter(p, math.inf)]
    # exact ties at the 18th significant digit: a / 2^20 with a odd has the 18-digit
    # expansion a * 5^20 / 10^20 ending in 5; round half to even decides the 17th digit
    values += [a / 2.0 ** 20 for a in range(1001, 9999, 2)]
    values += [a * 2.0 ** 30 for a in range(1001, 3001, 2)]
    # 17 nines rounding up to the next power of ten (the exponent moves)
    values += [99999999999999995.0, 9.9999999999999995, 0.000099999999999999995, 9.9999999999999995e-6]
    values += [0.0, -0.0, math.inf, -math.inf, math.nan, -math.nan, 5e-324, -5e-324, 2.2250738585072014e-308,
               1.7976931348623157e308, 0.1, 1 / 3, 2.0 ** 53, 2.0 ** 56, 1e16, 1e17, 1e-4, 1e-5, 1e-11, 1e-12]
    values += [i * 0.001 for i in range(-3000, 3000)]
    return values


CASES = _cases()


@needs_extension
def test_every_kind_of_double_is_formatted_as_python_formats_it():
    got = FAST(CASES, len(CASES), 1).splitlines()
    want = reference(CASES, len(CASES), 1).splitlines()
    bad = [(v, g, w) for v, g, w in zip(CASES, got, want) if g != w]
    assert not bad, f"{len(bad)} values differ, e.g. {bad[:5]}"
    assert len(got) == len(CASES)


def test_no_double_of_the_exact_range_rounds_up_to_a_power_of_ten():
    """Why cosim/row_format.c hands such a value to Python's conversion without a layout of
    its own: the largest double below each power of ten of its range keeps 17 nines."""
    from fractions import Fraction
    for n in range(-11, 18):
        p = Fraction(10) ** n
        x = float(p)
        while Fraction(x) >= p:
            x = math.nextafter(x, 0.0)
        assert Fraction("%.17g" % x) < p
        assert Fraction(FAST([x], 1, 1) if FAST else "%.17g" % x) < p


@needs_extension
@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=60),
       st.integers(min_value=1, max_value=7))
def test_rows_of_any_floats_are_the_percent_operator(values, width):
    n = len(values) // width
    assert FAST(values, n, width) == reference(values, n, width)
    assert FAST(array("d", values), n, width) == reference(values, n, width)


@needs_extension
def test_rows_commas_and_newlines_and_ints():
    values = [0.0, 1, -2, 3.5, 2 ** 60, 1e-7]
    assert FAST(values, 2, 3) == "0,1,-2\n3.5,1.152921504606847e+18,9.9999999999999995e-08\n"
    assert FAST(values, 0, 3) == ""
    assert FAST(values, 1, 3) == reference(values, 1, 3)


@needs_extension
def test_what_it_refuses():
    with pytest.raises(ValueError, match="5 values for 2 rows of 3"):
        FAST([1.0] * 5, 2, 3)
    with pytest.raises(ValueError, match="5 values for 2 rows of 3"):
        FAST(array("d", [1.0] * 5), 2, 3)
    with pytest.raises(TypeError, match="value 1 is str, not a number"):
        FAST([1.0, "2"], 1, 2)
    with pytest.raises(TypeError, match="format 'd'"):
        FAST(array("i", [1, 2]), 1, 2)
    with pytest.raises(OverflowError):
        FAST([10 ** 400], 1, 1)
    with pytest.raises(ValueError, match="n must be >= 0"):
        FAST([1.0], -1, 1)


def test_format_rows_is_the_reference_either_way(monkeypatch):
    values = CASES[:6000]
    want = reference(values, 1000, 6)
    assert row_format.format_rows(values, 1000, 6) == want
    monkeypatch.setenv(row_format.ENV, "python")
    assert row_format.formatter() is None
    assert row_format.extension_file() is None
    assert row_format.format_rows(values, 1000, 6) == want


def test_a_bad_setting_gets_one_warning_line(monkeypatch, capsys):
    monkeypatch.setenv(row_format.ENV, "fortran")
    assert (row_format.formatter() is None) == (FAST is None)
    assert capsys.readouterr().err.splitlines() == [
        "cosim: warning: $COSIM_ROW_FORMAT = 'fortran' is not c or python; ignored (the default applies)"]


@pytest.mark.parametrize("writer", ["0", "1"])
def test_the_recorder_and_the_writer_write_the_reference(tmp_path, monkeypatch, writer):
    columns = ["time", "a", "b", "c", "d"]
    values = CASES[: 5 * 9000]
    monkeypatch.setenv(ENV_WRITER, writer)
    with CsvRecorder(tmp_path / "r.csv", columns, 700, expected_rows=9000) as rec:
        assert (rec._writer is not None) == (writer == "1")
        for i in range(9000):
            o = rec.next_row()
            rec.buf[o:o + 5] = values[5 * i:5 * i + 5]
            rec.commit()
    assert (tmp_path / "r.csv").read_text() == "time,a,b,c,d\n" + reference(values, 9000, 5)


@needs_extension
def test_the_writer_uses_the_compiled_conversion(tmp_path, monkeypatch):
    """The writer process loads the compiled file (its CPU time shows it: the C conversion of
    these rows takes a fraction of what '%' does), and a file that is not one is ignored."""
    from cosim.results_writer import ResultsWriter
    path = tmp_path / "w.csv"
    values = array("d", CASES[30000:30000 + 17 * 3000])
    times = {}
    for label in ("c", "python"):
        monkeypatch.setenv(row_format.ENV, label)
        path.write_text("")
        w = ResultsWriter.start(path, 17)
        for _ in range(10):
            w.send(values, 3000)
        w.close()
        assert path.read_text() == reference(values, 3000, 17) * 10
        times[label] = w.cpu_s
    assert times["c"] < times["python"]


def test_without_a_compiler_the_rows_are_the_same(tmp_path):
    """No C compiler (an empty cache, CC pointing nowhere): the '%' operator, silently."""
    env = {**os.environ, "COSIM_COMPILE_CACHE": str(tmp_path / "cache"), "CC": str(tmp_path / "no-cc"),
           "PYTHONPATH": str(ROOT)}
    env.pop(row_format.ENV, None)
    probe = ("from cosim import row_format; print(row_format.formatter() is None, "
             "row_format.format_rows([0.1, 2.0, 1e-7], 1, 3), end='')")
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env)
    assert (p.stdout, p.stderr) == ("True 0.10000000000000001,2,9.9999999999999995e-08\n", "")


@needs_extension
def test_a_recorder_has_the_conversion_compiled_before_the_first_row(tmp_path):
    """The first run with an empty compile cache compiles cosim/row_format.c when its recorder
    is made, before the loop starts, not at the first block inside the timed loop."""
    env = {**os.environ, "COSIM_COMPILE_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}
    env.pop(row_format.ENV, None)
    probe = ("import glob, sys; from cosim.recorder import CsvRecorder; "
             f"r = CsvRecorder({str(tmp_path / 'r.csv')!r}, ['time', 'a']); "
             f"print(len(glob.glob({str(tmp_path / 'cache' / '_row_format.*')!r})), end=''); r.close()")
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env)
    assert (p.stdout, p.stderr) == ("1", "")
