"""Execution of sweep cases: the worker side and the two engines (local processes, Dask).

Local workers are forked from the client where that is safe (:func:`start_method`: they
start with every module imported and the payload in memory), else started by a fork
server that imports :data:`PRELOAD` (started early, :func:`prestart`, so that its imports
run while the sweep is planned). The payload (``blob``) goes to each worker once: for local
processes as the pool initializer's argument (a copy in a forked worker, else one pickle
per worker process), for Dask as one ``scatter(..., broadcast=True)`` future that every
task names (the scheduler copies it once per worker, also to a worker that joins or
restarts). It holds::

    {"key": digest, "files": {sha256: FMU bytes},
     "variants": {label: {"system": System.to_dict(), "fmus": {instance: [sha256, file name]}}},
     "keep_runs": bool, "results": "csv" or "npz" (the kept runs' format; default csv),
     "test_crash": [case index, marker path] or None}

A worker has no shared file system with the client: it writes each FMU once into its
private work folder ``$TMPDIR/cosim_worker_<pid>_*/fmus/<sha256>/<name>.fmu`` (atomic
rename, verified digest) and reuses it for every case the process runs.

Nothing is left behind: a worker process points ``tempfile`` at that private folder, so
every folder it creates (FMU instances, case run folders) lies inside it, and removes it
when it ends: on a normal exit after closing its pooled instances, on SIGTERM at once.
Local workers ask the kernel for SIGTERM when their parent dies (``PR_SET_PDEATHSIG``),
so a sweep killed with SIGKILL leaves no worker running. Dask workers remove their
folder when the client calls ``cleanup_worker`` on them at the end of a sweep.

What a worker reuses across cases: the extracted FMU files, the parsed modelDescriptions
and the FMU instances themselves. After a case, every healthy instance is terminated and
reset with fmi2Reset (pythonfmu then builds a fresh slave object: the state of the next
case is that of a new instance; tests check that the measures equal a fresh run's; an FMI
3.0 FMU's fmi3Reset does the same), and the next case only calls fmi2SetupExperiment again
(an FMI 3.0 FMU gets the times in fmi3EnterInitializationMode). An instance that reported
error/fatal or raised is freed and replaced by a new one. Instances are kept per thread.

A case is run with the master's own loop (cosim.loop.CoSimulation, cosim.recorder,
cosim.metrics) into a worker-local run folder written as ``cosim run`` writes it
(results.csv, metrics.json, system.json); with ``keep_runs`` those files travel back
compressed and the client writes them under ``<out>/runs/<case_id>/``, results.csv or,
with ``"results": "npz"``, results.npz. A run that is not kept records results.npz, which
nobody sees: the same values (results.csv's ``%.17g`` round-trips them) and so the same
measures, read back at a fraction of the cost of parsing results.csv. A task with
``windows`` ({name: [start, end or None]}) also gets the measures over each of those
windows (``result["windows"]``, one pass over the results file).
"""
from __future__ import annotations

import collections
import contextlib
import hashlib
import json
import os
import re
import shutil
import socket
import sys
import tempfile
import threading
import time
import warnings
import zlib
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Callable

from ..output import pid_alive

MEASURES = ("rms_tracking_error", "max_tracking_error", "control_tv_per_s",
            "friction_nrmse", "load_nrmse", "lumped_nrmse")
RETRIES = 2            # a case lost with its worker is tried at most 1 + RETRIES times
_FILE_LOCK = threading.Lock()
_LOCAL = threading.local()
_BLOB: dict | None = None       # local process pool: the payload from the initializer


def _one_line(text: str, limit: int = 600) -> str:
    t = " ".join(str(text).split())
    return t if len(t) <= limit else t[:limit - 3] + "..."


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def failed_result(task: dict, message: str, worker: str = "", attempts: int = 1) -> dict:
    return {"case_id": task["case_id"], "index": task["index"], "status": "failed",
            "message": _one_line(message), "measures": {}, "wall_time_s": None, "loop_time_s": None,
            "worker": worker, "attempts": attempts}


# ---------------------------------------------------------------------- worker side
_WORKDIR: list = []              # this process's private temp folder, once created


