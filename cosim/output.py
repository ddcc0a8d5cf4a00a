"""Output folders and files written whole or not at all.

Contract:
  * ``atomic_write_text(path, text)`` / ``atomic_write_bytes(path, data)`` write into a
    temporary file of a unique name in the same folder, then rename it onto ``path``
    (``os.replace``, atomic on POSIX): a reader or a crash sees the old file or the whole
    new one, never a truncated one. ``atomic_target(path)`` yields such a temporary path
    for writers that need a file name (matplotlib ``savefig``, ``zipfile``) and renames it
    on success; on failure the temporary file is removed.
  * ``new_folder(parent, stem)`` creates ``parent/stem`` or, if that exists,
    ``parent/stem-2``, ``-3``... with ``os.mkdir``, which is atomic: two processes started in
    the same second get two different folders.
  * ``OutputFolder(out, default_parent, stem, overwrite, option)`` is the folder a
    command writes into (a context manager; ``.path`` is the final absolute path, ``.work``
    the folder to write into now):

    - ``out`` None: a new unique folder ``default_parent/stem[-n]`` (see ``new_folder``).
    - ``out`` given and missing or an empty folder: created / used, claimed with an
      exclusively created marker file ``.cosim-writing`` (removed at the end), so a second
      command given the same folder at the same time is refused.
    - ``out`` a non-empty folder: refused (ConfigError, exit 2) unless ``overwrite``; with
      ``overwrite`` it must look like this program's output (it holds one of
      ``RUN_MARKERS``) and hold none of the command's ``inputs`` (an FMU, a system or
      table file, the FMU folder), else it is refused too, so a mistyped path never
      loses a user's files. The new output is written into a fresh hidden sibling folder which, when
      the command ends (also after a failure or Ctrl-C), replaces the old folder whole:
      no stale file of the earlier run stays beside the new ones.
    - ``out`` "" (or naming a file, or an unwritable place): ConfigError with one line.

    When the block ends with an exception (input refused, Ctrl-C) before anything was
    written, the folder is removed again (if this created it) and an earlier output kept.
    A command killed with SIGKILL cannot clean up: it may leave its hidden
    ``.NAME.new-PID-*`` folder, a ``.NAME.PID-*.tmp`` file or the ``.cosim-writing`` claim
    (which ``--overwrite`` accepts); the earlier output is then still intact. The next
    command writing beside it removes those of dead processes (``remove_stale``).
  * Files are written with the mode ``open()`` gives (0666 less the umask), not the 0600
    of a temporary file.
"""
from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from .errors import ConfigError

#: names whose presence marks a folder as written by cosim (run, compare, sweep, bench)
RUN_MARKERS = ("results.csv", "metrics.json", "system.json", "comparison.csv", "comparison.md",
               "summary.csv", "sweep.json", "bench.json", ".cosim-writing")
#: the files that mark each kind of cosim output; a sweep or a benchmark writes only into a
#: folder that is new, empty or holds its own kind (:func:`check_study_folder`)
OUTPUT_KINDS = {
    "run": ("results.csv", "metrics.json", "system.json"),
    "comparison": ("comparison.csv", "comparison.md"),
    "sweep": ("summary.csv", "sweep.json"),
    "benchmark": ("runs.csv", "bench.json", "scorecard.csv", "scorecard.md"),
}
#: created exclusively in a folder given with --out while a command writes into it
CLAIM = ".cosim-writing"


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: mode of the files written here: what open() would give them (mkstemp makes them 0600)
FILE_MODE = 0o666 & ~_umask()


def _tmp_name(path: Path) -> Path:
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}-", suffix=".tmp", dir=path.parent)
    with contextlib.suppress(OSError):
        os.fchmod(fd, FILE_MODE)
    os.close(fd)
    return Path(name)


