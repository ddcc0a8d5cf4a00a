"""What drawing a run's figures costs, and where it goes (issue 33, item 4: `cosim run` under a second).

    python benchmarks/figure_cost.py [--repeats 5] [--no-callgrind] [--before-src DIR] [--quick] [--out benchmarks/results]

A paper run (``cosim run --no-figures``, the FMUs of ``$COSIM_FMU_DIR`` or the user's cache)
gives the results.csv the figures are drawn from; then:

1. **Instructions** (``valgrind --tool=callgrind``, main thread, ``PYTHONHASHSEED=0``; skipped
   without valgrind or with ``--no-callgrind``): fresh processes that stop after each stage of
   a figure worker, numpy and :mod:`cosim.plots` imported first (as the forked worker has
   them): matplotlib's import, the warm-up figure (:func:`cosim.figure_worker._warm_up`),
   reading the results (:func:`cosim.plots.prepare_figures`), drawing and writing the five
   figures; each stage is the difference of two counts. The drawing is counted twice: as the
   product does it (PNG encoded by :mod:`cosim.png`) and with every file written by
   matplotlib's ``savefig`` (Pillow's encoder). With ``--before-src DIR`` (a ``git archive``
   of an earlier commit, its name in ``DIR/.commit``) the same stages with that tree's code.
2. **CPU time, in this process** (``time.process_time``, the fastest of ``--repeats``, after
   the warm-up): per figure, laying it out (:func:`cosim.plots.build_figure`) and writing it (drawing and
   encoding); and the encoding alone of each figure's pixels, by :func:`cosim.png.encode_rgba`
   and by Pillow at the same zlib level, with the sizes of the files.

Instruction counts do not depend on the machine's load; CPU times do, a little (the load is
recorded). Writes ``figure_cost.json`` and ``figure_cost.md`` into ``--out``.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

#: what the counted process does after numpy and cosim.plots: stage k does stages 1..k
STAGES = ("matplotlib imported", "warm-up figure drawn", "results read", "five figures drawn and written")
PILLOW = "five figures drawn and written, savefig (Pillow)"
STAGE_CODE = """
import os, sys
root, stage, pillow, csv, out = ARGS
sys.path.insert(0, root)
import numpy, cosim.plots as plots
from cosim.system_files import load_builtin_system
system = load_builtin_system()
figures = plots.with_measure_window(system.figures, system.metrics)
subtitle = plots.run_subtitle(system.name, {"plant": "DCMotor", "controller": "AFSMC"})
if stage >= 1:
    from matplotlib.backends import backend_agg
    from matplotlib import figure
if stage >= 2:
    from cosim.figure_worker import _warm_up
    _warm_up()
if stage >= 3:
    parts = plots.prepare_figures(figures, csv)
if stage >= 4:
    if pillow:
        import cosim.png
        cosim.png.save_options = lambda fig, options: None      # every file through savefig
    for f, p in zip(figures, parts):
        plots.draw_figure(f, p, out, subtitle=subtitle)