def worker_dir() -> Path:
    """This process's private work folder (created on first use; see the module docstring)."""
    with _FILE_LOCK:
        if not _WORKDIR:
            root = tempfile.gettempdir()
            d = Path(tempfile.mkdtemp(prefix=f"cosim_worker_{os.getpid()}_", dir=root))
            _WORKDIR.append(d)
            import atexit
            from multiprocessing import util
            util.Finalize(None, cleanup_worker, exitpriority=100)   # multiprocessing children skip atexit
            atexit.register(cleanup_worker)
        return _WORKDIR[0]


def cleanup_worker() -> None:
    """Close every pooled instance of this process (no case may be running) and remove
    the process's work folder; the next case starts afresh."""
    for st in list(_STATES):
        for inst in list(st.pool.values()):
            try:
                inst.close()
            except Exception:
                pass
        st.pool.clear()
        st.variants.clear()
    with _FILE_LOCK:
        if _WORKDIR:
            shutil.rmtree(_WORKDIR.pop(), ignore_errors=True)


def _on_sigterm(signum, frame) -> None:
    """Remove the work folder and exit at once (the FMU instances die with the process)."""
    if _WORKDIR:
        shutil.rmtree(_WORKDIR[0], ignore_errors=True)
    os._exit(128 + signum)


def die_with(client_pid: int) -> None:
    """End this worker (SIGTERM semantics: work folder removed) when ``client_pid`` dies.

    Two mechanisms: Linux's ``PR_SET_PDEATHSIG`` (SIGTERM when the parent process dies;
    the parent is the client for 'spawn' but the fork server for 'forkserver'), and a
    daemon thread that checks every 0.25 s that the client is still alive."""
    import signal
    signal.signal(signal.SIGTERM, _on_sigterm)
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            PR_SET_PDEATHSIG = 1
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl
            pass

    def watch():
        while pid_alive(client_pid):
            time.sleep(0.25)
        _on_sigterm(signal.SIGTERM, None)

    threading.Thread(target=watch, name="cosim-parent-watch", daemon=True).start()


def fmu_cache_dir() -> Path:
    return worker_dir() / "fmus"


def local_fmu(sha: str, name: str, data: bytes) -> Path:
    """Write ``data`` once as <cache>/<sha>/<name> (atomic) and return the path."""
    path = fmu_cache_dir() / sha / name
    with _FILE_LOCK:
        if path.is_file():
            return path
        if hashlib.sha256(data).hexdigest() != sha:
            raise RuntimeError(f"FMU {name}: received bytes do not match sha256 {sha}")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{name}.{os.getpid()}.{threading.get_ident()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)
    return path


class _State:
    """Per-thread worker state: base systems, models and pooled instances."""

    def __init__(self):
        self.variants: dict[tuple, tuple] = {}     # (blob key, label) -> (System, models)
        self.pool: dict[tuple, Any] = {}           # (instance name, sha256) -> PooledInstance


_STATES: list = []              # every thread's _State, for cleanup_worker


def _state() -> _State:
    st = getattr(_LOCAL, "state", None)
    if st is None:
        st = _LOCAL.state = _State()
        _STATES.append(st)
    return st


def _pooled_class():
    from ..fmu_loader import FmuInstance

    class PooledInstance(FmuInstance):
        """An FmuInstance that survives a case: fmi2Reset / fmi3Reset instead of freeing it."""

        temp_root = str(worker_dir())

        def instantiate(self, start_time, stop_time):
            if self._instantiated:
                self.time = start_time
                if self.fmi == 3:        # no setup in FMI 3.0: the times go to fmi3EnterInitializationMode
                    self._stop_time = stop_time
                else:
                    self._call("fmi2SetupExperiment", self.slave.setupExperiment, None, start_time, stop_time)
            else:
                super().instantiate(start_time, stop_time)

        def recycle(self) -> bool:
            """Terminate + reset (fmi2Reset, fmi3Reset) for the next case; False if the instance
            is unusable."""
            if self._broken is not None or self.slave is None:
                return False
            try:
                if self._instantiated:
                    if self._initialised:
                        self.slave.terminate()
                    self.slave.reset()
            except Exception:
                return False
            self._initialised = False
            self.log.clear()
            return True

    return PooledInstance


def _model_info(path: Path, sha: str):
    """The ModelInfo of this worker's copy ``path`` of the FMU of SHA-256 ``sha``: one parsed
    already in this process from a file of the same bytes (a forked worker has the client's,
    which read the FMUs to plan the sweep) with this path, else read from ``path``."""
    import dataclasses
    from .. import fmu_loader
    for (_, digest), info in list(fmu_loader._READ_CACHE.items()):
        if digest == sha:
            return dataclasses.replace(info, path=path)
    return fmu_loader.ModelInfo.read(path)


