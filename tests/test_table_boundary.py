"""The table source's input boundary: the CSV reader (cosim.signals.load_table_csv) and the
fields of every source kind (cosim.signals.make_signal), one test per fuzzer finding.

Each refusal is asserted word for word (one line naming the file and the line, quoting the
row short); each acceptance by the exact arrays read. All in-process, a few ms each.
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from cosim.errors import ConfigError
from cosim.signals import load_table_csv, make_signal

FORMAT = ("a row is 'time,value', two plain decimal numbers (optional sign, digits, optional fraction and "
          "exponent: 0, -1.5, 2.5e-3), each optionally in double quotes")


def _table(tmp_path, text: str, name: str = "load.csv"):
    p = tmp_path / name
    p.write_bytes(text.encode("utf-8"))
    return p


def _refusal(path) -> str:
    with pytest.raises(ConfigError) as exc:
        load_table_csv(path)
    msg = str(exc.value)
    assert "\n" not in msg and len(msg) < 600, msg
    return msg


def _read(path):
    t, v = load_table_csv(path)
    return t.tolist(), v.tolist()


# ------------------------------------------------------------------ the header rule
@pytest.mark.parametrize("text, times, values", [
    ('"0.0","1.0"\n1,2\n', [0.0, 1.0], [1.0, 2.0]),             # was taken for a header: t = 0 lost
    ('"0",1\n"1" , "2"\n', [0.0, 1.0], [1.0, 2.0]),
    ('"time","value"\n"0.5","-1e-3"\n', [0.5], [-0.001]),       # a quoted header is still a header
    ('"Time, s","Load, N.m"\n0,1\n', [0.0], [1.0]),            # a comma inside quotes is no separator
])
def test_a_quoted_number_is_the_number_in_header_detection_and_in_data(tmp_path, text, times, values):
    assert _read(_table(tmp_path, text)) == (times, values)


@pytest.mark.parametrize("text, row, cell", [
    ("0x10,0x20\n1,2\n", "0x10,0x20", "'0x10'"),          # no cell begins with a letter: data, not a header
    ("time,\n0,1\n", "time,", "'time'"),                  # an empty cell is no header name: data
])
def test_a_first_row_that_is_no_header_is_refused_never_dropped(tmp_path, text, row, cell):
    """Both rows had no cell float() reads, so on main they were skipped as a header."""
    p = _table(tmp_path, text)
    assert _refusal(p) == (f"{p}:1: malformed row {row!r} (numbers expected): the time {cell} is not a "
                           f"number; {FORMAT}")


@pytest.mark.parametrize("row", ['1"2,3', '"1""2",3', '"1"2,3', '"1,2'])
def test_bad_quoting_is_refused_with_its_line(tmp_path, row):
    p = _table(tmp_path, f"time,value\n0,1\n{row}\n")
    assert _refusal(p) == (f"{p}:3: malformed row {row!r}: a quoted cell must be a whole cell (\"0.5\"), no "
                           f"quote inside it; {FORMAT}")


def test_quoting_is_read_in_linear_time(tmp_path):
    import time
    for row in ["a" + " " * 1_000_000 + '"', '"a" ' + " " * 1_000_000 + "x", '"' + '""' * 1_000_000]:
        p = _table(tmp_path, f"time,value\n{row}\n")
        start = time.perf_counter()
        assert "malformed row" in _refusal(p)
        assert time.perf_counter() - start < 1.0


# ------------------------------------------------------------------ lines end at \n, \r\n, \r only
@pytest.mark.parametrize("char, name", [
    ("\u2028", "U+2028 (line separator)"), ("\u2029", "U+2029 (paragraph separator)"),
    ("\x0b", "U+000B (vertical tab)"), ("\x0c", "U+000C (form feed)"), ("\x1c", "U+001C (file separator)"),
    ("\x1d", "U+001D (group separator)"), ("\x1e", "U+001E (record separator)"), ("\x85", "U+0085 (next line)"),
])
def test_a_separator_inside_a_row_is_refused_with_line_and_column(tmp_path, char, name):
    """str.splitlines split '1,2<char>5,6' into two rows: a row no one wrote was read."""
    p = _table(tmp_path, f"time,value\n0,1\n1,2{char}5,6\n")
    assert _refusal(p) == (f"{p}:3: character {name} at column 4: a table line may hold no control or "
                           "separator character but tab and space (lines end at \\n, \\r\\n or \\r)")


def test_line_ends_and_other_blanks(tmp_path):
    assert _read(_table(tmp_path, "time,value\r0,1\r\n1,2\n2,3")) == ([0.0, 1.0, 2.0], [1.0, 2.0, 3.0])
    assert _read(_table(tmp_path, "time\t,\tvalue\n\t0 ,\t1\t# tab and space are blanks\n")) == ([0.0], [1.0])
    p = _table(tmp_path, "time,value\n# a comment\n0,\u00a01\n")      # stripped as blank on main
    assert _refusal(p) == (f"{p}:3: character U+00A0 (no-break space) at column 3: a table line may hold no "
                           "control or separator character but tab and space (lines end at \\n, \\r\\n or \\r)")


# ------------------------------------------------------------------ the number syntax
@pytest.mark.parametrize("cell", [
    "1_0",                      # float('1_0') == 10.0
    "\u0661",                   # Arabic-Indic one: float() reads 1.0
    "\uff10",                   # full-width zero
    "\u0663.\u0665",            # Arabic-Indic 3.5
    "\U0001d7d9",               # mathematical double-struck one
])
def test_only_plain_decimal_numbers_are_numbers(tmp_path, cell):
    p = _table(tmp_path, f"time,value\n0,0\n{cell},2\n")
    assert _refusal(p) == (f"{p}:3: malformed row {cell + ',2'!r} (numbers expected): the time {cell!r} is not "
                           f"a number; {FORMAT}")


@pytest.mark.parametrize("cell", ["inf", "-Infinity", "NaN", '"nan"'])
def test_a_non_finite_word_is_refused_as_non_finite_even_in_the_first_row(tmp_path, cell):
    """'nan,inf' as a first row had no number, so it was dropped as a header."""
    p = _table(tmp_path, f"{cell},{cell}\n0,1\n")
    bare = cell.strip('"')
    assert _refusal(p) == (f"{p}:1: non-finite value in row {cell + ',' + cell!r}: the time {bare!r}; times "
                           f"and values must be finite numbers")


# ------------------------------------------------------------------ messages quote short
def test_a_refusal_quotes_a_10_mb_row_short(tmp_path):
    """The whole offending row was in the message: a 10 MB 'one line'."""
    row = "0," + "x" * 5_000_000 + "7" * 5_000_000
    p = _table(tmp_path, f"time,value\n{row}\n")
    head = repr(row)[:80]
    assert _refusal(p) == (f"{p}:2: malformed row {head}... (10000002 characters) (numbers expected): the value "
                           f"{repr(row[2:])[:40]}... (10000000 characters) is not a number; {FORMAT}")
    row = ",".join(["1"] * 1_000_000)
    p = _table(tmp_path, f"time,value\n{row}\n")
    assert _refusal(p) == (f"{p}:2: expected 2 columns 'time,value', got 1000000: {repr(row)[:80]}... "
                           f"(1999999 characters)")


# ------------------------------------------------------------------ the read: cosim.boundary
def test_the_read_refuses_what_is_not_a_regular_file_and_names_it(tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    assert _refusal(fifo) == f"table file {fifo} is a named pipe (FIFO); a regular file is needed"
    if os.path.exists("/dev/zero"):
        assert _refusal("/dev/zero") == "table file /dev/zero is a device; a regular file is needed"
    assert _refusal(tmp_path) == f"table file {tmp_path} is a folder; a regular file is needed"
    missing = tmp_path / "missing.csv"
    assert _refusal(missing) == f"cannot read table file {missing}: No such file or directory"


def test_text_that_is_not_utf8_names_its_line(tmp_path):
    p = tmp_path / "load.csv"
    p.write_bytes(b"time,value\n0,0\n0.5,1 \xe9\n")
    assert _refusal(p) == (f"table file {p}:3: not UTF-8 text: byte 0xe9 at offset 21; save the file as UTF-8")


# ------------------------------------------------------------------ valid tables as before
def test_valid_tables_read_exactly_as_before(tmp_path):
    """Regression guard (passes on main too): the shipped table, a BOM, comments, CRLF,
    the number forms in use, a header; the same float64 arrays bit for bit."""
    from pathlib import Path
    t, v = load_table_csv(Path(__file__).resolve().parents[1] / "cosim" / "scenarios" / "load_steps.csv")
    assert t.dtype == v.dtype == np.float64
    assert t.tolist() == [0.0, 2.5, 4.5, 6.5, 8.5] and v.tolist() == [0.0, 5.0, -5.0, 10.0, 0.0]
    p = tmp_path / "bom.csv"
    p.write_text("0,1\n1,2\n2,3\n", encoding="utf-8-sig")
    assert _read(p) == ([0.0, 1.0, 2.0], [1.0, 2.0, 3.0])
    text = "# t [s], y\r\ntime , T_load # header\r\n\r\n-1.5e-3, +4E+02\r\n.5,2.\r\n1e308,-0\r\n"
    t, v = load_table_csv(_table(tmp_path, text))
    assert t.tobytes() == np.array([-1.5e-3, 0.5, 1e308]).tobytes()
    assert v.tobytes() == np.array([400.0, 2.0, -0.0]).tobytes()


# ------------------------------------------------------------------ required source fields
KIND_FIELDS = {
    "sine": "sine fields: 'amplitude', 'frequency' required; 'phase' (default 0.0), 'offset' (default 0.0) optional",
    "step": "step fields: 'time', 'after' required; 'before' (default 0.0) optional",
    "ramp": "ramp fields: 'slope' required; 'start' (default 0.0), 'offset' (default 0.0), 'stop' (default never) "
            "optional",
    "constant": "constant fields: 'value' required",
    "table": "table fields: 'file' (a CSV time,value) or 'times' and 'values' (lists), and 'interpolation' "
             "('linear' or 'hold'), all required",
}


@pytest.mark.parametrize("spec, missing", [
    ({"kind": "sine", "frequency": 1.0}, "'amplitude'"),      # was 1.0: a 0.05 rad reference became 1 rad
    ({"kind": "sine", "amplitude": 0.05}, "'frequency'"),
    ({"kind": "step", "after": 1.0}, "'time'"),
    ({"kind": "step", "time": 1.0}, "'after'"),
    ({"kind": "ramp", "start": 1.0}, "'slope'"),
    ({"kind": "constant"}, "'value'"),
    ({"kind": "table", "times": [0.0, 1.0], "values": [0.0, 1.0]}, "'interpolation' ('linear' or 'hold')"),
])
def test_a_field_whose_default_would_change_the_experiment_is_required(spec, missing):
    kind = spec["kind"]
    with pytest.raises(ConfigError) as exc:
        make_signal(spec, where=f"source #2 ({kind})")
    assert str(exc.value) == f"source #2 ({kind}): {missing} is required ({KIND_FIELDS[kind]})"


def test_a_table_file_without_interpolation_is_refused_before_it_is_read(tmp_path):
    (tmp_path / "load.csv").write_text("time,value\n0,0\n1,5\n")
    with pytest.raises(ConfigError) as exc:
        make_signal({"kind": "table", "file": "load.csv"}, tmp_path)
    assert str(exc.value) == f"table source: 'interpolation' ('linear' or 'hold') is required ({KIND_FIELDS['table']})"
    hold = make_signal({"kind": "table", "file": "load.csv", "interpolation": "hold"}, tmp_path)
    assert hold.value(0.5) == 0.0


def test_a_system_file_names_the_source_field_and_fields():
    from cosim.system import system_from_dict
    from cosim.system_files import load_builtin_system
    d = load_builtin_system("paper").to_dict()
    del d["sources"][1]["amplitude"]
    with pytest.raises(ConfigError) as exc:
        system_from_dict(d)
    msg = str(exc.value)
    assert msg.endswith(f"'amplitude' is required ({KIND_FIELDS['sine']})") and "sine" in msg.split(":")[0], msg


@pytest.mark.parametrize("field, value, words", [
    ("amplitude", "x" * 10_000, f"'amplitude' must be a number, got '{'x' * 79}... (10000 characters)"),
    ("phase", math.inf, "'phase' must be finite, got inf"),
    ("offset", True, "'offset' must be a number, got True"),
])
def test_non_numbers_name_the_field_and_quote_short(field, value, words):
    spec = {"kind": "sine", "amplitude": 0.05, "frequency": 1.0, field: value}
    with pytest.raises(ConfigError) as exc:
        make_signal(spec, where="source #1 (sine)")
    assert str(exc.value) == f"source #1 (sine): {words}"


def test_natural_defaults_stay_and_mean_what_they_say():
    t = np.linspace(0.0, 2.0, 201)
    bare = make_signal({"kind": "sine", "amplitude": 0.05, "frequency": 1.0})
    full = make_signal({"kind": "sine", "amplitude": 0.05, "frequency": 1.0, "phase": 0.0, "offset": 0.0})
    assert bare.value(t).tobytes() == full.value(t).tobytes()
    assert make_signal({"kind": "step", "time": 1.0, "after": 2.0}, where="s").value(0.5) == 0.0
    r = make_signal({"kind": "ramp", "slope": 2.0}, where="s")
    assert (r.start, r.offset, r.stop) == (0.0, 0.0, None)
    with pytest.raises(ConfigError, match=r"^source #3 \(sine\): unknown field 'amplitud'.*did you mean 'amplitude'"):
        make_signal({"kind": "sine", "amplitud": 1.0, "frequency": 1.0}, where="source #3 (sine)")


# ------------------------------------------------------------------ the TableSignal FMU's text format
@pytest.mark.parametrize("text, message", [
    ("0 1; 1_0 5", "table point #2 '1_0 5': numbers expected"),            # float() read 10.0
    ("0 1; \u0661 2", "table point #2 '\u0661 2': numbers expected"),       # Arabic-Indic one
    ("0\u20281", "table point #1 '0\\u20281': expected 'time value'"),    # str.split() took U+2028 for a blank
    ("0\x0b1", "table point #1 '0\\x0b1': expected 'time value'"),
    ("0 " + "7" * 100 + "x", f"table point #1 {repr('0 ' + '7' * 100 + 'x')[:80]}... (103 characters): "
                              "numbers expected"),
])
def test_the_fmu_table_text_reads_the_same_number_syntax(text, message):
    """fmu_sources/servo/signal_shapes.parse_table (an SSP archive's TableSignal parameter)."""
    from fmu_sources.servo.signal_shapes import format_table, parse_table
    with pytest.raises(ValueError) as exc:
        parse_table(text)
    assert str(exc.value) == message
    times, values = [0.1, 1 / 3, 2.0], [-1e-300, 2 / 3, 5e20]
    assert parse_table(format_table(times, values).replace("; ", ";\r\n")) == (times, values)


# ------------------------------------------------------------------ the one-pass read of the common table
ONE_PASS_TABLES = [
    "time,value\n0,1\n0.5,2\n1,3\n", "0,1\n0.5,2\n1,3", "t,y\r\n0,1\r\n2.5e-1,-2\r\n", "t,y\r0,1\r1,2\r",
    "0,1\n1,2\n2,3\n3,4\n4,5\n5,6\n6,7\n", "0,1\n1,2\n2,3\n3,4\n4,5\n5,6\n6,7\n7,8\n",   # at the limit, one beyond
    "t,y\n0,1\n1,2\n2,3\n3,4\n4,5\n5,6\n6,7\n7,8\n8,9\n",        # a header, beyond the limit
    "0,1\n1,2\n2,3\n3,4\n4,5\n5,6\n6,inf\n7,8\n",                 # beyond the limit after a non-finite row
    "0,1\n1,2\n2,3\n3,4\n4,5\n5,6\n6,7\n7,inf\n",                 # the row beyond the limit non-finite
    "t,y\n0,1\n0,2\n", "t,y\n0,1\n-0.5,2\n", "t,y\n-0.0,1\n0.0,2\n", "t,y\n0,1e400\n", "t,y\n0,1\n1,.\n",
    "t,y\n0,1\n1,1e\n", "t,y\n0,1\n1,+-2\n", "t,y\n+.5,5.\n1E2,-3e+02\n", "t,y\n0,1,2\n", "t,y\n0\n1,2\n",
    "t,y\n0,1\n\n1,2\n", "t,y\n0,1\n1,2\n\n", "t,y\n", "t,y\n0,1\n1,2#c\n", "# c\n0,1\n", "0,1 \n1,2\n",
    '"t","y"\n0,1\n', "t,y,z\n0,1\n", "0x1,2\n", "1_0,2\n", "t,y\n0,1\n1,2\n1,3\n",
]


@pytest.mark.parametrize("text", ONE_PASS_TABLES)
def test_the_one_pass_read_gives_the_row_by_row_reads_rows_and_refusals(tmp_path, monkeypatch, text):
    """cosim.signals._read_plain_table reads the common table (a header, then number,number rows)
    in one pass: the same arrays, or the same refusal, as the row-by-row read (here with a limit
    of 7 rows)."""
    from cosim import signals
    monkeypatch.setattr(signals, "MAX_TABLE_ROWS", 7)
    p = _table(tmp_path, text)

    def outcome():
        try:
            t, v = load_table_csv(p)
            return [x.hex() for x in t.tolist()], [x.hex() for x in v.tolist()], t.dtype, v.dtype
        except ConfigError as e:
            return str(e)

    fast = outcome()
    monkeypatch.setattr(signals, "_read_plain_table", lambda path, text: None)
    assert fast == outcome()


def test_the_one_pass_read_takes_the_common_tables(tmp_path, monkeypatch):
    """(Else the test above compares the row-by-row read with itself.)"""
    from cosim import signals
    for text in ONE_PASS_TABLES[:4]:
        assert signals._read_plain_table(tmp_path / "x.csv", text) is not None, text
    monkeypatch.setattr(signals, "MAX_TABLE_ROWS", 7)
    with pytest.raises(ConfigError, match=r"x.csv:9: more than 7 data rows"):
        signals._read_plain_table(tmp_path / "x.csv", "t,y\n" + "".join(f"{k},0\n" for k in range(9)))