os._exit(0)
"""


def paper_results(folder: Path) -> Path:
    """A results.csv of the paper run, written by ``cosim run --no-figures`` into ``folder``."""
    run = folder / "paper"
    subprocess.run([sys.executable, "-m", "cosim", "run", "--no-figures", "--out", str(run)], check=True,
                   capture_output=True, cwd=str(folder), env={**os.environ, "PYTHONPATH": str(ROOT)})
    return run / "results.csv"


def count(stage: int, pillow: bool, csv: Path, out: Path, tmp: Path, src: Path = ROOT) -> int:
    """Instructions of the main thread of one process that stops after ``stage``, running
    the ``cosim`` of the tree ``src``."""
    from budget import _callgrind_main_thread
    code = f"ARGS = {(str(src), stage, pillow, str(csv), str(out))!r}\n" + STAGE_CODE
    main = _callgrind_main_thread(code, tmp / f"cg.{stage}.{int(pillow)}.{abs(hash(str(src)))}")
    if isinstance(main, str):
        raise RuntimeError(f"callgrind run of stage {stage} failed: {main}")
    for line in main.read_text().splitlines():
        if line.startswith(("summary:", "totals:")):
            return int(line.split()[1])
    raise RuntimeError(f"no total in {main}")


def instructions(csv: Path, tmp: Path, src: Path = ROOT) -> dict:
    """The stages' instructions with the ``cosim`` of ``src`` (another tree: the Pillow
    variant is not counted, its figures are written as that tree writes them)."""
    out = tmp / "figures"
    out.mkdir(exist_ok=True)
    counts = {(k, False): count(k, False, csv, out, tmp, src) for k in range(len(STAGES) + 1)}
    stages = {name: counts[(k + 1, False)] - counts[(k, False)] for k, name in enumerate(STAGES)}
    if src == ROOT:
        counts[(len(STAGES), True)] = count(len(STAGES), True, csv, out, tmp)
        stages[PILLOW] = counts[(len(STAGES), True)] - counts[(len(STAGES) - 1, False)]
    return {"before the stages": counts[(0, False)], "stages": stages}


def cpu_times(csv: Path, tmp: Path, repeats: int) -> list[dict]:
    import numpy as np
    from PIL import Image

    from cosim import plots, png
    from cosim.figure_worker import _warm_up
    from cosim.system_files import load_builtin_system
    _warm_up()                              # matplotlib imported: the first figure's times are its own
    system = load_builtin_system()
    figures = plots.with_measure_window(system.figures, system.metrics)
    subtitle = plots.run_subtitle(system.name, {"plant": "DCMotor", "controller": "AFSMC"})
    parts = plots.prepare_figures(figures, csv)
    rows = []
    for f, p in zip(figures, parts):
        best = {"layout": 1e9, "write": 1e9, "encode cosim.png": 1e9, "encode Pillow": 1e9}
        for _ in range(repeats):
            t0 = time.process_time()
            fig = plots.build_figure(f, p, subtitle)
            t1 = time.process_time()
            plots.save_figure(fig, tmp / f.file, dpi=120, pil_kwargs={"compress_level": plots.PNG_COMPRESS_LEVEL})
            t2 = time.process_time()
            pixels = np.asarray(fig.canvas.buffer_rgba())
            t3 = time.process_time()
            ours = png.encode_rgba(pixels, dpi=120, level=plots.PNG_COMPRESS_LEVEL)
            t4 = time.process_time()
            buf = io.BytesIO()
            Image.fromarray(pixels).save(buf, format="png", compress_level=plots.PNG_COMPRESS_LEVEL)
            t5 = time.process_time()
            for key, dt in (("layout", t1 - t0), ("write", t2 - t1), ("encode cosim.png", t4 - t3),
                            ("encode Pillow", t5 - t4)):
                best[key] = min(best[key], dt)
        rows.append({"figure": f.file, "pixels": f"{pixels.shape[1]} x {pixels.shape[0]}",
                     **{k: round(v * 1e3, 2) for k, v in best.items()},
                     "KiB cosim.png": round(len(ours) / 1024, 1), "KiB Pillow": round(len(buf.getvalue()) / 1024, 1)})
    return rows


def _label(src: Path) -> str:
    commit = src / ".commit"
    return f"commit `{commit.read_text().strip()}`" if commit.is_file() else f"`{src}`"


def render(data: dict) -> str:
    lines = ["# What drawing a run's figures costs", "",
             f"Generated by `benchmarks/figure_cost.py` on {data['when']} ({data['cpus']} CPUs, Python "
             f"{data['python']}, matplotlib {data['matplotlib']}, load average {data['load'][0]:.1f} at the start, "
             f"{data['load'][1]:.1f} at the end). The paper scenario's five figures, drawn from one results.csv "
             "at 120 dpi.", ""]
    ins, before = data.get("instructions"), data.get("before")
    if isinstance(ins, dict):
        b = before["stages"] if isinstance(before, dict) else {}
        lines += ["## Instructions (callgrind, main thread)", "",
                  f"Before the stages (Python, numpy, cosim.plots, the system): {ins['before the stages'] / 1e9:.2f} G.", ""]
        if b:
            lines += [f"Before: the same stages run by the `cosim` of {data['before_label']}.", "",
                      "| stage | G instructions | before | after / before |", "| --- | --- | --- | --- |"]
            lines += [f"| {k} | {v / 1e9:.2f} | " + (f"{b[k] / 1e9:.2f} | {v / b[k]:.2f} |" if k in b else "| |")
                      for k, v in ins["stages"].items()]
        else:
            lines += ["| stage | G instructions |", "| --- | --- |"]
            lines += [f"| {k} | {v / 1e9:.2f} |" for k, v in ins["stages"].items()]
        lines.append("")
    else:
        lines += [f"Instructions: {ins}", ""]
    lines += ["## CPU time per figure (ms, the fastest of "
              f"{data['repeats']})", "",
              "| figure | pixels | layout | write (draw + encode) | encode, cosim.png | encode, Pillow | KiB, cosim.png | KiB, Pillow |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in data["cpu"]:
        lines.append(f"| {r['figure']} | {r['pixels']} | {r['layout']:.1f} | {r['write']:.1f} | "
                     f"{r['encode cosim.png']:.1f} | {r['encode Pillow']:.1f} | {r['KiB cosim.png']} | {r['KiB Pillow']} |")
    total = {k: sum(r[k] for r in data["cpu"]) for k in ("layout", "write", "encode cosim.png", "encode Pillow")}
    lines += [f"| all five | | {total['layout']:.1f} | {total['write']:.1f} | {total['encode cosim.png']:.1f} | "
              f"{total['encode Pillow']:.1f} | | |", ""]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-callgrind", action="store_true", help="skip the instruction counts")
    ap.add_argument("--before-src", type=Path, default=None,
                    help="a tree of an earlier commit (git archive): its stages counted too")
    ap.add_argument("--quick", action="store_true", help="one repeat, no instruction counts (a check that it runs)")
    ap.add_argument("--out", type=Path, default=None, help="default: benchmarks/results")
    args = ap.parse_args(argv)
    if args.out is None:
        if args.quick:
            ap.error("--quick needs --out (a quick run must not replace the committed record)")
        args.out = HERE / "results"
    import matplotlib
    repeats = 1 if args.quick else max(1, args.repeats)
    load0 = os.getloadavg()[0]
    tmp = Path(tempfile.mkdtemp(prefix="figure-cost-"))
    before = None
    try:
        csv = paper_results(tmp)
        if args.quick or args.no_callgrind:
            ins = "not counted (--quick or --no-callgrind)"
        elif shutil.which("valgrind") is None:
            ins = "not counted: valgrind not found"
        else:
            ins = instructions(csv, tmp)
            if args.before_src is not None:
                before = instructions(csv, tmp, args.before_src.resolve())
        cpu = cpu_times(csv, tmp, repeats)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    data = {"when": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(), "python": platform.python_version(),
            "matplotlib": matplotlib.__version__, "load": [load0, os.getloadavg()[0]], "repeats": repeats,
            "instructions": ins, "before": before, "cpu": cpu,
            "before_label": _label(args.before_src) if args.before_src is not None else None}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "figure_cost.json").write_text(json.dumps(data, indent=1) + "\n")
    (args.out / "figure_cost.md").write_text(render(data))
    print(render(data))
    return 0


if __name__ == "__main__":
    sys.exit(main())