def _variant(blob: dict, label: str):
    from ..system import system_from_dict

    st = _state()
    key = (blob["key"], label)
    if key not in st.variants:
        var = blob["variants"][label]
        d = json.loads(json.dumps(var["system"]))
        models = {}
        for inst, (sha, fname) in var["fmus"].items():
            path = local_fmu(sha, fname, blob["files"][sha])
            d["instances"][inst]["fmu"] = str(path)
            models[inst] = _model_info(path, sha)
        system = system_from_dict(d)
        st.variants[key] = (system, models)
    return st.variants[key]


def _instances(models: dict) -> dict:
    st = _state()
    cls = _pooled_class()
    out = {}
    for name, info in models.items():
        k = (name, info.sha256)
        inst = st.pool.get(k)
        if inst is None:
            inst = st.pool[k] = cls(name, info)
        out[name] = inst
    return out


def _release(instances: dict, models: dict) -> None:
    st = _state()
    for name, inst in instances.items():
        if not inst.recycle():
            inst.close()
            st.pool.pop((name, models[name].sha256), None)


def _maybe_crash(blob: dict, task: dict) -> None:
    hook = blob.get("test_crash")
    if hook and int(hook[0]) == task["index"]:
        marker = Path(hook[1])
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return
        os.write(fd, worker_name().encode())
        os.close(fd)
        os._exit(17)     # test hook: this worker dies in this case, once


def run_case(blob: dict, task: dict) -> dict:
    """Run one case; never raises for a failing simulation (status 'failed' instead)."""
    from ..errors import CosimError, SimulationError
    from ..loop import CoSimulation
    from ..metrics import RecordedMeasures, compute_metrics, compute_metrics_windows, json_safe
    from ..recorder import RESULTS_FILES, TapRecorder, recorder_for
    from .design import apply_params

    t0 = time.perf_counter()
    _maybe_crash(blob, task)
    result = {"case_id": task["case_id"], "index": task["index"], "worker": worker_name(),
              "status": "failed", "message": "", "measures": {}, "wall_time_s": None,
              "loop_time_s": None, "attempts": task.get("attempt", 1)}
    label = task.get("controller") or ""
    base, models = _variant(blob, label)
    system = apply_params(base, task["params"])
    run_dir = Path(tempfile.mkdtemp(prefix=f"cosim_case_{task['case_id']}_", dir=worker_dir()))
    # a run nobody sees is recorded as results.npz: the same values, cheaper to write and read back
    results = run_dir / RESULTS_FILES[blob.get("results", "csv") if blob.get("keep_runs") else "npz"]
    instances: dict = {}
    sim = None
    recorder = None
    info = {"case_id": task["case_id"], "params": task["params"], "controller": task.get("controller"),
            "steps": system.n_steps, "step": system.step, "start_time": system.start_time,
            "stop_time": system.stop_time, "algorithm": system.algorithm,
            "fmus": {n: {"fmu": blob["variants"][label]["fmus"][n][1], "sha256": m.sha256,
                         "model_name": m.model_name} for n, m in models.items()}}
    skipped = blob["variants"][label].get("skipped") or {}
    if skipped:
        info["skipped"] = skipped
    try:
        system.validate()
        (run_dir / "system.json").write_text(system.to_json())
        try:
            instances = _instances(models)
            sim = CoSimulation(system, models, instances)
            tap = None
            if not blob.get("keep_runs") and not task.get("windows") and system.metrics is not None:
                try:       # nobody reads the rows: the measures as they are recorded, no file
                    tap = RecordedMeasures(system.metrics, sim.columns)
                except KeyError:
                    tap = None    # a column the measures need is not recorded: compute_metrics says so
            recorder = TapRecorder(sim.columns, 500, tap) if tap is not None else recorder_for(results, sim.columns, 500)
            sim.recorder = recorder
            sim.run()
            recorder.close()
            recorder = None
            measures = tap.result() if tap is not None else compute_metrics(system.metrics, results)
            for key in skipped.get("measures", ()):   # as cosim run does (cosim.degrade)
                measures.pop(key, None)
            result["measures"] = json_safe(measures)
            if task.get("windows") and system.metrics is not None:   # {name: [start, end or None]}
                result["windows"] = json_safe(compute_metrics_windows(system.metrics, results,
                                                                      task["windows"]))
            result["status"] = "ok"
        except (SimulationError, CosimError) as e:
            result["message"] = _one_line(str(e))
        except Exception as e:   # an unexpected error of the master or of fmpy
            result["message"] = _one_line(f"{type(e).__name__}: {e}")
        finally:
            if recorder is not None:
                try:
                    recorder.close()
                except Exception:
                    pass
            _release(instances, models)
        result["loop_time_s"] = sim.wall_time_s if sim is not None else None
        metrics = {**result["measures"], "status": result["status"], "wall_time_s": result["loop_time_s"],
                   **info}
        if result["status"] != "ok":
            metrics["message"] = result["message"]
            metrics["steps_done"] = sim.k if sim is not None else 0
        (run_dir / "metrics.json").write_text(json.dumps(json_safe(metrics), indent=2) + "\n")
        if blob.get("keep_runs"):
            result["files"] = {p.name: zlib.compress(p.read_bytes(), 3) for p in sorted(run_dir.iterdir())
                               if p.is_file()}
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)
    result["wall_time_s"] = time.perf_counter() - t0
    return result


