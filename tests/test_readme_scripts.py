"""Every script the README and the docs name runs from a clone, in a quick mode.

Each script is run as a user runs it (``python SCRIPT ...`` from the repository root, a
subprocess) with its quick options; the test checks that it succeeds, writes what it
says, and leaves the committed results (README, docs/, benchmarks/results/) untouched.
The quick options are the scripts' own (``--quick`` with ``--out``), so these runs check
the scripts' code paths; their numbers are not kept. The built-in FMUs come from the session's
builds (``COSIM_FMU_DIR``, or ``--fmu-dir`` where a script takes one), never built again here.
"""
from __future__ import annotations

import hashlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

from cli_helpers import cli_env, copy_fmus

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: script -> (quick arguments, files it must write) with {out} the test's output folder and {fmus}
#: the folder of the session's FMUs
QUICK = {
    "build_fmus.py": (["--out", "{out}/fmus", "ConstantSignal"], ["fmus/ConstantSignal.fmu"]),
    "docs/update_readme.py": (["--no-run", "--check"], []),
    "benchmarks/controller_design.py": (["--quick", "--stop-time", "2.5", "--out", "{out}/design.json"],
                                        ["design.json"]),
    "benchmarks/robustness_table.py": (["--quick", "--out", "{out}/robustness.md"], ["robustness.md"]),
    "docs/sweep_report.py": (["--quick", "--out", "{out}/sweep"],
                             ["sweep/sweep.md", "sweep/study_robustness/summary.csv",
                              "sweep/figures/montecarlo_histograms.png"]),
    "benchmarks/sweep_scaling.py": (["--quick", "--out", "{out}/scaling"], ["scaling/sweep_scaling.md"]),
    "benchmarks/run_benchmarks.py": (["--quick", "--out", "{out}/perf"], ["perf/perf.md", "perf/perf.json"]),
    "benchmarks/bench_floors.py": (["--quick", "--workers", "1", "--out", "{out}/bench"],
                                   ["bench/floors.md", "bench/floors.csv", "bench/tiny-test/scorecard.md"]),
    "benchmarks/afsmc_design_study.py": (["--quick"], []),
    "benchmarks/estimator_variants.py": (["--quick", "--out", "{out}/variants.md"],
                                         ["variants.md", "variants.json"]),
    "benchmarks/split_study.py": (["--quick", "--out", "{out}/split.md", "--figure", "{out}/split.png"],
                                  ["split.md"]),
    "benchmarks/window_spread.py": (["--quick", "--out", "{out}/spread.md"], ["spread.md", "spread.json"]),
    "benchmarks/fuzz_campaign.py": (["--cases", "10", "--cli-sample", "0", "--formats", "toml,json,csv,api",
                                     "--fmu-dir", "{fmus}", "--out", "{out}/fuzz.md"], ["fuzz.md"]),
    "docs/api_reference.py": (["--check"], []),
    "benchmarks/suite_time.py": (["--quick", "--out", "{out}/suite.json"], ["suite.json"]),
    "benchmarks/neighbour_load.py": (["--quick", "--out", "{out}/neighbour"], ["neighbour/neighbour_load.md"]),
    "benchmarks/fmi3_calls.py": (["--steps", "100", "--repeats", "1", "--models", "DCMotor"], []),
    "benchmarks/figure_cost.py": (["--quick", "--out", "{out}/figures"], ["figures/figure_cost.md"]),
    "examples/api_tour.py": (["{out}/tour", "--stop-time", "2.05"],
                             ["tour/tour.txt", "tour/paper/fig2_friction.png", "tour/compare/compare_tracking_error.png"]),
}


def named_scripts() -> set[str]:
    """Every ``python some/script.py`` the documents tell a reader to run."""
    names = set()
    for doc in DOCUMENTS:
        names |= set(re.findall(r"python3? ((?:[\w-]+/)*[\w-]+\.py)", doc.read_text()))
    return names


def _committed_state() -> dict:
    """Digest of every file a script could overwrite by mistake."""
    files = [ROOT / "README.md", *(ROOT / "docs").rglob("*"), *(ROOT / "benchmarks" / "results").rglob("*")]
    return {str(p.relative_to(ROOT)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files if p.is_file()}


def test_every_named_script_has_a_quick_run_here():
    names = named_scripts()
    assert "benchmarks/run_benchmarks.py" in names and "docs/sweep_report.py" in names   # the parser works
    assert names <= set(QUICK), f"scripts named in the docs without a quick run in this test: {names - set(QUICK)}"
    for script in QUICK:
        assert (ROOT / script).is_file(), script


@pytest.fixture(scope="module")
def script_fmus(tmp_path_factory, fmu_path):
    """The FMUs the scripts use: the cosim commands' and the fuzz campaign's (its cases copy
    every built-in model; without --fmu-dir it would build its own in a folder beside these)."""
    from fuzz.corpus import FMU_MODELS
    return copy_fmus(tmp_path_factory.mktemp("script_fmus"), fmu_path,
                     dict.fromkeys(("DCMotor", "AFSMC", "SMC", "PID", "Sensor", "SineSignal", *FMU_MODELS)))


def test_every_named_script_runs_in_quick_mode(tmp_path, script_fmus):
    """All scripts at once (each is mostly start-up and waiting; together they take about as
    long as the slowest one), each in its own output folder."""
    before = _committed_state()
    procs = {}
    for i, (script, (args, _)) in enumerate(sorted(QUICK.items())):
        out = tmp_path / f"s{i}"
        out.mkdir()
        procs[script] = (out, subprocess.Popen([sys.executable, script, *(a.format(out=out, fmus=script_fmus) for a in args)],
                                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                               env=cli_env(script_fmus)))
    problems = []
    for script, (out, proc) in procs.items():
        try:
            stdout, stderr = proc.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, stderr = proc.communicate()
            problems.append(f"{script}: no result within 300 s")
            continue
        if proc.returncode != 0:
            problems.append(f"{script} exited {proc.returncode}:\n{stdout[-1500:]}\n{stderr[-2500:]}")
            continue
        for name in QUICK[script][1]:
            if not ((out / name).is_file() and (out / name).stat().st_size > 0):
                problems.append(f"{script}: did not write {name}")
    assert not problems, "\n\n".join(problems)
    after = _committed_state()
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    assert not changed, f"the quick runs changed committed files: {changed}"


@pytest.mark.parametrize("script", ["benchmarks/run_benchmarks.py", "docs/sweep_report.py",
                                    "benchmarks/robustness_table.py", "benchmarks/sweep_scaling.py",
                                    "benchmarks/bench_floors.py", "benchmarks/figure_cost.py"])
def test_quick_mode_refuses_to_replace_the_committed_results(script):
    p = subprocess.run([sys.executable, script, "--quick"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--quick needs --out" in p.stderr
