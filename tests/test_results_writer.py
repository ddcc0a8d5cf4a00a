"""results.csv written by a writer process (cosim.results_writer) holds the bytes the recorder
writes itself, loses nothing the run handed over (Ctrl-C at the writer, a parent that dies),
and a writer that fails fails the run with its own one-line message."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from cosim import results_writer
from cosim.recorder import CsvRecorder
from cosim.results_writer import ENV_WRITER, MIN_VALUES, ResultsWriter, use_writer

COLUMNS = ["time", "a", "b", "c"]
SPECIAL = [0.0, -0.0, 1.0, -1.5, 1e-320, 5e-324, 1.7976931348623157e308, math.inf, -math.inf, math.nan,
           0.1, 1 / 3, 123456789012345678.0, 2.5e-5, 7]


def _write(path, rows, writer: str, block: int, monkeypatch):
    monkeypatch.setenv(ENV_WRITER, writer)
    with CsvRecorder(path, COLUMNS, block, expected_rows=len(rows)) as rec:
        assert (rec._writer is not None) == (writer == "1")
        for row in rows:
            o = rec.next_row()
            rec.buf[o:o + len(row)] = row
            rec.commit()
    return rec


@pytest.mark.parametrize("block", [1, 7, 500])
def test_same_bytes_as_the_recorder_writes_itself(tmp_path, monkeypatch, block):
    rng = np.random.default_rng(block)
    values = list(rng.standard_normal(4 * 1200) * 10.0 ** rng.integers(-12, 12, 4 * 1200)) + SPECIAL * 4
    values = [float(v) if not isinstance(v, int) else v for v in values]
    rows = [values[i:i + 4] for i in range(0, len(values) - 3, 4)]
    rec = _write(tmp_path / "w.csv", rows, "1", block, monkeypatch)
    _write(tmp_path / "p.csv", rows, "0", block, monkeypatch)
    assert (tmp_path / "w.csv").read_bytes() == (tmp_path / "p.csv").read_bytes()
    assert (tmp_path / "w.csv").read_text().count("\n") == len(rows) + 1
    assert rec.writer_cpu_s > 0.0          # the writer's own CPU time, for budgets


def test_a_run_through_the_writer_is_the_run(tmp_path, monkeypatch, fmu_path):
    """The paper scenario's results.csv and measures with and without the writer."""
    import cosim
    fmu_dir = tmp_path / "fmus"
    fmu_dir.mkdir()
    for model in ("DCMotor", "AFSMC"):
        (fmu_dir / f"{model}.fmu").write_bytes(fmu_path(model).read_bytes())
    out = {}
    for w in ("1", "0"):
        monkeypatch.setenv(ENV_WRITER, w)
        out[w] = cosim.run(stop_time=1.5, fmu_dir=fmu_dir, out=tmp_path / f"run{w}", figures=False)
    assert (tmp_path / "run1" / "results.csv").read_bytes() == (tmp_path / "run0" / "results.csv").read_bytes()
    m = [json.loads((tmp_path / f"run{w}" / "metrics.json").read_text()) for w in ("1", "0")]
    for d in m:
        d.pop("wall_time_s")
    assert m[0] == m[1]


