"""The longer fuzz campaign over the four untrusted inputs, and its markdown report.

    python benchmarks/fuzz_campaign.py                             # 1200 cases, seed 0 -> docs/results/fuzz_campaign.md
    python benchmarks/fuzz_campaign.py --cases 200 --seed 3 --out /tmp/fuzz.md
    python benchmarks/fuzz_campaign.py --part 2/6 --results runs.jsonl   # the 2nd of 6 batches of the default campaign
    python benchmarks/fuzz_campaign.py --report-only --results runs.jsonl   # the report of the batches
    python benchmarks/fuzz_campaign.py --case ssp-17               # one case: its damage, its files, its outcome

The same cases as tests/test_fuzz_inputs.py (tests/fuzz/: corpus, mutators, runner), more of
them: ``--cases`` damaged inputs split over the formats (toml 25 %, json 15 %, ssp 25 %,
csv 15 %, api 20 %), case i of a format made from seed ``S * 1000000 + offset + i``
(``--part K/N`` runs the K-th of N equal slices of every format's cases: the batches make
up the same file cases as one run; the API examples are drawn per batch). Each
file case is checked in-process (``cosim.prepare``); one that is accepted, one that reads a
FIFO or a device, and a ``--cli-sample`` share of the refused ones also go through the
``cosim`` command (timeout 60 s). API cases are hypothesis examples (seeded by ``--seed``)
of hostile keyword arguments of run, compare_controllers, parameter_sweep, load and
export_ssp.

The report counts, per format, the cases accepted and run, refused (exit 2), failed as
documented (exit 1), and those with each kind of violation (internal error, traceback,
multi-line refusal, hang, write outside folder, deleted connection not warned, unexpected
exit code); then the violations grouped by cause (kind, where raised, message pattern) with
the first cases of each as reproductions (``--case ID`` replays one). The inputs of every
case with a violation are kept in ``--keep`` (default: ``<report>-cases/`` beside the report).
One process, one case at a time: the machine is shared.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import random
import shutil
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from fuzz.corpus import FMU_MODELS, build_corpus  # noqa: E402
from fuzz.mutators import FORMATS, Case, make_case  # noqa: E402
from fuzz.report import markdown  # noqa: E402
from fuzz.runner import Outcome, Violation, Workspace, normalize  # noqa: E402

SHARE = {"toml": 0.25, "json": 0.15, "ssp": 0.25, "csv": 0.15, "api": 0.20}
API_SHARE = {"run": 0.30, "compare_controllers": 0.15, "parameter_sweep": 0.10, "load": 0.25, "export_ssp": 0.20}
DEFAULT_OUT = ROOT / "docs" / "results" / "fuzz_campaign.md"
MAX_LOCATE = 100          # command runs repeated with COSIM_TRACEBACK=1 to find where an internal error rose


def split(total: int, shares: dict) -> dict:
    n = {k: int(total * v) for k, v in shares.items()}
    for k in list(shares)[: total - sum(n.values())]:
        n[k] += 1
    return n


def fmu_folder(given: str | None) -> Path:
    """The prebuilt FMUs the cases copy: ``given``, else a cache beside the default FMU folder;
    built or rebuilt there (cosim.build.ensure_fmus) when their sources changed."""
    from cosim.build import default_fmu_dir, ensure_fmus
    folder = Path(given) if given else default_fmu_dir().parent / "fuzz-fmus"
    ensure_fmus(FMU_MODELS, folder)
    return folder


def merged(stages: list) -> Outcome:
    """One outcome of a case from its in-process and command checks: the last stage's result,
    every distinct violation of both."""
    last = stages[-1]
    seen, violations = set(), []
    located = {v.kind for v in stages[0].violations} if len(stages) > 1 else set()
    for o in stages:
        for v in o.violations:
            if o is not stages[0] and v.kind in located:
                continue        # the command met what the in-process check met, and located

            key = (v.kind, ":".join(v.where.split(":")[:2]), normalize(v.detail))
            if key not in seen:
                seen.add(key)
                violations.append(v)
    out = Outcome(last.case, "+".join(o.stage for o in stages), last.result, exit=last.exit, message=last.message,
                  violations=violations, notes=[n for o in stages for n in o.notes],
                  seconds=sum(o.seconds for o in stages), api=last.api)
    if out.result == "accepted" and len(stages) == 1 and last.stage == "api":
        out.result = "ran"
    return out


class Campaign:
    def __init__(self, ws: Workspace, keep: Path, cli_sample: float, seed: int, timeout: float):
        self.ws, self.keep, self.cli_sample, self.timeout = ws, keep, cli_sample, timeout
        self.rng = random.Random(f"cli-sample/{seed}")
        self.located = 0
        self.results = None         # an open --results file: one line per case as it ends
        self.batch = ""             # the command line of this batch, in each line

    def file_case(self, case: Case) -> Outcome:
        stages = []
        if not case.cli_only:
            stages.append(self.ws.check_in_process(case, keep=self.keep))
            first = stages[0]
            go = (first.result in ("accepted", "ran") or first.violations and first.result != "hang"
                  or self.rng.random() < self.cli_sample)
        else:
            go = True
        if go:
            locate = self.located < MAX_LOCATE
            out = self.ws.check_cli(case, keep=self.keep, timeout=self.timeout, locate=locate)
            self.located += any(v.kind == "internal error" for v in out.violations)
            stages.append(out)
        return merged(stages)

    def api_cases(self, func: str, n: int, seed: int, offset: int) -> list:
        from hypothesis import HealthCheck, Phase, given, settings
        from hypothesis import seed as hseed

        from fuzz.api_cases import api_call, check_api_call
        outcomes = []
        if n <= 0:
            return outcomes

        @hseed(seed * 1_000_003 + offset + zlib.crc32(func.encode()))
        @settings(max_examples=n, database=None, deadline=None, phases=[Phase.generate],
                  suppress_health_check=list(HealthCheck))
        @given(kwargs=api_call(func))
        def one(kwargs):
            if len(outcomes) >= n:
                return
            try:
                out = check_api_call(self.ws, func, kwargs, f"api-{func}-{offset + len(outcomes)}", keep=self.keep)
            except Exception:           # a fault of the harness: said, and the campaign goes on
                import traceback
                print(f"harness error on {kwargs!r:.300}:\n{traceback.format_exc()}", file=sys.stderr)
                return
            outcomes.append(merged([out]))
            if self.results is not None:
                self.results.write(json.dumps(record(outcomes[-1], self.batch)) + "\n")
                self.results.flush()

        one()
        return outcomes


def record(o: Outcome, batch: str = "") -> dict:
    c = o.case
    return {"batch": batch, "fmt": c.fmt if c else "api", "id": c.id if c else "", "seed": c.seed if c else None,
            "base": c.base if c else "", "mutations": list(c.mutations) if c else [], "api": o.api,
            "stage": o.stage, "result": o.result, "exit": o.exit, "message": o.message, "notes": o.notes,
            "violations": [[v.kind, v.detail, v.where] for v in o.violations], "seconds": round(o.seconds, 3)}


def from_record(r: dict) -> Outcome:
    case = None
    if r["fmt"] != "api":
        case = Case(fmt=r["fmt"], seed=r["seed"], base=r["base"], system="", mutations=r["mutations"])
    return Outcome(case, r["stage"], r["result"], exit=r["exit"], message=r["message"],
                   violations=[Violation(*v) for v in r["violations"]], notes=r["notes"], seconds=r["seconds"],
                   api=r["api"])


def tree_state() -> str:
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "log", "-1", "--format=%h %s"], capture_output=True,
                              text=True, timeout=30).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--", "cosim", "fmu_sources"],
                               capture_output=True, text=True, timeout=30).stdout.split("\n")
        dirty = [d for d in dirty if d.strip()]
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return f"`{head[:90]}`" + (f", with {len(dirty)} uncommitted change(s) under cosim/ and fmu_sources/"
                               if dirty else "")


def header(args, outcomes_by_format, seconds: float | None, batches=()) -> str:
    n = sum(len(v) for v in outcomes_by_format.values())
    if batches:
        command = (f"* commands: {len(batches)} batches, "
                   + ", ".join(f"`python benchmarks/fuzz_campaign.py {b}`" for b in batches)
                   + f", then `python benchmarks/fuzz_campaign.py {' '.join(sys.argv[1:])}`")
    else:
        command = f"* command: `python benchmarks/fuzz_campaign.py {' '.join(sys.argv[1:])}`".rstrip()
    lines = ["# Fuzz campaign over the untrusted inputs", "",
             "Generated by `benchmarks/fuzz_campaign.py` (docs/fuzzing.md); rerun it instead of editing this file.",
             "",
             command,
             f"* cases: {n}; seed {args.seed}; tree {tree_state()}",
             f"* machine: {platform.machine()}, Python {platform.python_version()}, "
             f"{os.cpu_count()} cores; {datetime.date.today().isoformat()}"]
    if seconds is not None:
        lines.append(f"* time: {seconds:.0f} s")
    return "\n".join(lines)


def run_one(ws: Workspace, case_id: str, keep: Path) -> int:
    fmt, _, seed = case_id.rpartition("-")
    if fmt not in FORMATS or not seed.isdigit():
        print(f"--case {case_id!r}: expected FORMAT-SEED with FORMAT one of {', '.join(FORMATS)}", file=sys.stderr)
        return 2
    case = make_case(ws.corpus, fmt, int(seed), ws.root)
    print(case.describe())
    print(f"  files: {', '.join(f'{k} ({len(v)} bytes)' for k, v in case.files.items())}; fifos {case.fifos}, "
          f"links {case.links}, folders {case.dirs}; unconnected inputs expected: {case.unfed or 'none'}")
    dest = keep / case.id
    shutil.rmtree(dest, ignore_errors=True)
    (dest / "input").mkdir(parents=True)
    for name, data in case.files.items():
        (dest / "input" / name).write_bytes(data)
    print(f"  written to {dest / 'input'} (paths in the files point into the campaign's temporary root)")
    outs = [] if case.cli_only else [ws.check_in_process(case)]
    outs.append(ws.check_cli(case, locate=True))
    for o in outs:
        print(o.summary())
        print(f"  message: {o.message}")
        if o.stage == "cli":
            print("  stderr:\n    " + o.stderr.strip().replace("\n", "\n    ")[:3000])
    return 0 if all(o.ok for o in outs) else 1


def parse_part(p, text: str) -> tuple[int, int]:
    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        p.error(f"--part {text!r}: expected K/N, such as 2/6")
    if not 1 <= k <= n:
        p.error(f"--part {text!r}: K must be 1..N")
    return k, n


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cases", type=int, default=1200, help="damaged inputs over all formats (default 1200)")
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    p.add_argument("--offset", type=int, default=0, help="index of the first case of each format")
    p.add_argument("--part", help="K/N: run the K-th (1..N) of N slices of the campaign's cases (a batch)")
    p.add_argument("--formats", default=",".join([*FORMATS, "api"]), help="comma-separated: toml,json,ssp,csv,api")
    p.add_argument("--out", default=str(DEFAULT_OUT), help=f"report (default {DEFAULT_OUT.relative_to(ROOT)})")
    p.add_argument("--results", help="append one JSON line per case to this file (batches of one campaign)")
    p.add_argument("--report-only", action="store_true", help="write the report of --results, run nothing")
    p.add_argument("--keep", help="folder for the inputs of cases with violations (default <report>-cases)")
    p.add_argument("--cli-sample", type=float, default=0.1,
                   help="share of the cases refused in-process also run through the command (default 0.1)")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds before a command counts as hung")
    p.add_argument("--fmu-dir", help="prebuilt FMUs (default: built into a cache beside the default FMU folder)")
    p.add_argument("--first", type=int, default=3, help="reproductions shown per cause (default 3)")
    p.add_argument("--case", help="replay one case, e.g. ssp-17 (its seed is the number)")
    args = p.parse_args(argv)

    out_path = Path(args.out)
    keep = Path(args.keep) if args.keep else out_path.with_name(out_path.stem + "-cases")
    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    unknown = [f for f in formats if f not in SHARE]
    if unknown:
        p.error(f"--formats: unknown {', '.join(unknown)} (valid: {', '.join(SHARE)})")

    if args.report_only:
        if not args.results:
            p.error("--report-only needs --results FILE")
        by_format: dict = {f: [] for f in SHARE}
        batches, seconds = [], 0.0
        for line in Path(args.results).read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                o = from_record(r)
                seconds += o.seconds
                if r.get("batch") and r["batch"] not in batches:
                    batches.append(r["batch"])
                by_format.setdefault(o.case.fmt if o.case else "api", []).append(o)
        by_format = {k: v for k, v in by_format.items() if v}
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(markdown(by_format, header(args, by_format, seconds, batches), limit=args.first))
        print(f"written: {out_path}")
        return 0

    fmus = fmu_folder(args.fmu_dir)
    base = Path(tempfile.mkdtemp(prefix="cosim-fuzz-"))
    root = base / "root"
    ws = None
    try:
        (root / "fmus").mkdir(parents=True)
        for m in FMU_MODELS:
            shutil.copyfile(fmus / f"{m}.fmu", root / "fmus" / f"{m}.fmu")
        corpus = build_corpus(root / "corpus", root / "fmus")
        from fuzz.api_cases import make_good_run
        make_good_run(corpus.folder, root / "fmus")
        ws = Workspace(root, root / "fmus", corpus)
        keep.mkdir(parents=True, exist_ok=True)
        if args.case:
            return run_one(ws, args.case, keep)
        campaign = Campaign(ws, keep, args.cli_sample, args.seed, args.timeout)
        counts = split(args.cases, {f: SHARE[f] for f in formats})
        first = {f: 0 for f in formats}
        if args.part:
            k, n = parse_part(p, args.part)
            first = {f: c * (k - 1) // n for f, c in counts.items()}
            counts = {f: c * k // n - first[f] for f, c in counts.items()}
        by_format = {}
        t0 = time.perf_counter()
        results = campaign.results = open(args.results, "a") if args.results else None
        campaign.batch = " ".join(a for a in sys.argv[1:] if a)
        try:
            for fmt in formats:
                outcomes = []
                if fmt == "api":
                    for func, n in split(counts[fmt], API_SHARE).items():
                        outcomes += campaign.api_cases(func, n, args.seed, args.offset + first[fmt])
                else:
                    for i in range(first[fmt], first[fmt] + counts[fmt]):
                        seed = args.seed * 1_000_000 + args.offset + i
                        outcomes.append(campaign.file_case(make_case(corpus, fmt, seed, root)))
                        if results is not None:
                            results.write(json.dumps(record(outcomes[-1], campaign.batch)) + "\n")
                            results.flush()
                        if len(outcomes) % 50 == 0:
                            bad = sum(1 for o in outcomes if o.violations)
                            print(f"{fmt}: {len(outcomes)}/{counts[fmt]} cases, {bad} with violations, "
                                  f"{time.perf_counter() - t0:.0f} s", flush=True)
                by_format[fmt] = outcomes
                bad = sum(1 for o in outcomes if o.violations)
                print(f"{fmt}: {len(outcomes)} cases, {bad} with violations", flush=True)
        finally:
            if results is not None:
                results.close()
        seconds = time.perf_counter() - t0
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(markdown(by_format, header(args, by_format, seconds), limit=args.first))
        print(f"written: {out_path} ({seconds:.0f} s); inputs of the cases with violations in {keep}")
        if not any(keep.iterdir()):
            keep.rmdir()
        return 0
    finally:
        if ws is not None:
            ws.close()
        shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