def pid_alive(pid: int) -> bool:
    """True if process ``pid`` exists and is no zombie (a process of another user counts)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


#: leftovers of a killed command, each named after its process: ``.NAME.new-PID-*`` and
#: ``.NAME.old-PID-*`` (OutputFolder), ``.NAME.PID-*.tmp`` (atomic_target, a built FMU)
_STALE = re.compile(r"^\.(?P<name>.+)\.(?P<kind>new|old)-(?P<pid>\d+)-[^/]*$|^\..+\.(?P<tpid>\d+)-[^/]*\.tmp$")


def remove_stale(folder: str | Path) -> list[Path]:
    """Remove from ``folder`` the hidden leftovers of cosim commands that were killed
    (SIGKILL cannot clean up): temporary files and ``.NAME.new-*`` folders of processes
    that no longer run. A ``.NAME.old-*`` folder holding the earlier output of a folder
    that is missing (killed between the two renames of ``--overwrite``) is moved back to
    ``NAME`` instead: no result is lost. Returns what was removed or restored."""
    folder = Path(folder)
    done = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return done
    for e in entries:
        m = _STALE.match(e.name)
        if not m:
            continue
        pid = int(m.group("pid") or m.group("tpid"))
        if pid == os.getpid() or pid_alive(pid):
            continue
        path = Path(e.path)
        with contextlib.suppress(OSError):
            if m.group("kind") == "old" and (path / "old").is_dir() and not (folder / m.group("name")).exists():
                os.replace(path / "old", folder / m.group("name"))
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
            done.append(path)
    return done


@contextlib.contextmanager
def atomic_target(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path``, renamed onto it when the block ends normally."""
    path = Path(path)
    tmp = _tmp_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    with atomic_target(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def save_figure(fig, path: str | Path, **kwargs) -> Path:
    """``fig.savefig`` through a temporary name (PNG unless ``format`` is given)."""
    kwargs.setdefault("format", Path(path).suffix.lstrip(".") or "png")
    with atomic_target(path) as tmp:
        fig.savefig(tmp, **kwargs)
    return Path(path)


def _why(e: OSError) -> str:
    return e.strerror or type(e).__name__


def new_folder(parent: str | Path, stem: str) -> Path:
    """Create and return a new folder ``parent/stem`` (or ``stem-2``, ``stem-3``...)."""
    parent = Path(parent)
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"cannot create the folder {str(parent)!r}: {_why(e)}") from None
    for n in range(1, 10_000):
        path = parent / (stem if n == 1 else f"{stem}-{n}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
        except OSError as e:
            raise ConfigError(f"cannot create the folder {str(path)!r}: {_why(e)}") from None
    raise ConfigError(f"{parent}: too many folders named {stem}-N")


def check_writable_folder(option: str, value: str | Path) -> Path:
    """``value`` as an existing or newly created folder (absolute); ConfigError naming
    ``option`` if it is empty, a file, or cannot be created or written."""
    if str(value).strip() == "":
        raise ConfigError(f"{option} '': an empty path; give a folder")
    path = Path(value).absolute()
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{option} {str(value)!r}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{option} {str(value)!r}: cannot create the folder: {_why(e)}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {str(value)!r}: the folder is not writable")
    return path


def check_output_file(option: str, value: str | Path) -> Path:
    """``value`` as a file path that can be written (absolute; its folder is created);
    ConfigError naming ``option`` otherwise."""
    if str(value).strip() == "":
        raise ConfigError(f"{option} '': an empty path; give a file name")
    path = Path(value).absolute()
    if path.is_dir():
        raise ConfigError(f"{option} {str(value)!r}: is a folder; give a file name")
    check_writable_folder(f"{option} {str(value)!r}: folder", path.parent)
    return path


def output_kinds(folder: str | Path) -> dict[str, str]:
    """The kinds of cosim output ``folder`` holds: kind -> the first of its files found."""
    found = {}
    for kind, names in OUTPUT_KINDS.items():
        for n in names:
            if (Path(folder) / n).exists():
                found[kind] = n
                break
    return found


def check_study_folder(folder: str | Path, kind: str, option: str = "--out") -> None:
    """Refuse (ConfigError, one line) to write a ``kind`` ("sweep", "benchmark") into
    ``folder`` when it holds another kind of output (a run, a comparison, the other kind
    of study) or is not empty without holding a ``kind``: the files would be mixed. A
    missing or empty folder (hidden leftovers of a killed command aside) is accepted."""
    folder = Path(folder)
    try:
        entries = sorted(e for e in os.listdir(folder) if not e.startswith("."))
    except (FileNotFoundError, NotADirectoryError):
        return
    except OSError as e:
        raise ConfigError(f"{option} {str(folder)!r}: cannot read the folder: {_why(e)}") from None
    if not entries:
        return
    kinds = output_kinds(folder)
    other = [k for k in kinds if k != kind]
    if other:
        raise ConfigError(f"{option} {str(folder)!r}: the folder holds a {other[0]} ({kinds[other[0]]}), not a "
                          f"{kind}; choose another folder")
    if kind not in kinds:
        shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
        raise ConfigError(f"{option} {str(folder)!r}: the folder is not empty ({shown}) and holds no {kind}; "
                          f"choose another folder")


def _claimant(folder: Path) -> int | None:
    """The process id in ``folder``'s claim marker if that process is alive, else None."""
    try:
        pid = int((folder / CLAIM).read_text().strip() or 0)
    except (OSError, ValueError):
        return None
    if pid <= 0 or pid == os.getpid():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:
        pass
    return pid


@contextlib.contextmanager
def claimed(folder: str | Path, option: str = "--out") -> Iterator[Path]:
    """Hold the claim marker of ``folder`` (created exclusively, with this process id)
    while the block runs: a second command writing into the same folder at the same time
    is refused (ConfigError); the claim of a process that no longer runs is taken over."""
    folder = Path(folder)
    marker = folder / CLAIM
    for _ in range(2):
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
            break
        except FileExistsError:
            writer = _claimant(folder)
            if writer is not None:
                raise ConfigError(f"{option} {str(folder)!r}: another cosim command (process {writer}) is writing "
                                  "into this folder; wait for it or choose another folder") from None
            with contextlib.suppress(OSError):      # a killed command's claim
                marker.unlink()
        except OSError as e:
            raise ConfigError(f"{option} {str(folder)!r}: the folder is not writable: {_why(e)}") from None
    else:
        raise ConfigError(f"{option} {str(folder)!r}: cannot claim the folder (another command claims it)")
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    try:
        yield folder
    finally:
        with contextlib.suppress(OSError):
            marker.unlink()


class OutputFolder:
    """The folder a command writes into (see the module docstring)."""

    def __init__(self, out: str | Path | None, default_parent: str | Path, stem: str,
                 overwrite: bool = False, option: str = "--out", inputs=()):
        self.option = option
        self._old: Path | None = None
        self._claim: Path | None = None
        self._created = True
        self._parent: Path | None = None   # the default parent, if this created it
        if out is None:
            parent = Path(default_parent).absolute()
            if not parent.exists():
                self._parent = parent
            self.path = new_folder(parent, stem)
            self.work = self.path
            return
        if str(out).strip() == "":
            raise ConfigError(f"{option} '': an empty path; give a folder (default: a new folder in "
                              f"{default_parent}/)")
        path = Path(out).absolute()
        self.path = path
        remove_stale(path.parent)          # what a killed command left beside its output
        if path.exists() and not path.is_dir():
            raise ConfigError(f"{option} {str(out)!r}: exists and is not a folder")
        if path.is_dir() and any(path.iterdir()):
            ours = [m for m in RUN_MARKERS if (path / m).exists()]
            if not overwrite:
                what = ("is being written by another cosim command (or one that was killed)" if ours == [CLAIM]
                        else f"holds an earlier run ({ours[0]})" if ours else "is not empty")
                raise ConfigError(f"{option} {str(out)!r}: the folder {what}; pass --overwrite to replace it, "
                                  f"or choose another folder")
            writer = _claimant(path)
            if writer is not None:
                raise ConfigError(f"{option} {str(out)!r}: another cosim command (process {writer}) is writing "
                                  "into this folder; not even --overwrite replaces it")
            if not ours:
                raise ConfigError(f"{option} {str(out)!r}: the folder is not empty and holds no cosim output "
                                  f"({', '.join(RUN_MARKERS[:3])}...); refusing to replace it even with --overwrite")
            for f in inputs:      # replacing the folder would delete a file this command reads
                f = Path(f).absolute()
                if f == path or path in f.parents or path.resolve() in Path(f).resolve().parents:
                    raise ConfigError(f"{option} {str(out)!r}: the folder holds {f.name}, an input of this command "
                                      f"({f}); replacing the folder would delete it: choose another folder")
            cwd = Path.cwd().absolute()
            if cwd == path or path in cwd.parents:
                raise ConfigError(f"{option} {str(out)!r}: the folder holds the current working folder; "
                                  f"cannot replace it")
            check_writable_folder(option, path.parent)
            self._old = path
            self.work = Path(tempfile.mkdtemp(prefix=f".{path.name}.new-{os.getpid()}-", dir=path.parent))
            return
        self._created = not path.exists()
        self.work = check_writable_folder(option, path)
        try:       # two commands given the same new or empty folder: the second is refused
            fd = os.open(path / CLAIM, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
            self._claim = path / CLAIM
            os.write(fd, str(os.getpid()).encode())
            os.close(fd)
        except FileExistsError:
            raise ConfigError(f"{option} {str(out)!r}: another cosim command is writing into this folder "
                              f"(or one was killed: then pass --overwrite)") from None
        except OSError as e:
            raise ConfigError(f"{option} {str(out)!r}: the folder is not writable: {_why(e)}") from None

    def __enter__(self) -> "OutputFolder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._claim is not None:
            with contextlib.suppress(OSError):
                self._claim.unlink()
            self._claim = None
        empty = not self.work.is_dir() or not any(self.work.iterdir())
        if exc_type is not None and empty:
            # refused or interrupted before anything was written: leave no trace, keep the
            # earlier output
            if self.work != self.path or self._created:
                shutil.rmtree(self.work, ignore_errors=True)
            if self._parent is not None:      # runs/ made for this output only: gone too
                with contextlib.suppress(OSError):
                    self._parent.rmdir()
            self._old = None
            return
        if self._old is not None:
            self.replace_old()

    def replace_old(self) -> None:
        """Move the new output onto the final path, the earlier one away (then deleted)."""
        if self._old is None:
            return
        trash = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.old-{os.getpid()}-", dir=self.path.parent))
        with contextlib.suppress(FileNotFoundError):   # moved away by a concurrent --overwrite
            os.replace(self._old, trash / "old")
        os.replace(self.work, self.path)
        shutil.rmtree(trash, ignore_errors=True)
        self._old = None
        self.work = self.path

    def relocate(self, p: str | Path) -> Path:
        """A path under ``work`` as it reads once the output is in place."""
        p = Path(p)
        try:
            return self.path / p.relative_to(self.work)
        except ValueError:
            return p


def check_fmu_dir(value: str | Path | None) -> Path | None:
    """The FMU folder of ``--fmu-dir`` (or ``$COSIM_FMU_DIR`` if ``value`` is None) as an
    absolute path, created if missing; None if neither is given. ConfigError naming the
    option if it is empty, a file, or cannot be created."""
    if value is not None:
        option = "--fmu-dir"
    elif os.environ.get("COSIM_FMU_DIR"):
        option, value = "COSIM_FMU_DIR", os.environ["COSIM_FMU_DIR"]
    else:
        return None
    if str(value).strip() == "":
        raise ConfigError(f"{option} '': an empty path; give a folder")
    path = Path(value).absolute()
    if path.is_dir():
        return path          # FMUs already built there may be used from a read-only folder
    return check_writable_folder(option, path)
