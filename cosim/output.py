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
  * **The record.** Every folder a command writes keeps its own record of what cosim wrote
    there: ``.cosim-manifest.json`` (``MANIFEST``) lists every file and folder (relative
    paths, a folder with a trailing ``/``), written last and atomically when the command
    ends (also after a failed or interrupted run that wrote something). A figure drawn
    later into a recorded folder (``RunResult.plot()``, :func:`save_figure`) is added to
    its record. A sweep or a benchmark (:func:`claimed`) records what it adds to the
    entries that were cosim's before. A folder without a record (written by an earlier
    version, or by a command that was killed) is judged by the known layout instead
    (:func:`foreign_entries`): results.csv, metrics.json, system.json, comparison.csv/.md,
    summary.csv, sweep.json, runs.csv, bench.json, scorecard.csv/.md, cosim's figure names
    (``figN_*.png``, ``compare_*.png``, ``sweep_*.png``, ``heatmap_*.png``, ``cases_*.png``,
    ``histograms.png``, ``ratios.png`` and those the folder's system.json declares), one
    run folder per controller of a comparison and ``runs/<case>/`` of a sweep (each holding
    run files only); anything else is foreign.
  * **The claim.** A command writing into a folder given with ``--out`` holds an exclusive
    lock on ``.NAME.cosim-lock`` beside the folder (``fcntl.flock``, the process id written
    in it; inside the folder, ``.cosim-writing``, when the parent folder is not writable)
    from before it looks at the folder until its output is in place: a second command given
    the same folder at the same time is refused (ConfigError, exit 2, one line naming the
    process), with or without ``--overwrite``. The kernel releases the lock of a process
    that died (SIGKILL): its claim is taken over, its lock file removed. A ``.cosim-writing``
    of an earlier version (a process id, no lock) counts while that process runs and
    started before the claim was written (not a reused process id).
  * ``OutputFolder(out, default_parent, stem, overwrite, option)`` is the folder a
    command writes into (a context manager; ``.path`` is the final absolute path, ``.work``
    the folder to write into now):

    - ``out`` None: a new unique folder ``default_parent/stem[-n]`` (see ``new_folder``).
    - ``out`` given and missing or an empty folder: created / used, claimed.
    - ``out`` a non-empty folder: refused (ConfigError, exit 2) unless ``overwrite``; with
      ``overwrite`` it is replaced only if it holds cosim output (one of ``RUN_MARKERS``)
      and **nothing else**: every entry, in every subfolder, is in its record (or, without
      a record, in the known layout); a folder holding anything else (a user's
      ``NOTE.txt``, an ``analysis/`` folder, a file in a controller's subfolder) is refused
      with one line naming the first foreign entry and saying to move it out or choose
      another folder. It must also hold none of the command's ``inputs`` (an FMU, a system
      or table file, the FMU folder) nor the working folder. So a mistyped path never loses
      a user's files. The new output is written into a fresh hidden sibling folder which,
      when the command ends (also after a failure or Ctrl-C), replaces the old folder whole:
      no stale file of the earlier run stays beside the new ones.
    - ``out`` "" (or naming a file, or an unwritable place): ConfigError with one line.

    When the block ends with an exception (input refused, Ctrl-C) before anything was
    written, the folder is removed again (if this created it) and an earlier output kept.
    A command killed with SIGKILL cannot clean up: it may leave its hidden
    ``.NAME.new-PID-*`` folder, a ``.NAME.PID-*.tmp`` file or its lock file; the earlier
    output is then still intact. The next command writing beside it removes those of dead
    processes (``remove_stale``).
  * **Temporary folders.** :func:`process_temp_dir` makes the private temporary folders of
    a process (the extracted FMUs of a run, ``cosim_<name>_<pid>-<start>_<random>`` in
    ``$TMPDIR``: the process id and its start time, so that a reused process id is not
    taken for the owner). A process killed with SIGKILL leaves them; the first one a later
    process makes removes those of processes that no longer run (:func:`remove_dead_temp`:
    only folders of that exact pattern, directly in the temporary folder, owned by this
    user; never one of a live process).
  * Files are written with the mode ``open()`` gives (0666 less the umask), not the 0600
    of a temporary file; a replaced folder has the mode ``mkdir`` gives, not 0700.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import secrets
import shutil
import stat
import tempfile
from pathlib import Path
from typing import Iterable, Iterator

from .errors import ConfigError

#: the record of what cosim wrote into a folder (see the module docstring)
MANIFEST = ".cosim-manifest.json"
#: created inside a folder given with --out while a command writes into it, when the lock
#: cannot be beside it (and by earlier versions, which wrote only their process id into it)
CLAIM = ".cosim-writing"
#: the lock file beside a folder NAME: ``.NAME`` + this
LOCK_SUFFIX = ".cosim-lock"
#: names whose presence marks a folder as written by cosim (run, compare, sweep, bench)
RUN_MARKERS = ("results.csv", "metrics.json", "system.json", "results.npz", "comparison.csv", "comparison.md",
               "summary.csv", "sweep.json", "bench.json", MANIFEST, CLAIM)
#: the files that mark each kind of cosim output; a sweep or a benchmark writes only into a
#: folder that is new, empty or holds its own kind (:func:`check_study_folder`)
OUTPUT_KINDS = {
    "run": ("results.csv", "results.npz", "metrics.json", "system.json"),
    "comparison": ("comparison.csv", "comparison.md"),
    "sweep": ("summary.csv", "sweep.json"),
    "benchmark": ("runs.csv", "bench.json", "scorecard.csv", "scorecard.md"),
}
#: the files of one run folder (a comparison's per-controller folder, a sweep's runs/<case>/)
RUN_FILES = ("results.csv", "results.npz", "metrics.json", "system.json")
#: the files cosim writes at the top of a folder (the known layout, for folders without a record)
LAYOUT_FILES = frozenset(RUN_FILES + tuple(n for names in OUTPUT_KINDS.values() for n in names))
#: the figure files cosim writes (besides those a system.json declares)
LAYOUT_FIGURE = re.compile(r"^(?:fig\d+_[^/]*|compare_[^/]+|sweep_[^/]+|heatmap_[^/]+|cases_[^/]+|histograms|ratios)"
                           r"\.png$")
#: a record larger than this is not read (the known layout judges the folder then)
MANIFEST_MAX_BYTES = 64 * 1024 * 1024


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: mode of the files written here: what open() would give them (mkstemp makes them 0600)
FILE_MODE = 0o666 & ~_umask()
#: mode of a folder mkdir makes (a replaced output folder was mkdtemp's 0700)
DIR_MODE = 0o777 & ~_umask()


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


def process_start_ticks(pid: int) -> int | None:
    """When process ``pid`` started, in clock ticks since boot (``/proc/PID/stat``); None
    where that is not known (no such process, no /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[19])
    except (OSError, IndexError, ValueError):
        return None


def _boot_time() -> float | None:
    try:
        with open("/proc/stat") as f:
            for line in f:
                if line.startswith("btime "):
                    return float(line.split()[1])
    except (OSError, ValueError):
        pass
    return None


def _started_by(pid: int, when: float) -> bool:
    """False if process ``pid`` certainly started after the time ``when`` (a reused process
    id: that process cannot have written a file at ``when``); True otherwise."""
    ticks, boot = process_start_ticks(pid), _boot_time()
    if ticks is None or boot is None:
        return True
    return boot + ticks / os.sysconf("SC_CLK_TCK") <= when + 2.0     # btime is whole seconds


#: leftovers of a killed command, each named after its process: ``.NAME.new-PID-*`` and
#: ``.NAME.old-PID-*`` (OutputFolder), ``.NAME.PID-*.tmp`` (atomic_target, a built FMU)
_STALE = re.compile(r"^\.(?P<name>.+)\.(?P<kind>new|old)-(?P<pid>\d+)-[^/]*$|^\..+\.(?P<tpid>\d+)-[^/]*\.tmp$")
#: the lock file of a folder NAME (its owner is found with flock, not by name)
_LOCK = re.compile(r"^\.(?P<name>.+)" + re.escape(LOCK_SUFFIX) + "$")


def remove_stale(folder: str | Path) -> list[Path]:
    """Remove from ``folder`` the hidden leftovers of cosim commands that were killed
    (SIGKILL cannot clean up): temporary files and ``.NAME.new-*`` folders of processes
    that no longer run, lock files no process holds. A ``.NAME.old-*`` folder holding the
    earlier output of a folder that is missing (killed between the two renames of
    ``--overwrite``) is moved back to ``NAME`` instead: no result is lost. Returns what was
    removed or restored."""
    folder = Path(folder)
    done = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return done
    for e in entries:
        if _LOCK.match(e.name):
            with contextlib.suppress(OSError):
                fd = _try_lock(Path(e.path), create=False)
                if fd is not None:       # nobody holds it: a killed command's
                    _unlock(Path(e.path), fd)
                    done.append(Path(e.path))
            continue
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


# ---------------------------------------------------------------------- temporary folders
#: a process's private temporary folder: cosim_<name>_<pid>-<start ticks>_<8 hex digits>
_PROCESS_TEMP = re.compile(r"^cosim_(?P<name>.+)_(?P<pid>\d+)-(?P<start>\d+)_[0-9a-f]{8}$")
_TEMP_CLEANED: set[tuple[int, str]] = set()     # (pid, root) already cleaned by this process


def _temp_owner_alive(pid: int, start: int) -> bool:
    if not pid_alive(pid):
        return False
    if start == 0:                 # its start time was not known: the process id alone
        return True
    now = process_start_ticks(pid)
    return now is None or now == start          # another start time: a reused process id


def remove_dead_temp(root: str | Path | None = None) -> list[Path]:
    """Remove from ``root`` (default: the temporary folder) the folders of
    :func:`process_temp_dir` whose process no longer runs (or whose process id now belongs
    to a process started later): only names of exactly that pattern, folders (not links)
    directly in ``root``, owned by this user; never one of a live process. Returns them."""
    root = str(root or tempfile.gettempdir())
    done = []
    try:
        entries = list(os.scandir(root))
    except OSError:
        return done
    me, uid = os.getpid(), os.getuid()
    mine = process_start_ticks(me) or 0
    for e in entries:
        m = _PROCESS_TEMP.match(e.name)
        if not m:
            continue
        pid, start = int(m.group("pid")), int(m.group("start"))
        if pid == me and start == mine:
            continue
        try:
            st = os.lstat(e.path)
        except OSError:
            continue
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != uid:
            continue
        if pid != me and _temp_owner_alive(pid, start):
            continue
        shutil.rmtree(e.path, ignore_errors=True)
        if not os.path.lexists(e.path):
            done.append(Path(e.path))
    return done


def process_temp_dir(name: str, root: str | Path | None = None) -> str:
    """Create and return a private temporary folder of this process,
    ``root/cosim_<name>_<pid>-<start>_<random>`` (``root`` default: the temporary folder;
    mode 0700). The first call of a process for a ``root`` removes the folders there of
    processes that were killed (:func:`remove_dead_temp`)."""
    root = str(root or tempfile.gettempdir())
    pid = os.getpid()
    if (pid, root) not in _TEMP_CLEANED:
        _TEMP_CLEANED.add((pid, root))
        remove_dead_temp(root)
    start = process_start_ticks(pid) or 0
    for _ in range(100):
        path = os.path.join(root, f"cosim_{name}_{pid}-{start}_{secrets.token_hex(4)}")
        try:
            os.mkdir(path, 0o700)
            return os.path.abspath(path)
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no unused temporary folder name", root)


@contextlib.contextmanager
def temp_folder(name: str) -> Iterator[Path]:
    """A :func:`process_temp_dir` for the block, removed when it ends; a SIGKILLed process's
    is removed by the next command (:func:`remove_dead_temp`)."""
    path = Path(process_temp_dir(name))
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


# ---------------------------------------------------------------------- writing files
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
    """``fig.savefig(path, **kwargs)`` through a temporary name (PNG unless ``format`` is
    given); a PNG of an Agg figure with nothing but ``dpi`` and a zlib level is encoded by
    :mod:`cosim.png` (the same pixels and metadata, in a fraction of Pillow's time). A figure
    drawn into a folder that has a record (a finished run or comparison: ``plot()``
    afterwards) is added to the record (:func:`note_written`)."""
    from .png import save_options, write_figure
    kwargs.setdefault("format", Path(path).suffix.lstrip(".") or "png")
    encoded_here = save_options(fig, kwargs)
    with atomic_target(path) as tmp:
        if encoded_here is not None:
            write_figure(fig, tmp, *encoded_here)
        else:
            fig.savefig(tmp, **kwargs)
    note_written(path)
    return Path(path)


# ---------------------------------------------------------------------- the record
def _internal(rel: str) -> bool:
    """cosim's own bookkeeping in a folder: the record, the claim, a temporary file."""
    name = rel.rstrip("/").rsplit("/", 1)[-1]
    return rel in (MANIFEST, CLAIM) or _STALE.match(name) is not None


def folder_entries(folder: str | Path) -> list[str]:
    """Every entry under ``folder`` (relative, ``/``-separated, a folder with a trailing
    ``/``; links are entries, never followed), sorted, parents before their contents,
    cosim's bookkeeping (record, claim, temporary files) left out."""
    folder = Path(folder)
    out: list[str] = []

    def walk(d: Path, prefix: str) -> None:
        try:
            entries = sorted(os.scandir(d), key=lambda e: e.name)
        except OSError:
            return
        for e in entries:
            is_dir = e.is_dir(follow_symlinks=False)
            rel = prefix + e.name + ("/" if is_dir else "")
            if _internal(rel):
                continue
            out.append(rel)
            if is_dir:
                walk(Path(e.path), rel)

    walk(folder, "")
    return out


def read_record(folder: str | Path) -> set[str] | None:
    """The entries ``folder``'s record lists; None if it has none (or one that is not a
    record: too large, not JSON, not a list of names)."""
    path = Path(folder) / MANIFEST
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_size > MANIFEST_MAX_BYTES:
            return None
        with os.fdopen(os.dup(fd), "rb") as f:
            data = json.loads(f.read(MANIFEST_MAX_BYTES + 1))
    except (OSError, ValueError):
        return None
    finally:
        os.close(fd)
    entries = data.get("entries") if isinstance(data, dict) else None
    if not isinstance(entries, list) or not all(isinstance(e, str) for e in entries):
        return None
    return set(entries)


def write_record(folder: str | Path, entries: Iterable[str] | None = None) -> Path:
    """Write ``folder``'s record (atomically): ``entries``, default every entry now in it
    (:func:`folder_entries`)."""
    folder = Path(folder)
    entries = folder_entries(folder) if entries is None else sorted(set(entries))
    doc = {"about": "what cosim wrote into this folder; cosim run/compare --overwrite replace the folder "
                    "only while it holds nothing else",
           "version": 1, "entries": entries}
    return atomic_write_text(folder / MANIFEST, json.dumps(doc, indent=1) + "\n")


def note_written(path: str | Path) -> None:
    """Add the file ``path`` to the record of its folder, or of the folder above when that
    record lists the file's folder (a run folder of a comparison); nothing if neither has a
    record (a command is writing the folder now: it records at its end). Never raises."""
    path = Path(path).absolute()
    folder = path.parent
    for root, rel, needs in ((folder, path.name, None), (folder.parent, f"{folder.name}/{path.name}",
                                                         f"{folder.name}/")):
        if not (root / MANIFEST).exists():
            continue
        entries = read_record(root)
        if entries is None or rel in entries or (needs is not None and needs not in entries):
            return
        with contextlib.suppress(OSError):
            write_record(root, entries | {rel})
        return


def _declared_figures(folder: Path) -> set[str]:
    """The figure files the system.json in ``folder`` declares."""
    try:
        with open(folder / "system.json", "rb") as f:
            d = json.loads(f.read(MANIFEST_MAX_BYTES))
        return {x["file"] for x in d.get("figures", []) if isinstance(x, dict) and isinstance(x.get("file"), str)}
    except (OSError, ValueError, AttributeError, TypeError):
        return set()


def _layout_file(e: os.DirEntry, figures: set[str], names=LAYOUT_FILES) -> bool:
    return e.is_file(follow_symlinks=False) and (e.name in names or e.name in figures
                                                  or LAYOUT_FIGURE.match(e.name) is not None)


def _run_dir_foreign(path: str, prefix: str) -> list[str] | None:
    """The entries of a folder holding one run (results.csv, metrics.json or system.json: a
    comparison's controller folder, a sweep's runs/<case>/) that are not files of a run
    (the run files, figures); None if it holds no run file (then it is not a run folder)."""
    try:
        entries = sorted((e for e in os.scandir(path) if not _internal(e.name)), key=lambda e: e.name)
    except OSError:
        return None
    if not any(e.name in RUN_FILES and e.is_file(follow_symlinks=False) for e in entries):
        return None
    figures = _declared_figures(Path(path))
    return [prefix + e.name + ("/" if e.is_dir(follow_symlinks=False) else "")
            for e in entries if not _layout_file(e, figures, RUN_FILES)]


def _layout_foreign(folder: Path) -> list[str]:
    """The entries of ``folder`` (without a record) that are not in the known layout."""
    foreign = []
    figures = _declared_figures(folder)
    try:
        entries = sorted(os.scandir(folder), key=lambda e: e.name)
    except OSError:
        return foreign
    for e in entries:
        if _internal(e.name):
            continue
        if not e.is_dir(follow_symlinks=False):
            if not _layout_file(e, figures):
                foreign.append(e.name)
            continue
        inside = _run_dir_foreign(e.path, e.name + "/")
        if inside is not None:
            foreign += inside
            continue
        if e.name == "runs":        # a sweep's kept runs: runs/<case>/, each a run folder
            try:
                cases = sorted((c for c in os.scandir(e.path) if not _internal(c.name)), key=lambda c: c.name)
            except OSError:
                cases = []
            if cases:
                for c in cases:
                    inside = (_run_dir_foreign(c.path, f"runs/{c.name}/") if c.is_dir(follow_symlinks=False)
                              else None)
                    foreign += [f"runs/{c.name}" + ("/" if c.is_dir(follow_symlinks=False) else "")] \
                        if inside is None else inside
                continue
        foreign.append(e.name + "/")
    return sorted(foreign, key=lambda r: (r.rstrip("/").count("/"), r))


def foreign_entries(folder: str | Path) -> list[str]:
    """The entries of ``folder`` cosim did not write, shallowest first (a foreign folder
    once, not its contents): those its record does not list or, without a record, those
    not in the known layout. cosim's bookkeeping (record, claim, temporary files) is cosim's."""
    folder = Path(folder)
    record = read_record(folder)
    if record is None:
        return _layout_foreign(folder)
    foreign: list[str] = []
    inside: list[str] = []
    for rel in folder_entries(folder):
        if any(rel.startswith(f) for f in inside):
            continue
        if rel not in record:
            foreign.append(rel)
            if rel.endswith("/"):
                inside.append(rel)
    return sorted(foreign, key=lambda r: (r.rstrip("/").count("/"), r))


def cosim_entries(folder: str | Path) -> set[str]:
    """The entries under ``folder`` that are cosim's (:func:`foreign_entries`' complement)."""
    foreign = foreign_entries(folder)
    dirs = tuple(f for f in foreign if f.endswith("/"))
    return {e for e in folder_entries(folder) if e not in foreign and not e.startswith(dirs)}


# ---------------------------------------------------------------------- folders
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


# ---------------------------------------------------------------------- the claim
def lock_path(folder: str | Path) -> Path:
    """The lock file of ``folder``: ``.NAME.cosim-lock`` beside it, or ``.cosim-writing``
    inside it when its parent folder is not writable."""
    folder = Path(folder)
    if os.access(folder.parent, os.W_OK | os.X_OK):
        return folder.parent / f".{folder.name}{LOCK_SUFFIX}"
    return folder / CLAIM


def _try_lock(lock: Path, create: bool = True) -> int | None:
    """A descriptor of ``lock`` holding its exclusive flock, or None if another process (or
    another descriptor of this one) holds it, or (``create`` false) it is gone. The file
    is the one at ``lock`` when this returns (a holder removes it before it lets go)."""
    flags = os.O_RDWR | os.O_NOFOLLOW | (os.O_CREAT if create else 0)
    for _ in range(50):
        try:
            fd = os.open(lock, flags, 0o666)
        except FileNotFoundError:
            if create:
                raise
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        except BaseException:
            os.close(fd)
            raise
        try:
            st, mine = os.stat(lock, follow_symlinks=False), os.fstat(fd)
            same = (st.st_dev, st.st_ino) == (mine.st_dev, mine.st_ino)
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)            # removed by its holder meanwhile: a new one
        if not create:
            return None
    raise OSError(errno.EAGAIN, "the lock file keeps being replaced")


def _unlock(lock: Path, fd: int) -> None:
    with contextlib.suppress(OSError):
        os.unlink(lock)
    os.close(fd)


def _held(lock: Path) -> bool:
    """True if some process holds the flock of ``lock`` (which this one may not write)."""
    try:
        fd = os.open(lock, os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)


def _lock_owner(lock: Path) -> int | None:
    try:
        with open(lock, "rb") as f:
            pid = int(f.read(32).split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return pid if pid > 0 else None


def _legacy_writer(claim: Path) -> int | None:
    """The live process that claims ``claim`` (a ``.cosim-writing`` inside the folder): one
    holding its lock, or one of an earlier version (its process id, no lock) that still runs
    and started before the claim was written. A claim of a process that is gone is removed."""
    try:
        st = os.lstat(claim)
    except OSError:
        return None
    if not stat.S_ISREG(st.st_mode):
        return None
    try:
        fd = os.open(claim, os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _lock_owner(claim) or -1
        pid = _lock_owner(claim)
    finally:
        os.close(fd)
    if pid is not None and pid != os.getpid() and pid_alive(pid) and _started_by(pid, st.st_mtime):
        return pid
    with contextlib.suppress(OSError):
        claim.unlink()
    return None


def _busy(option: str, shown: str, pid: int | None, overwrite: bool) -> ConfigError:
    who = f"another cosim command (process {pid})" if pid and pid > 0 else "another cosim command"
    return ConfigError(f"{option} {shown!r}: {who} is writing into this folder"
                       f"{' (not even --overwrite replaces it)' if overwrite else ''}; wait for it or choose "
                       "another folder")


class _Claim:
    """The claim of a folder (see the module docstring): taken when made, ``release()``
    lets go (and removes the lock file)."""

    def __init__(self, folder: Path, option: str = "--out", shown: str | None = None, overwrite: bool = False):
        shown = str(folder) if shown is None else shown
        remove_stale(folder.parent)       # lock files and leftovers of killed commands beside it
        self.lock = lock_path(folder)
        self.inside = self.lock == folder / CLAIM
        if self.inside and not folder.is_dir():
            check_writable_folder(option, shown)        # the reason it cannot be created
        try:
            fd = _try_lock(self.lock)
        except OSError as e:
            if self.inside or os.path.lexists(self.lock):     # e.g. another user's lock file
                if _held(self.lock):
                    raise _busy(option, shown, _lock_owner(self.lock), overwrite) from None
                raise ConfigError(f"{option} {shown!r}: cannot claim the folder ({self.lock}): "
                                  f"{_why(e)}") from None
            self.lock, self.inside = folder / CLAIM, True     # no file can be made beside it
            if not folder.is_dir():
                check_writable_folder(option, shown)
            try:
                fd = _try_lock(self.lock)
            except OSError as e2:
                raise ConfigError(f"{option} {shown!r}: cannot claim the folder: {_why(e)}; {self.lock.name}: "
                                  f"{_why(e2)}") from None
        if fd is None:
            raise _busy(option, shown, _lock_owner(self.lock), overwrite)
        self.fd: int | None = fd
        try:
            if self.inside:      # the lock is the claim file: an earlier version's process id in it?
                pid = _lock_owner(self.lock)
                st = os.fstat(fd)
                if (pid is not None and pid != os.getpid() and pid_alive(pid) and st.st_size
                        and _started_by(pid, st.st_mtime)):
                    raise _busy(option, shown, pid, overwrite)
            else:
                writer = _legacy_writer(folder / CLAIM)
                if writer is not None:
                    raise _busy(option, shown, writer, overwrite)
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        except BaseException:
            if self.inside:
                os.close(fd)     # an earlier version's claim: left as it is
                self.fd = None
            else:
                self.release()
            raise

    def release(self) -> None:
        if self.fd is not None:
            fd, self.fd = self.fd, None
            _unlock(self.lock, fd)


@contextlib.contextmanager
def claimed(folder: str | Path, option: str = "--out") -> Iterator[Path]:
    """Hold the claim of ``folder`` while the block runs: a second command writing into
    the same folder at the same time is refused (ConfigError); the claim of a process that
    no longer runs is taken over. When the block ends the folder's record is written: the
    entries that were cosim's before (its earlier record, or the known layout) and every
    entry added meanwhile (nothing if the block added nothing to a folder without a
    record). The record is removed while the block runs, so that a command killed meanwhile
    leaves a folder judged by the known layout, not by a record that misses its files."""
    folder = Path(folder).absolute()
    claim = _Claim(folder, option)
    try:
        before = set(folder_entries(folder))
        had_record = (folder / MANIFEST).exists()
        ours = cosim_entries(folder) if before or had_record else set()
        if had_record:
            with contextlib.suppress(OSError):
                (folder / MANIFEST).unlink()
        try:
            yield folder
        finally:
            now = set(folder_entries(folder))
            if had_record or now - before:
                with contextlib.suppress(OSError):
                    write_record(folder, (ours | (now - before)) & now)
    finally:
        claim.release()


class OutputFolder:
    """The folder a command writes into (see the module docstring)."""

    def __init__(self, out: str | Path | None, default_parent: str | Path, stem: str,
                 overwrite: bool = False, option: str = "--out", inputs=()):
        self.option = option
        self._old: Path | None = None
        self._claim: _Claim | None = None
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
        if path.exists() and not path.is_dir():
            raise ConfigError(f"{option} {str(out)!r}: exists and is not a folder")
        if not path.parent.is_dir():
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise ConfigError(f"{option} {str(out)!r}: cannot create the folder: {_why(e)}") from None
        # claimed before the folder is looked at: what is checked is what is replaced
        self._claim = _Claim(path, option, str(out), overwrite)
        try:
            self._choose(path, out, overwrite, inputs)
        except BaseException:
            self._claim.release()
            self._claim = None
            raise

    def _choose(self, path: Path, out, overwrite: bool, inputs) -> None:
        option = self.option
        held = [e for e in os.listdir(path) if e != CLAIM] if path.is_dir() else []
        if held:
            ours = [m for m in RUN_MARKERS if (path / m).exists() and m != CLAIM]
            if not overwrite:
                what = f"holds an earlier run ({ours[0]})" if ours else "is not empty"
                raise ConfigError(f"{option} {str(out)!r}: the folder {what}; pass --overwrite to replace it, "
                                  f"or choose another folder")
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
            foreign = foreign_entries(path)
            if foreign:
                more = f" (and {len(foreign) - 1} more)" if len(foreign) > 1 else ""
                raise ConfigError(f"{option} {str(out)!r}: the folder holds {foreign[0]}{more}, which cosim did not "
                                  f"write; --overwrite replaces only a folder of cosim's own output: move "
                                  f"{foreign[0]} out of it, or choose another folder")
            check_writable_folder(option, path.parent)
            self._old = path
            self.work = Path(tempfile.mkdtemp(prefix=f".{path.name}.new-{os.getpid()}-", dir=path.parent))
            with contextlib.suppress(OSError):       # the mode mkdir gives, not mkdtemp's 0700
                os.chmod(self.work, DIR_MODE)
            return
        self._created = not path.exists()
        self.work = check_writable_folder(option, path)

    def __enter__(self) -> "OutputFolder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            try:
                empty = not any(e != CLAIM for e in os.listdir(self.work))
            except OSError:
                empty = True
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
            with contextlib.suppress(OSError):    # the record, last (a folder without one: the layout)
                write_record(self.work)
            if self._old is not None:
                self.replace_old()
        finally:
            if self._claim is not None:
                self._claim.release()
                self._claim = None

    def replace_old(self) -> None:
        """Move the new output onto the final path, the earlier one away (then deleted)."""
        if self._old is None:
            return
        trash = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.old-{os.getpid()}-", dir=self.path.parent))
        with contextlib.suppress(FileNotFoundError):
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
