"""One fuzz case in its own folder, checked in-process or through the ``cosim`` command.

A :class:`Workspace` has a watched root (the parent of every case folder) holding the
corpus and the prebuilt FMUs. Each case gets ``<root>/<case id>/`` with

* ``input/``  the damaged files (and FIFOs, links to devices, folders where a case wants them);
* ``home/``, ``tmp/``, ``ssp-cache/``, ``fmus/``: its own HOME, TMPDIR, COSIM_SSP_CACHE and
  COSIM_FMU_DIR (the prebuilt FMUs copied in);
* ``work/a/b/``: the working folder (so that a relative ``../X`` stays inside the case);
* ``out``: the run folder the command is asked to write.

Every file under the watched root is listed (size and mtime) before and after the case:
a file created, changed or removed outside the case folder is a violation. The checks:

* in-process (:meth:`Workspace.check_in_process`): ``cosim.prepare(system=FILE, ...)`` must
  succeed or raise a CosimError whose message is one line (ConfigError: refused;
  SimulationError, BuildError: failed); anything else is an internal error, located at the
  deepest frame of the project's code. An accepted system whose damage left an input
  unconnected is run too (``cosim.run``, in memory) and must warn about that input.
* command (:meth:`Workspace.check_cli`): ``python -m cosim run --system FILE --stop-time 0.05
  --no-figures --out <case>/out`` (or ``export-ssp``) with a timeout of 60 s and at most
  4 GiB of memory: exit 0, 1 (a documented failure line) or 2 (exactly one line
  ``cosim: error: ...`` besides ``cosim: warning:`` lines); no "Traceback", no "internal
  error" on stderr; a ``cosim: warning:`` naming each input a deleted connection left
  unconnected.
"""
from __future__ import annotations

import contextlib
import io
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import threading
import time
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from .corpus import FMU_MODELS, STOP_TIME, copy_fmus
from .mutators import Case

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT = 60.0
MEMORY_LIMIT = 4 << 30
LONG_MESSAGE = 2000

INTERNAL = "internal error"
TRACEBACK = "traceback"
MULTILINE = "multi-line refusal"
HANG = "hang"
OUTSIDE = "write outside folder"
UNWARNED = "deleted connection not warned"
EXIT = "unexpected exit code"
VIOLATION_KINDS = (INTERNAL, TRACEBACK, MULTILINE, HANG, OUTSIDE, UNWARNED, EXIT)
RESULTS = ("ran", "accepted", "refused", "run failed")

_CODE_DIRS = (str(ROOT / "cosim"), str(ROOT / "fmu_sources"))


@dataclass
class Violation:
    kind: str
    detail: str
    where: str = ""

    def line(self) -> str:
        return f"{self.kind}{f' at {self.where}' if self.where else ''}: {self.detail}"


@dataclass
class Outcome:
    """What one check of a case gave: ``result`` (ran, accepted, refused, run failed), the
    exit code (command) or exception (in-process), the first line of the message."""
    case: Case | None
    stage: str
    result: str
    exit: int | None = None
    message: str = ""
    violations: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    seconds: float = 0.0
    stderr: str = ""
    warnings: list = field(default_factory=list)   # CosimWarning and 'cosim: warning:' lines
    api: str = ""                                  # the call, for a case of the Python API

    @property
    def ok(self) -> bool:
        return not self.violations

    def summary(self) -> str:
        head = f"{self.case.describe() if self.case else self.api} [{self.stage}: {self.result}"
        head += f", exit {self.exit}]" if self.exit is not None else "]"
        return head + "".join(f"\n    {v.line()}" for v in self.violations)


def one_line(text: str, n: int = 300) -> str:
    t = " ".join(str(text).split())
    return t if len(t) <= n else t[:n] + f"... ({len(t)} characters)"


def normalize(message: str) -> str:
    """A message with names, paths and numbers blanked: violations of one cause group together
    (the command's ``cosim: internal error:`` line and the in-process exception alike)."""
    m = re.sub(r"^cosim: internal error: ", "", message.strip())
    m = re.sub(r" ?\(COSIM_TRACEBACK=1 shows the traceback\)$", "", m)
    m = re.sub(r"'[^']{0,400}'", "'_'", m)
    m = re.sub(r'"[^"]{0,400}"', '"_"', m)
    m = re.sub(r"(?:/[^\s:'\",)]+)+", "<path>", m)
    m = re.sub(r"0x[0-9a-f]+|[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", "N", m)
    return " ".join(m.split())[:120]


