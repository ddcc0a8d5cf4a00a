#!/usr/bin/env python3
"""Regenerate the generated sections of README.md from the code and from measurements.

    python docs/update_readme.py            # tables from metadata + run `cosim compare`
    python docs/update_readme.py --no-run   # tables from metadata + existing results only

Sections live between ``<!-- generated:NAME:start -->`` and ``<!-- generated:NAME:end -->``:

* ``fmus``: interface and parameter tables of every model, from the same Parameter and
  Port tables that register the FMI variables (tests/test_readme.py checks they match);
* ``results``: the measured AFSMC / SMC / PID table and the paper's figures, written by
  ``cosim compare`` into docs/results/compare/ (the figures are copied to docs/figures/);
* ``robustness``, ``performance``, ``sweep``, ``scaling``: the Markdown reports of the benchmark
  scripts (docs/results/robustness.md, benchmarks/results/perf.md, docs/results/sweep.md,
  benchmarks/results/sweep_scaling.md), if present.
"""
from __future__ import annotations

import argparse
import importlib
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
COMPARE = ROOT / "docs" / "results" / "compare"
FIGURES = ROOT / "docs" / "figures"
PAPER_FIGURES = ("fig2_friction.png", "fig3_load.png", "fig4_position.png", "fig5_tracking_error.png",
                 "fig6_control.png")
REPORTS = {"robustness": ROOT / "docs" / "results" / "robustness.md",
           "performance": ROOT / "benchmarks" / "results" / "perf.md",
           "sweep": ROOT / "docs" / "results" / "sweep.md",
           "scaling": ROOT / "benchmarks" / "results" / "sweep_scaling.md"}


def fmus_section() -> str:
    """Markdown tables of every model in fmu_sources/, generated from their metadata."""
    sys.path.insert(0, str(ROOT))
    from cosim.build import discover_models
    from fmu_sources.servo.documentation import markdown_parameter_table, markdown_ports_table

    parts = []
    for model in discover_models():
        cls = getattr(importlib.import_module(f"fmu_sources.{model}"), model)
        parts.append(f"### {model}\n\n{cls.DESCRIPTION}\n\n"
                     + markdown_ports_table(cls.INPUTS, cls.OUTPUTS) + "\n"
                     + (markdown_parameter_table(cls.PARAMETERS) if cls.PARAMETERS else "No parameters.\n"))
    return "\n".join(parts)


def results_section() -> str:
    """The comparison table and the paper's figures (AFSMC run) from docs/results/compare/."""
    table = (COMPARE / "comparison.md").read_text()
    figs = "\n".join(f"![{name[:-4]}](docs/figures/{name})" for name in PAPER_FIGURES)
    overlays = "\n".join(f"![{name[:-4]}](docs/figures/{name})"
                         for name in ("compare_tracking_error.png", "compare_control_input.png"))
    return ("Measured by `cosim compare` on the paper scenario (10 s, 1 ms step, measures over "
            "t >= 2 s; regenerate with `python docs/update_readme.py`):\n\n" + table
            + "\nThe paper's figures 2-6, from the AFSMC run:\n\n" + figs
            + "\n\nTracking error and control input of the three controllers:\n\n" + overlays + "\n")


def splice(text: str, name: str, body: str) -> str:
    start, end = f"<!-- generated:{name}:start -->", f"<!-- generated:{name}:end -->"
    pattern = re.compile(re.escape(start) + ".*?" + re.escape(end), re.S)
    if not pattern.search(text):
        raise SystemExit(f"README.md has no section {name!r}")
    return pattern.sub(lambda _: f"{start}\n{body.rstrip()}\n{end}", text)


def section(text: str, name: str) -> str:
    """The current body of a generated section (for tests)."""
    m = re.search(f"<!-- generated:{name}:start -->\n(.*?)\n<!-- generated:{name}:end -->", text, re.S)
    return m.group(1) if m else ""


#: for long reports, the subsections the README shows (the rest stays in the report file)
README_SUBSECTIONS = {"performance": ("Targets", "Budget", "Paper scenario: FMI and direct backends", "Memory",
                                      "What limits each target")}


def report_body(markdown: str, keep: tuple = ()) -> str:
    """A report file as a README subsection: its H1 title dropped (the README's H2 names
    it), every other heading one level down; with ``keep``, only the text before the
    first H2 and the H2 subsections titled in ``keep``."""
    lines = markdown.splitlines()
    if lines and lines[0].startswith("# "):
        lines = lines[1:]
    if keep:
        kept, on = [], True
        for line in lines:
            if line.startswith("## "):
                on = line[3:].strip() in keep
            if on:
                kept.append(line)
        lines = kept
    return "\n".join(("#" + line) if re.match(r"#+ ", line) else line for line in lines).strip() + "\n"


def run_compare() -> None:
    subprocess.run([sys.executable, "-m", "cosim", "compare", "--out", str(COMPARE)], check=True, cwd=ROOT)
    FIGURES.mkdir(parents=True, exist_ok=True)
    for name in PAPER_FIGURES:
        shutil.copy(COMPARE / "afsmc" / name, FIGURES / name)
    for name in ("compare_tracking_error.png", "compare_control_input.png"):
        shutil.copy(COMPARE / name, FIGURES / name)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-run", action="store_true", help="do not run cosim compare")
    args = parser.parse_args(argv)
    if not args.no_run:
        run_compare()
    text = README.read_text()
    text = splice(text, "fmus", fmus_section())
    if (COMPARE / "comparison.md").exists():
        text = splice(text, "results", results_section())
    for name, path in REPORTS.items():
        if path.exists() and f"<!-- generated:{name}:start -->" in text:
            body = report_body(path.read_text(), README_SUBSECTIONS.get(name, ()))
            if name in README_SUBSECTIONS:
                body += f"\nThe full report (plant accuracy for every integrator setting, libcosim runs, "\
                        f"profile): `{path.relative_to(ROOT)}`.\n"
            text = splice(text, name, body)
    README.write_text(text)
    print(f"updated {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
