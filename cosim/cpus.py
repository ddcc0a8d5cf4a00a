"""How many CPUs this process may use, and how many of them are idle right now.

Used to decide whether a helper process (a figure worker, a results writer) would run on a
core of its own or only compete with the co-simulation for one.
"""
from __future__ import annotations

import os


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the platform has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def idle_cpus() -> float:
    """Usable CPUs minus the tasks that want one now besides this process: the
    instantaneous count of runnable tasks (Linux, /proc/loadavg), else the 1-minute load
    average; all usable CPUs where neither exists."""
    cpus = usable_cpus()
    try:
        with open("/proc/loadavg") as f:
            others = int(f.read().split()[3].split("/")[0]) - 1      # this process is running
    except (OSError, ValueError, IndexError):
        try:
            others = os.getloadavg()[0]
        except (AttributeError, OSError):
            others = 0
    return cpus - max(0.0, float(others))
