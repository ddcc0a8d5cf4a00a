"""Helper processes (a figure worker, a results writer): whether one would run on a core of its
own or only compete with the co-simulation for one, and the interpreter to start it with.
"""
from __future__ import annotations

import os
import sys


def python_executable() -> str | None:
    """This interpreter's executable when it is a Python interpreter (``python3.11``,
    ``python.exe``, ``pypy3``); None otherwise, as where Python is embedded in another program
    (an FMI host, say), whose ``sys.executable`` is that program: no helper is started then."""
    exe = sys.executable
    if not exe:
        return None
    name = os.path.basename(exe).lower()
    return exe if name.startswith(("python", "pypy")) else None


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the platform has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


#: processes this one started whose threads may run at a low priority (a figure worker's
#: warm-up, cosim.figure_worker): their running threads whose nice value is BACKGROUND_NICE
#: above this thread's (or 19, the lowest priority) take only a CPU that no other task of
#: this one's priority wants, so :func:`idle_cpus` does not count them
_BACKGROUND: set = set()
BACKGROUND_NICE = 10


def add_background(pid: int) -> None:
    """Note a helper process whose low-priority threads :func:`idle_cpus` leaves out."""
    _BACKGROUND.add(int(pid))


def discard_background(pid: int) -> None:
    _BACKGROUND.discard(int(pid))


def background_running() -> int:
    """Threads of the :func:`add_background` processes that are running or runnable now at a
    nice value at least BACKGROUND_NICE above this thread's, or 19 (Linux,
    /proc/PID/task/TID/stat; 0 elsewhere)."""
    n = 0
    if not _BACKGROUND:
        return 0
    try:
        low = min(19, os.getpriority(os.PRIO_PROCESS, 0) + BACKGROUND_NICE)
    except (OSError, AttributeError):
        return 0
    for pid in list(_BACKGROUND):
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:              # ended (or no /proc)
            continue
        for tid in tids:
            try:
                with open(f"/proc/{pid}/task/{tid}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                # fields from the state (stat field 3) on: the nice value is field 19
                n += fields[0] == "R" and int(fields[16]) >= low
            except (OSError, ValueError, IndexError):
                continue
    return n


def idle_cpus() -> float:
    """Usable CPUs minus the tasks that want one now besides this process: the
    instantaneous count of runnable tasks (Linux, /proc/loadavg), else the 1-minute load
    average; all usable CPUs where neither exists. The low-priority threads of this
    process's helpers (:func:`add_background`) are not counted: they only take a CPU that
    nothing else wants."""
    cpus = usable_cpus()
    try:
        with open("/proc/loadavg") as f:
            others = int(f.read().split()[3].split("/")[0]) - 1      # this process is running
        others -= background_running()
    except (OSError, ValueError, IndexError):
        try:
            others = os.getloadavg()[0]
        except (AttributeError, OSError):
            others = 0
    return cpus - max(0.0, float(others))


_WARNED: set = set()


def choice_setting(name: str, choices: tuple, default: str) -> str:
    """The value of the environment variable ``name`` among ``choices`` (lower-case words,
    matched without regard to case or surrounding blanks); ``default`` when it is unset or
    empty, and when it is none of them, after one :func:`ignored_setting` line naming the
    value as it was set."""
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    if text.lower() in choices:
        return text.lower()
    ignored_setting(name, text, " or ".join(choices))
    return default


def ignored_setting(name: str, text: str, allowed: str) -> None:
    """One line on stderr, once per process and variable, for an environment variable whose
    value is not allowed: ``cosim: warning: $NAME = 'text' is not ALLOWED; ignored (the
    default applies)``. Such a variable only tunes how a run uses the machine, so a bad value
    never stops a run."""
    if name in _WARNED:
        return
    _WARNED.add(name)
    try:
        sys.stderr.write(f"cosim: warning: ${name} = {text!r} is not {allowed}; ignored (the default applies)\n")
    except (OSError, ValueError, AttributeError):   # no usable stderr (an embedding host)
        pass