# ---------------------------------------------------------------------- local processes
def _init_worker(blob: dict, client_pid: int | None = None) -> None:
    global _BLOB
    _BLOB = blob
    # a forked worker starts with a copy of the client's state: none of it is this worker's
    _LOCAL.__dict__.clear()
    _STATES.clear()
    _WORKDIR.clear()
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the client handles Ctrl-C and stops us
    if client_pid is not None:
        die_with(client_pid)
    worker_dir()


def _local_case(task: dict) -> dict:
    assert _BLOB is not None, "worker not initialised"
    return run_case(_BLOB, task)


#: this machine's temporary folders of cosim processes, each named after its process id
_PROCESS_DIRS = re.compile(r"^cosim_(?:worker|mp|dask)_(\d+)(?:_|$)")


def remove_stale_temp(root: str | None = None) -> None:
    """Remove the temporary folders (``cosim_worker_PID_*``, ``cosim_mp_PID``,
    ``cosim_dask_PID_*``) of cosim processes that no longer run: a sweep or a worker
    killed with SIGKILL cannot remove its own."""
    root = root or tempfile.gettempdir()
    try:
        entries = list(os.scandir(root))
    except OSError:
        return
    for e in entries:
        m = _PROCESS_DIRS.match(e.name)
        if m and int(m.group(1)) != os.getpid() and not pid_alive(int(m.group(1))):
            try:
                if e.is_dir(follow_symlinks=False):
                    shutil.rmtree(e.path, ignore_errors=True)
            except OSError:
                pass


def client_temp_dir() -> None:
    """Make multiprocessing's temporary folder of this process (the fork server's socket;
    by default ``$TMPDIR/pymp-*``) ``$TMPDIR/cosim_mp_PID``, removed at exit; a client
    killed with SIGKILL leaves it, and the next sweep removes it (:func:`remove_stale_temp`)
    instead of a ``pymp-*`` folder nobody can attribute. A socket path has at most 107
    bytes: under a longer $TMPDIR the folder goes to /tmp."""
    import multiprocessing.util as mpu
    from multiprocessing import process
    config = process.current_process()._config
    if config.get("tempdir") is not None:
        return               # already made (an earlier sweep in this process)
    remove_stale_temp()
    root = tempfile.gettempdir()
    if len(os.fsencode(root)) > 72 and os.access("/tmp", os.W_OK | os.X_OK):
        remove_stale_temp("/tmp")
        root = "/tmp"
    d = os.path.join(root, f"cosim_mp_{os.getpid()}")    # + /listener-XXXXXXXX: at most 107 bytes
    shutil.rmtree(d, ignore_errors=True)                  # of a dead process that had this pid
    os.mkdir(d, 0o700)
    config["tempdir"] = d
    mpu.Finalize(None, shutil.rmtree, args=(d, True), exitpriority=-100)


#: the start method of local worker processes, "fork" or "forkserver" (tests only; default:
#: :func:`start_method`)
ENV_START = "COSIM_SWEEP_START"
#: what the fork server imports once, before it forks the workers (never an FMU)
PRELOAD = ["cosim.sweep.execute", "cosim.loop", "cosim.fmu_loader", "fmpy"]