def code_location(exc: BaseException) -> str:
    """``file:function:line`` of the deepest frame of the project's code in ``exc``'s traceback."""
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if f.filename.startswith(_CODE_DIRS)]
    f = (ours or frames or [None])[-1]
    if f is None:
        return "?"
    try:
        name = str(Path(f.filename).relative_to(ROOT))
    except ValueError:
        name = Path(f.filename).name
    return f"{name}:{f.name}:{f.lineno}"


def location_from_traceback(text: str) -> str:
    """The same for a traceback printed by a command (COSIM_TRACEBACK=1)."""
    frames = re.findall(r'File "([^"]+)", line (\d+), in (\S+)', text)
    ours = [f for f in frames if f[0].startswith(_CODE_DIRS)]
    f = (ours or frames or [None])[-1]
    if f is None:
        return "?"
    try:
        name = str(Path(f[0]).relative_to(ROOT))
    except ValueError:
        name = Path(f[0]).name
    return f"{name}:{f[2]}:{f[1]}"


class CaseTimeout(BaseException):
    """Raised by the alarm of an in-process check (a BaseException: no ``except Exception``
    in the code under test swallows it)."""


@contextlib.contextmanager
def alarm(seconds: float):
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "SIGALRM"):
        yield
        return

    def ring(signum, frame):
        raise CaseTimeout()

    old = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def snapshot(root: Path) -> dict:
    """path -> (kind, size, mtime_ns) of everything under ``root`` (links not followed)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for n in dirnames + filenames:
            p = os.path.join(dirpath, n)
            try:
                st = os.lstat(p)
            except OSError:
                continue
            kind = "d" if stat.S_ISDIR(st.st_mode) else "f"
            out[p] = (kind, st.st_size if kind == "f" else 0, st.st_mtime_ns if kind == "f" else 0)
    return out


def outside_changes(before: dict, after: dict, inside: Path) -> list[str]:
    """Entries created, changed or removed outside the folder ``inside``."""
    prefix = str(inside) + os.sep
    changed = []
    for p, v in after.items():
        if p == str(inside) or p.startswith(prefix):
            continue
        if p not in before:
            changed.append(f"created {p}")
        elif before[p] != v:
            changed.append(f"changed {p}")
    for p in before:
        if p not in after and not (p == str(inside) or p.startswith(prefix)):
            changed.append(f"removed {p}")
    return sorted(changed)


@dataclass
class CaseDirs:
    case: Path
    input: Path
    home: Path
    tmp: Path
    cache: Path
    fmus: Path
    work: Path
    out: Path

    def env(self) -> dict:
        env = {k: v for k, v in os.environ.items()
               if not k.startswith(("COSIM_", "XDG_", "PYTEST", "HYPOTHESIS", "MPL"))}
        env.update(HOME=str(self.home), TMPDIR=str(self.tmp), COSIM_SSP_CACHE=str(self.cache),
                   COSIM_FMU_DIR=str(self.fmus), MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1")
        return env


def _limit_memory() -> None:     # in the child, before exec
    try:
        import resource
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))
    except (ImportError, ValueError, OSError):
        pass


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return str(code)


class Workspace:
    """The watched root, the corpus and the FMUs the cases copy.

    A finished case's folder is moved out of the root at once and deleted by a background
    thread (:meth:`remove`): deleting is mostly waiting for the file system (a rmdir takes
    milliseconds on a disk mounted with ``discard``, and a case has about ten folders), which
    then overlaps the next case. :meth:`close` waits for the deletions."""

    def __init__(self, root: Path, fmu_src: Path, corpus, models=FMU_MODELS):
        self.root = Path(root).resolve()
        self.fmu_src = Path(fmu_src)
        self.corpus = corpus
        self.models = models
        self.extra_watch: list[Path] = []       # further folders whose changes are violations
        self._trash: Path | None = None         # beside the root (unwatched), on its file system
        self._deleter = None
        self._removed = 0

    # ------------------------------------------------------------------ folders
    def make_dirs(self, case_id: str) -> CaseDirs:
        folder = self.root / case_id
        if folder.exists():
            shutil.rmtree(folder)
        d = CaseDirs(folder, folder / "input", folder / "home", folder / "tmp", folder / "ssp-cache",
                     folder / "fmus", folder / "work" / "a" / "b", folder / "out")
        for p in (d.input, d.home, d.tmp, d.cache, d.work):
            p.mkdir(parents=True)
        copy_fmus(self.fmu_src, d.fmus, self.models)
        return d

    def lay_out(self, case: Case) -> CaseDirs:
        d = self.make_dirs(case.id)
        for name, data in case.files.items():
            (d.input / name).write_bytes(data)
        for name in case.fifos:
            os.mkfifo(d.input / name)
        for name, target in case.links.items():
            os.symlink(target, d.input / name)
        for name in case.dirs:
            (d.input / name).mkdir()
        return d

    def remove(self, d: CaseDirs) -> None:
        """``d``'s folder gone from the root now, deleted in the background."""
        from concurrent.futures import ThreadPoolExecutor
        if self._deleter is None:
            self._trash = Path(tempfile.mkdtemp(prefix=f".{self.root.name}-removed-", dir=self.root.parent))
            self._deleter = ThreadPoolExecutor(1, thread_name_prefix="fuzz-remove")
        self._removed += 1
        target = self._trash / f"{self._removed}-{d.case.name}"
        try:
            os.rename(d.case, target)
        except OSError:
            shutil.rmtree(d.case, ignore_errors=True)
            return
        self._deleter.submit(shutil.rmtree, target, True)

    def close(self) -> None:
        """Wait for the folders :meth:`remove` handed to the background thread to be deleted."""
        if self._deleter is not None:
            self._deleter.shutdown(wait=True)
            shutil.rmtree(self._trash, ignore_errors=True)
            self._deleter = self._trash = None

    def keep(self, d: CaseDirs, dest: Path) -> None:
        """Move the case's input (its reproduction) to ``dest`` and remove the rest."""
        dest = Path(dest)
        dest.mkdir(parents=True, exist_ok=True)
        target = dest / d.case.name
        shutil.rmtree(target, ignore_errors=True)
        shutil.copytree(d.input, target / "input", symlinks=True,
                        ignore_dangling_symlinks=True, copy_function=_copy_regular)
        self.remove(d)

    def _snap(self) -> dict:
        s = snapshot(self.root)
        for extra in self.extra_watch:
            s.update(snapshot(extra))
        return s

    def _markers(self, case: Case | None) -> list[str]:
        """Escape markers found outside the watched root (the real temp folder, the cwd)."""
        if case is None or not case.marker:
            return []
        found = []
        for folder in {Path(tempfile.gettempdir()), Path("/tmp"), Path.cwd(), Path("/")}:
            for ext in ("", ".csv", ".fmu", ".ssv", ".png", ".json", ".toml"):
                p = folder / f"{case.marker}{ext}"
                if os.path.lexists(p):
                    found.append(f"created {p}")
                    with contextlib.suppress(OSError):
                        os.unlink(p)
        return found

    # ------------------------------------------------------------------ in-process
    @contextlib.contextmanager
    def case_env(self, d: CaseDirs):
        keys = ("HOME", "TMPDIR", "COSIM_SSP_CACHE", "COSIM_FMU_DIR", "XDG_CACHE_HOME", "XDG_CONFIG_HOME")
        saved = {k: os.environ.get(k) for k in keys}
        old_tempdir, old_cwd = tempfile.tempdir, os.getcwd()
        os.environ.update(HOME=str(d.home), TMPDIR=str(d.tmp), COSIM_SSP_CACHE=str(d.cache),
                          COSIM_FMU_DIR=str(d.fmus))
        os.environ.pop("XDG_CACHE_HOME", None)
        os.environ.pop("XDG_CONFIG_HOME", None)
        tempfile.tempdir = str(d.tmp)
        os.chdir(d.work)
        try:
            yield
        finally:
            os.chdir(old_cwd)
            tempfile.tempdir = old_tempdir
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def call(self, d: CaseDirs, fn, case: Case | None = None, stage: str = "in-process",
             timeout: float = TIMEOUT) -> tuple[Outcome, object]:
        """``fn()`` in the case's environment: its Outcome (result, violations) and return value."""
        before = self._snap()
        t0 = time.perf_counter()
        value = None
        stderr = io.StringIO()
        with self.case_env(d), warnings.catch_warnings(record=True) as caught, \
                contextlib.redirect_stderr(stderr):
            warnings.simplefilter("always")
            try:
                with alarm(timeout):
                    value = fn()
                out = Outcome(case, stage, "accepted")
            except CaseTimeout:
                out = Outcome(case, stage, "hang", violations=[Violation(HANG, f"no answer in {timeout:g} s")])
            except Exception as e:      # noqa: BLE001 - what the check is about
                out = self._classify(case, stage, e)
            except KeyboardInterrupt:
                raise
            except BaseException as e:      # SystemExit, a RecursionError escaping as BaseException...
                out = Outcome(case, stage, "crashed", message=one_line(repr(e)),
                              violations=[Violation(INTERNAL, f"{type(e).__name__}: {one_line(e)}",
                                                    code_location(e))])
        out.seconds = time.perf_counter() - t0
        out.stderr = stderr.getvalue()[:20000]
        out.warnings = [" ".join(str(w.message).split()) for w in caught] + [
            ln for ln in out.stderr.splitlines() if ln.startswith("cosim: warning:")]
        changes = outside_changes(before, self._snap(), d.case) + self._markers(case)
        if changes:
            out.violations.append(Violation(OUTSIDE, "; ".join(changes[:5]) + (
                f" (and {len(changes) - 5} more)" if len(changes) > 5 else "")))
        return out, value

    def _classify(self, case, stage, e: Exception) -> Outcome:
        from cosim.errors import ConfigError, CosimError
        msg = str(e)
        if isinstance(e, CosimError):
            result = "refused" if isinstance(e, ConfigError) else "run failed"
            out = Outcome(case, stage, result, message=one_line(msg))
            if isinstance(e, ConfigError) and (len(msg.splitlines()) != 1 or not msg.strip()):
                out.violations.append(Violation(MULTILINE, f"{len(msg.splitlines())} lines: {msg[:200]!r}",
                                                code_location(e)))
            if len(msg) > LONG_MESSAGE:
                origin = e          # a refusal re-raised with a prefix: where the first one rose
                while isinstance(origin.__cause__ or origin.__context__, ConfigError):
                    origin = origin.__cause__ or origin.__context__
                out.notes.append(f"a refusal of {len(msg)} characters at {code_location(origin)}: "
                                 f"{normalize(msg[:300])}")
            return out
        return Outcome(case, stage, "crashed", message=one_line(f"{type(e).__name__}: {msg}"),
                       violations=[Violation(INTERNAL, f"{type(e).__name__}: {one_line(msg, 200)}",
                                             code_location(e))])

    def check_in_process(self, case: Case, keep: Path | None = None) -> Outcome:
        """``cosim.prepare`` of the case's system (and a run in memory for an unconnected input)."""
        import cosim
        d = self.lay_out(case)
        system = str(d.input / case.system)
        out = None
        try:
            out, _ = self.call(d, lambda: cosim.prepare(system=system, stop_time=STOP_TIME, fmu_dir=str(d.fmus)),
                               case)
            if out.result == "accepted" and case.unfed and out.ok:
                ran, _ = self.call(d, lambda: cosim.run(system=system, stop_time=STOP_TIME, fmu_dir=str(d.fmus),
                                                        figures=False), case)
                ran.result = "ran" if ran.result == "accepted" else ran.result
                self._check_unfed(case, ran, ran.warnings)
                out = ran
            return out
        finally:
            if keep is not None and out is not None and not out.ok:
                self.keep(d, keep)
            else:
                self.remove(d)

    @staticmethod
    def _check_unfed(case: Case, out: Outcome, warning_lines) -> None:
        if out.result not in ("ran", "run failed", "accepted") or not case.unfed:
            return
        for ref in case.unfed:
            inst, var = ref.split(".", 1)
            if not any(inst in w and var in w for w in warning_lines):
                out.violations.append(Violation(UNWARNED, f"no warning names the unconnected input '{ref}' "
                                                          f"(warnings: {one_line(' | '.join(warning_lines), 200) or 'none'})"))

    # ------------------------------------------------------------------ the command
    @staticmethod
    def command_base() -> list[str]:
        return [sys.executable, "-m", "cosim"]

    def command(self, case: Case, d: CaseDirs) -> list[str]:
        system = str(d.input / case.system)
        if case.command == "export-ssp":
            return [*self.command_base(), "export-ssp", str(d.case / "out.ssp"), "--system", system,
                    "--stop-time", str(STOP_TIME)]
        return [*self.command_base(), "run", "--system", system, "--stop-time", str(STOP_TIME),
                "--no-figures", "--out", str(d.out)]

    def run_command(self, args: list[str], d: CaseDirs, case: Case | None = None, timeout: float = TIMEOUT,
                    extra_env: dict | None = None, locate: bool = False) -> Outcome:
        """Run ``args`` in the case's folders and check what it did (module docstring)."""
        env = d.env()
        env.update(extra_env or {})
        before = self._snap()
        t0 = time.perf_counter()
        p = subprocess.Popen(args, cwd=d.work, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, start_new_session=True, preexec_fn=_limit_memory)
        hung = False
        try:
            stdout, stderr = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            hung = True
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            stdout, stderr = p.communicate()
        seconds = time.perf_counter() - t0
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, signal.SIGKILL)        # anything the command left running
        err = stderr.decode("utf-8", "replace")
        lines = err.splitlines()           # every line-break character Python knows ends a line
        code = p.returncode
        out = Outcome(case, "cli", {0: "ran", 1: "run failed", 2: "refused"}.get(code, "crashed"), exit=code,
                      seconds=seconds, stderr=err[:20000])
        failure = [ln for ln in lines if not ln.startswith("cosim: warning:")]
        out.message = one_line(failure[0] if failure else (lines[0] if lines else ""))
        if hung:
            out.result, out.exit = "hang", None
            out.violations.append(Violation(HANG, f"no exit in {timeout:g} s; stderr: {one_line(err, 200)!r}"))
        elif code not in (0, 1, 2):
            out.violations.append(Violation(EXIT, f"exit {code} ({_signal_name(code)}); stderr: "
                                                  f"{one_line(err, 200)!r}"))
        if "Traceback" in err:
            out.violations.append(Violation(TRACEBACK, one_line(err[err.index("Traceback"):], 300),
                                            location_from_traceback(err)))
        if "internal error" in err:
            line = next((ln for ln in lines if "internal error" in ln), "")
            out.violations.append(Violation(INTERNAL, one_line(line, 300)))
        if code == 2 and not hung:
            if len(failure) != 1 or not failure[0].startswith("cosim: error:"):
                out.violations.append(Violation(MULTILINE, f"{len(failure)} lines (besides warnings): "
                                                           f"{err[:300]!r}"))
            elif len(failure[0]) > LONG_MESSAGE:
                out.notes.append(f"a refusal of {len(failure[0])} characters")
        if code == 1 and not hung and not any(ln.startswith(("cosim: run failed:", "cosim: build failed:",
                                                             "cosim: error:", "cosim: internal error"))
                                              for ln in lines):
            out.violations.append(Violation(EXIT, f"exit 1 without a failure line: {one_line(err, 300)!r}"))
        ran = code == 0 or code == 1 and any(ln.startswith("cosim: run failed:") for ln in lines)
        if case is not None and case.command == "run" and args[3:4] == ["run"] and ran and not hung:
            # export-ssp runs nothing: the warning about an unconnected input is the run's
            self._check_unfed(case, out, [ln for ln in lines if ln.startswith("cosim: warning:")])
        changes = outside_changes(before, self._snap(), d.case) + self._markers(case)
        if changes:
            out.violations.append(Violation(OUTSIDE, "; ".join(changes[:5]) + (
                f" (and {len(changes) - 5} more)" if len(changes) > 5 else "")))
        if locate and any(v.kind == INTERNAL and not v.where for v in out.violations):
            again = subprocess.run(args, cwd=d.work, env={**env, "COSIM_TRACEBACK": "1"}, stdin=subprocess.DEVNULL,
                                   capture_output=True, timeout=timeout, preexec_fn=_limit_memory)
            where = location_from_traceback(again.stderr.decode("utf-8", "replace"))
            for v in out.violations:
                if v.kind == INTERNAL and not v.where:
                    v.where = where
        return out

    def check_cli(self, case: Case, keep: Path | None = None, timeout: float = TIMEOUT,
                  locate: bool = False) -> Outcome:
        d = self.lay_out(case)
        out = None
        try:
            out = self.run_command(self.command(case, d), d, case, timeout=timeout, locate=locate)
            return out
        finally:
            if keep is not None and out is not None and not out.ok:
                self.keep(d, keep)
            else:
                self.remove(d)


def _copy_regular(src, dst):
    """copytree's copy of a case's input: FIFOs and devices are noted, not read."""
    st = os.lstat(src)
    if stat.S_ISREG(st.st_mode):
        return shutil.copy2(src, dst)
    Path(dst + ".special").write_text(f"{stat.filemode(st.st_mode)}\n")
    return dst