def test_when_a_writer_is_used(monkeypatch):
    monkeypatch.setenv(ENV_WRITER, "0")
    assert not use_writer(10 ** 9, 20)
    monkeypatch.setenv(ENV_WRITER, "1")
    assert use_writer(1, 1)
    monkeypatch.delenv(ENV_WRITER)
    assert not use_writer(MIN_VALUES // 20 - 1, 20)      # too short to pay for a process
    monkeypatch.setattr("cosim.processes.idle_cpus", lambda: 0.4)
    assert not use_writer(10 ** 6, 20)                  # no idle core: the run formats its rows
    monkeypatch.setattr("cosim.processes.idle_cpus", lambda: 1.0)
    assert use_writer(10 ** 6, 20)
    monkeypatch.setattr("sys.executable", "/opt/somehost/bin/fmi_host")     # Python embedded in a host
    assert not use_writer(10 ** 6, 20)
    assert ResultsWriter.start("unused.csv", 3) is None


def test_a_value_of_the_variable_other_than_0_or_1_is_ignored_in_one_line(monkeypatch, capsys):
    from cosim import processes
    monkeypatch.setattr(processes, "_WARNED", set())
    monkeypatch.setattr("cosim.processes.idle_cpus", lambda: 1.0)
    monkeypatch.setenv(ENV_WRITER, "yes")
    assert use_writer(10 ** 6, 20)                      # the default rule: an idle core, a long run
    assert not use_writer(1, 1)
    assert capsys.readouterr().err == ("cosim: warning: $COSIM_RESULTS_WRITER = 'yes' is not 0 or 1; "
                                       "ignored (the default applies)\n")


def test_no_writer_without_the_size_of_the_run(tmp_path, monkeypatch):
    """Other callers of CsvRecorder (a sweep's cases, which run in parallel) write themselves."""
    monkeypatch.setenv(ENV_WRITER, "1")
    with CsvRecorder(tmp_path / "r.csv", COLUMNS) as rec:
        assert rec._writer is None


def test_ctrl_c_at_the_writer_loses_nothing(tmp_path):
    path = tmp_path / "r.csv"
    path.write_text("time,a\n")
    w = ResultsWriter.start(path, 2)
    w.send([0.0, 1.0, 0.5, 2.0], 2)
    time.sleep(0.3)                                    # started and waiting for input
    os.kill(w._proc.pid, signal.SIGINT)
    os.kill(w._proc.pid, signal.SIGTERM)
    w.send([1.0, 3.0], 1)
    w.close()
    assert path.read_text() == "time,a\n0,1\n0.5,2\n1,3\n"


def test_a_parent_that_dies_keeps_the_rows_it_handed_over(tmp_path):
    path = tmp_path / "r.csv"
    script = textwrap.dedent(f"""
        import os
        os.environ["{ENV_WRITER}"] = "1"
        from cosim.recorder import CsvRecorder
        rec = CsvRecorder({str(path)!r}, ["time", "a"], 10, expected_rows=100)
        print(rec._writer._proc.pid, flush=True)
        for k in range(35):            # three full blocks handed over, five rows not yet
            o = rec.next_row()
            rec.buf[o:o + 2] = [k * 0.1, float(k)]
            rec.commit()
        os._exit(3)                    # no close, no flush
    """)
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert p.returncode == 3, p.stderr
    child = int(p.stdout.split()[0])
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:             # the writer ends at the end of its input
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail("the writer outlived its parent")
    lines = path.read_text().splitlines()
    assert lines[0] == "time,a" and len(lines) == 31
    assert lines[-1] == "%.17g,%.17g" % (29 * 0.1, 29.0)


def test_a_failing_writer_fails_the_recorder_with_its_message(tmp_path, monkeypatch):
    monkeypatch.setattr(results_writer, "_CHILD", "import sys\nsys.stdin.buffer.read(4)\n"
                        "sys.stderr.write('cannot write results.csv: No space left on device\\n')\nsys.exit(1)\n")
    monkeypatch.setenv(ENV_WRITER, "1")
    rec = CsvRecorder(tmp_path / "r.csv", ["time", "a"], 2, expected_rows=100)
    with pytest.raises(OSError, match="results writer .*No space left on device"):
        for k in range(5000):                          # a send fails once the writer is gone
            o = rec.next_row()
            rec.buf[o:o + 2] = [k * 1.0, 1.0]
            rec.commit()
        rec.close()
    rec.close()                                        # idempotent, the writer reaped
    assert rec._writer is None


def test_a_failing_writer_fails_the_run_in_one_line(tmp_path, fmu_path):
    from cli_helpers import cli_env, copy_fmus
    fmu_dir = copy_fmus(tmp_path / "fmus", fmu_path, ("DCMotor", "AFSMC"))
    child = ("import sys\nsys.stdin.buffer.read()\n"
             "sys.stderr.write('cannot write results.csv: No space left on device\\n')\nsys.exit(1)\n")
    probe = (f"import sys\nfrom cosim import results_writer\nresults_writer._CHILD = {child!r}\n"
             "from cosim.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    p = subprocess.run([sys.executable, "-c", probe, "run", "--no-figures", "--stop-time", "1", "--out",
                        str(tmp_path / "run")], capture_output=True, text=True, cwd=tmp_path,
                       env=cli_env(fmu_dir, tmp_path, **{ENV_WRITER: "1"}), timeout=600)
    assert p.returncode == 1
    assert p.stderr.strip().splitlines() == [
        f"cosim: error: {tmp_path / 'run' / 'results.csv'}: the results writer failed: cannot write results.csv: "
        "No space left on device (output so far in run)"]
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["status"] == "failed"
