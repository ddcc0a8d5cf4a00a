#!/usr/bin/env python3
"""Run the test suite as the README's quick start runs it and record what it took.

    python benchmarks/suite_time.py                  # the whole suite -> benchmarks/results/suite.json
    python benchmarks/suite_time.py --quick --out F  # one small test file -> F (checks this script)

The command is the README's (``python -m pytest -q -n auto``: on every core). The record holds the counts (tests, passed, skipped with their reasons, failed), the wall time
of the pytest process, the machine's cores and load average before the run, the commit and the
date. ``docs/update_readme.py`` writes the README's sentence about the suite from it, so the
numbers the README gives are the numbers of a run, never typed. Run it on a quiet machine, on a
clean clone (``git clone . /tmp/c && cd /tmp/c && python benchmarks/suite_time.py``): the first
run of a clone also builds the FMUs and compiles the models' modules.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "benchmarks" / "results" / "suite.json"
QUICK_TESTS = ["tests/test_boundary.py"]
#: how many of the slowest tests the record lists (where to look first when the suite grows slow)
SLOWEST = 25


def _commit() -> str:
    p = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    return p.stdout.strip() if p.returncode == 0 else "unknown"


def junit_counts(xml_path: Path) -> dict:
    """Tests, passed, failed, skipped (reason -> count) and the slowest tests (id -> seconds,
    the call alone: a module's shared fixtures count in its first test) of a pytest JUnit XML file."""
    root = ET.parse(xml_path).getroot()
    tests = failed = 0
    skipped: dict = {}
    times = {}
    for case in root.iter("testcase"):
        tests += 1
        times[f"{case.get('classname')}::{case.get('name')}"] = float(case.get("time") or 0.0)
        if case.find("failure") is not None or case.find("error") is not None:
            failed += 1
        skip = case.find("skipped")
        if skip is not None:
            reason = (skip.get("message") or "skipped").strip()
            skipped[reason] = skipped.get(reason, 0) + 1
    n_skipped = sum(skipped.values())
    slowest = dict(sorted(times.items(), key=lambda kv: -kv[1])[:SLOWEST])
    return {"tests": tests, "passed": tests - failed - n_skipped, "failed": failed, "skipped": skipped,
            "slowest_s": {k: round(v, 1) for k, v in slowest.items()}}


def readme_test_args(readme: Path = ROOT / "README.md") -> list:
    """The arguments after ``pytest`` of the test line of the README's quick start (the line
    ``.ci/run`` runs): ``["-q", "-n", "auto"]``."""
    text = readme.read_text(encoding="utf-8")
    start = text.find("## Quick start")
    block = re.search(r"^```[^\n]*\n(.*?)^```", text[start:], re.S | re.M) if start >= 0 else None
    for line in (block.group(1).splitlines() if block else []):
        words = shlex.split(line)
        if "pytest" in words:
            return words[words.index("pytest") + 1:]
    raise SystemExit("suite_time: no pytest line in the README's quick start")


def compile_cache_state() -> str:
    """``"filled"`` when the models' compile cache (``cosim.build.compile_cache_dir``) holds
    compiled modules already (the suite then compiles none of the built-in models' modules),
    else ``"empty"`` (a fresh machine's first run: every module is compiled)."""
    sys.path.insert(0, str(ROOT))
    try:
        from cosim.build import compile_cache_dir
    finally:
        sys.path.pop(0)
    folder = compile_cache_dir()
    return "filled" if folder.is_dir() and any(p.is_file() and not p.name.startswith(".") for p in folder.iterdir()) \
        else "empty"


def run_suite(test_args: list) -> dict:
    """The README's test command (:func:`readme_test_args`) with ``test_args``; the record of the run."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    cache = compile_cache_state()
    with tempfile.TemporaryDirectory(prefix="suite_time_") as tmp:
        xml = Path(tmp) / "junit.xml"
        start = time.perf_counter()
        readme_args = readme_test_args()
        p = subprocess.run([sys.executable, "-m", "pytest", *readme_args, "-p", "no:cacheprovider",
                            f"--junitxml={xml}", *test_args], cwd=ROOT)
        wall = time.perf_counter() - start
        if not xml.exists():
            raise SystemExit(f"suite_time: pytest exited {p.returncode} without a report")
        counts = junit_counts(xml)
    return {**counts, "command": shlex.join(["python", "-m", "pytest", *readme_args]), "compile_cache": cache,
            "exit_code": p.returncode, "wall_s": round(wall, 1), "cores": os.cpu_count(),
            "load_before": None if load is None else round(load, 2), "commit": _commit(),
            "date": datetime.date.today().isoformat(), "python": sys.version.split()[0]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=f"run {' '.join(QUICK_TESTS)} only (needs --out)")
    parser.add_argument("--out", type=Path, help=f"where the record goes (default {RECORD.relative_to(ROOT)})")
    args = parser.parse_args(argv)
    if args.quick and args.out is None:
        parser.error("--quick needs --out (a quick run must not replace the committed record)")
    record = run_suite(QUICK_TESTS if args.quick else [])
    out = args.out or RECORD
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"{record['tests']} tests, {record['passed']} passed, {sum(record['skipped'].values())} skipped, "
          f"{record['failed']} failed in {record['wall_s']:.0f} s -> {out}")
    return 0 if record["exit_code"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