def fmu_code_loaded() -> bool:
    """Whether this process has mapped an FMU's shared library (``.../binaries/<platform>/``,
    where every FMU keeps its binaries): an FMU ran here, its embedded interpreter with it.
    True where it cannot be told (no ``/proc/self/maps``)."""
    try:
        with open("/proc/self/maps") as f:
            return any("/binaries/" in line for line in f)
    except OSError:
        return True


def start_method() -> str:
    """How local workers are started: ``"fork"`` where that is safe, so that a worker has
    every module this process imported at no cost (no interpreter start-up, no import, no
    pickled payload): Linux, no other Python thread (one might hold a lock the copy would
    wait for forever) and no FMU's code loaded in this process (``cosim sweep`` loads
    none: it reads modelDescriptions only; a notebook that ran an FMU in-process has);
    else ``"forkserver"`` on Linux (its server imports :data:`PRELOAD`, never an FMU), else
    ``"spawn"``. ``$COSIM_SWEEP_START`` (tests) picks fork or forkserver where they exist."""
    import multiprocessing as mp
    methods = mp.get_all_start_methods()
    forced = os.environ.get(ENV_START, "").strip()
    if forced in ("fork", "forkserver") and forced in methods:
        return forced
    if (sys.platform.startswith("linux") and "fork" in methods and threading.active_count() == 1
            and not fmu_code_loaded()):
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


def mp_context(method: str | None = None):
    """The multiprocessing context of ``method`` (default :func:`start_method`); a fork
    server imports :data:`PRELOAD`."""
    import multiprocessing as mp
    ctx = mp.get_context(method or start_method())
    if ctx.get_start_method() == "forkserver":
        ctx.set_forkserver_preload(PRELOAD)
    return ctx


def prestart() -> str:
    """Start what local workers will be started from, now, so that it gets ready while this
    process plans the sweep: the fork server (its imports, about 0.2-0.3 s, run beside the
    plan instead of before the first case); nothing for fork and spawn. Returns the start
    method."""
    method = start_method()
    if method == "forkserver":
        client_temp_dir()
        mp_context(method)
        from multiprocessing import forkserver
        forkserver.ensure_running()
    return method


@contextlib.contextmanager
def main_script_hidden():
    """While worker processes start, the client's ``__main__`` script is hidden from them.

    multiprocessing's spawn and forkserver run the parent's main script again in every
    child (as ``__mp_main__``), so a user's script that calls ``cosim.parameter_sweep`` at
    its top level, without an ``if __name__ == "__main__":`` guard, would run again in each
    worker. The workers need nothing of it: their tasks live in this module."""
    main = sys.modules.get("__main__")
    saved = {k: main.__dict__[k] for k in ("__file__", "__spec__") if main is not None and k in main.__dict__}
    try:
        if "__file__" in saved:
            del main.__file__
        if "__spec__" in saved:
            main.__spec__ = None
        yield
    finally:
        if main is not None:
            main.__dict__.update(saved)


def run_local(blob: dict, tasks: list[dict], workers: int, on_result: Callable[[dict], None],
              retries: int = RETRIES) -> None:
    """Run ``tasks`` on ``workers`` processes; ``on_result(result)`` as each case ends.

    At most ``workers`` cases are in flight, so the cases lost when a worker dies are known
    exactly: the pool is restarted and they are resubmitted (up to 1 + ``retries``
    attempts each; the other in-flight case of a broken pool is counted too, because
    concurrent.futures cannot tell which process died)."""
    pending = collections.deque(dict(t, attempt=1) for t in tasks)
    client_temp_dir()
    while pending:
        ctx = mp_context()      # fork where safe, at each (re)start of the pool
        ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                 initargs=(blob, os.getpid()))
        inflight: dict = {}
        lost: list[dict] = []
        try:
            while pending or inflight:
                while pending and len(inflight) < workers:
                    t = pending.popleft()
                    try:
                        sys.stdout.flush()     # a forked worker would write what is buffered again
                        sys.stderr.flush()
                        with main_script_hidden(), warnings.catch_warnings():   # submit starts the workers
                            # Python 3.12+ warns when a process with other threads forks: here
                            # numpy's BLAS pool, whose fork handlers make that safe (start_method)
                            warnings.simplefilter("ignore", DeprecationWarning)
                            inflight[ex.submit(_local_case, t)] = t
                    except BrokenProcessPool:
                        pending.appendleft(t)
                        break
                if not inflight:
                    break
                done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                broken = False
                for f in done:
                    t = inflight.pop(f)
                    try:
                        res = f.result()
                    except BrokenProcessPool:
                        lost.append(t)
                        broken = True
                        continue
                    except Exception as e:
                        res = failed_result(t, f"{type(e).__name__}: {e}", attempts=t["attempt"])
                    on_result(res)
                if broken:
                    break
        except BaseException:
            for p in list((getattr(ex, "_processes", None) or {}).values()):
                try:
                    p.terminate()
                except Exception:
                    pass
            ex.shutdown(wait=False, cancel_futures=True)
            raise
        if lost or inflight:
            for f, t in list(inflight.items()):
                try:
                    res = f.result(timeout=0)   # finished just before the break
                    on_result(res)
                    continue
                except Exception:
                    lost.append(t)
            inflight.clear()
        ex.shutdown(wait=True, cancel_futures=True)
        for t in reversed(lost):
            if t["attempt"] > retries:
                on_result(failed_result(t, f"worker process died while running this case "
                                           f"({t['attempt']} attempts)", attempts=t["attempt"]))
            else:
                pending.appendleft(dict(t, attempt=t["attempt"] + 1))


