"""Seeded fuzzing of the four untrusted inputs: system files (TOML, JSON), SSP archives, table
CSV files and the Python API's arguments (the helpers: tests/fuzz/, the longer campaign:
benchmarks/fuzz_campaign.py, docs/fuzzing.md).

Every damaged input must end in one of the documented ways: accepted (and run), refused
before anything ran with one line (ConfigError, ``cosim: error: ...`` and exit 2), or a
documented run failure (SimulationError or BuildError, exit 1) -- never an internal error,
a traceback, a refusal of several lines, a hang or a file written outside the case's
folder; and a system whose damage left an input unconnected runs with a
``cosim: warning:`` naming that input.

Most damaged inputs are refused before anything runs, so most cases are checked in-process
(``cosim.prepare``, about 50 ms each); a seeded sample and the FIFO and device cases go
through the ``cosim`` command (about a second each). The numbers of cases are fixed and
every case is reproducible from its format and seed (``python benchmarks/fuzz_campaign.py
--case toml-17`` prints it and its outcome).
"""
from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, Phase, given, settings

from fuzz.api_cases import FUNCTIONS, api_call, check_api_call, make_good_run
from fuzz.corpus import FMU_MODELS, STOP_TIME, build_corpus
from fuzz.mutators import FORMATS, make_case
from fuzz.report import text_report
from fuzz.runner import Workspace

#: in-process cases per format (seeds 0..N-1)
IN_PROCESS = {"toml": 140, "json": 90, "ssp": 100, "csv": 70}
#: cases through the command per format: the first CLI_ONLY cases that read a FIFO or a device
#: and the first OTHERS others, from seed 10000 on
CLI_ONLY, OTHERS = 2, 3
#: hypothesis examples per API function
API_EXAMPLES = {"run": 35, "compare_controllers": 12, "parameter_sweep": 10, "load": 35, "export_ssp": 25}


@pytest.fixture(scope="module")
def ws(tmp_path_factory, fmu_path):
    base = tmp_path_factory.mktemp("fuzz")
    root = base / "root"
    fmus = root / "fmus"
    fmus.mkdir(parents=True)
    for m in FMU_MODELS:
        (fmus / f"{m}.fmu").write_bytes(fmu_path(m).read_bytes())
    corpus = build_corpus(root / "corpus", fmus)
    make_good_run(corpus.folder, fmus)
    ws = Workspace(root, fmus, corpus)
    yield ws
    ws.close()


@pytest.mark.parametrize("fmt", FORMATS)
def test_damaged_files_in_process(ws, fmt):
    outcomes = []
    for seed in range(IN_PROCESS[fmt]):
        case = make_case(ws.corpus, fmt, seed, ws.root)
        if not case.cli_only:
            outcomes.append(ws.check_in_process(case))
    assert len(outcomes) > IN_PROCESS[fmt] * 0.8
    results = {o.result for o in outcomes}
    assert "refused" in results, results          # the mutations damage, and the damage is seen
    assert not [o for o in outcomes if o.violations], text_report(outcomes)


def cli_cases(ws, fmt):
    """The first CLI_ONLY cases from seed 10000 on that read a FIFO or a device (none for SSP:
    an archive in a FIFO's place is test_fifo_and_device_as_system_do_not_hang), the others
    up to CLI_ONLY + OTHERS."""
    only, others = [], []
    for seed in range(10_000, 10_300):
        case = make_case(ws.corpus, fmt, seed, ws.root)
        (only if case.cli_only else others).append(case)
        if len(only) >= CLI_ONLY and len(others) >= OTHERS:
            break
    only = only[:CLI_ONLY]
    return only + others[:CLI_ONLY + OTHERS - len(only)]


@pytest.mark.parametrize("fmt", FORMATS)
def test_damaged_files_through_the_command(ws, fmt):
    outcomes = [ws.check_cli(case) for case in cli_cases(ws, fmt)]
    assert not [o for o in outcomes if o.violations], text_report(outcomes)


@pytest.mark.parametrize("what", ["fifo.toml", "fifo.json", "fifo.ssp", "/dev/zero", "zero.ssp", "zero.toml"])
def test_fifo_and_device_as_system_do_not_hang(ws, what):
    """A named pipe nobody writes to, /dev/zero, or a link to it as --system: refused, at once."""
    d = ws.make_dirs(f"special-{what.strip('/').replace('/', '_')}")
    try:
        if what.startswith("fifo"):
            os.mkfifo(d.input / what)
            system = str(d.input / what)
        elif what.startswith("zero"):
            os.symlink("/dev/zero", d.input / what)
            system = str(d.input / what)
        else:
            system = what
        args = [*ws.command_base(), "run", "--system", system, "--stop-time", str(STOP_TIME), "--no-figures",
                "--out", str(d.out)]
        out = ws.run_command(args, d, timeout=30)
        assert out.ok and out.exit == 2, out.summary() + "\n" + out.stderr
    finally:
        ws.remove(d)


@pytest.mark.parametrize("func", FUNCTIONS)
def test_api_arguments(ws, func):
    """Hostile keyword arguments: the call returns or raises a cosim.CosimError (one line)."""
    outcomes = []

    @settings(max_examples=API_EXAMPLES[func], derandomize=True, database=None, deadline=None,
              phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck))
    @given(kwargs=api_call(func))
    def one(kwargs):
        outcomes.append(check_api_call(ws, func, kwargs, f"api-{func}-{len(outcomes)}"))

    one()
    assert len(outcomes) >= API_EXAMPLES[func] // 2
    assert not [o for o in outcomes if o.violations], text_report(outcomes)


def test_the_checks_see_what_they_look_for(ws):
    """The runner itself: a command that writes outside its folder, prints a traceback and a
    refusal of two lines, or never ends, is reported for each (else the suite proves nothing)."""
    d = ws.make_dirs("self-test")
    try:
        escape = ws.root / "ESCAPED_self_test"
        script = (f"import sys; open({str(escape)!r}, 'w').close(); "
                  "sys.stderr.write('Traceback (most recent call last):\\ncosim: error: two\\nlines\\n'); sys.exit(2)")
        out = ws.run_command([ws.command_base()[0], "-c", script], d, timeout=30)
        kinds = {v.kind for v in out.violations}
        assert {"write outside folder", "traceback", "multi-line refusal"} <= kinds, out.summary()
        assert not escape.exists() or escape.unlink() is None
        out = ws.run_command([ws.command_base()[0], "-c", "import time; time.sleep(30)"], d, timeout=1)
        assert [v.kind for v in out.violations] == ["hang"], out.summary()
        out, _ = ws.call(d, lambda: int("x"))
        assert [v.kind for v in out.violations] == ["internal error"], out.summary()
        assert out.violations[0].where.startswith("tests/test_fuzz_inputs.py:<lambda>")
    finally:
        ws.remove(d)