# ---------------------------------------------------------------------- Dask
def dask_client(address: str, workers: int, connect_timeout: float):
    """A distributed.Client for ``address`` ('local': a new LocalCluster with ``workers``
    processes, one thread each). ConfigError if Dask is missing or unreachable."""
    from ..errors import ConfigError
    try:
        import distributed
    except ImportError:
        raise ConfigError("--dask needs the optional dependency dask[distributed] "
                          "(pip install 'servo-cosim[dask]')") from None
    if address == "local":
        import dask
        # the workers' statistical profiler samples the stack every 10 ms: measurable on
        # this Python-heavy workload (pythonfmu calls into Python at every FMI call)
        import weakref
        # the workers' scratch space in a folder of ours, removed with the cluster
        client_temp_dir()            # multiprocessing's folder of the cluster's processes, named after us
        scratch = tempfile.mkdtemp(prefix=f"cosim_dask_{os.getpid()}_")
        with dask.config.set({"distributed.worker.profile.enabled": False, "temporary-directory": scratch}):
            cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                               dashboard_address=None, silence_logs=40)
        weakref.finalize(cluster, shutil.rmtree, scratch, True)
        return distributed.Client(cluster), cluster
    if "://" not in address and ":" not in address:
        raise ConfigError(f"--dask {address!r}: expected 'local' or a scheduler address such as tcp://host:8786")
    import logging
    logging.getLogger("distributed").setLevel(logging.CRITICAL)
    try:
        client = distributed.Client(address, timeout=connect_timeout)
    except Exception as e:
        raise ConfigError(f"--dask {address}: cannot reach the Dask scheduler within {connect_timeout:g} s "
                          f"({type(e).__name__}: {_one_line(str(e), 200)})") from None
    return client, None


def run_dask(client, blob: dict, tasks: list[dict], on_result: Callable[[dict], None],
             retries: int = RETRIES) -> None:
    """Submit every case (retries for exceptions; the scheduler reruns a lost worker's
    tasks elsewhere, up to distributed.scheduler.allowed-failures) and stream results
    back with as_completed."""
    import uuid
    from distributed import as_completed

    [blob_future] = client.scatter([blob], broadcast=True, hash=False)   # one object, not a dict of items
    token = uuid.uuid4().hex[:8]
    futures = {}
    for t in tasks:
        task = dict(t, attempt=None)   # the scheduler reruns lost tasks without telling the task
        f = client.submit(run_case, blob_future, task, key=f"cosim-case-{t['case_id']}-{token}",
                          pure=False, retries=retries)
        futures[f] = task
    try:
        for f in as_completed(list(futures)):
            t = futures.pop(f)
            try:
                res = f.result()
            except Exception as e:   # KilledWorker (lost too often), or an error after the retries
                res = failed_result(t, f"{type(e).__name__}: {e}", attempts=None)
            on_result(res)
            f.release()
    finally:
        if futures:
            client.cancel(list(futures))
        blob_future.release()
        try:
            client.run(cleanup_worker)      # the workers' temporary folders
        except Exception:
            pass
