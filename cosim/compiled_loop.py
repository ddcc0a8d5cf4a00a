"""The compiled fixed-step loop: the steps of :class:`cosim.loop.CoSimulation` made in C.

Contract:

* :func:`compiled_loop(sim)` returns a :class:`CompiledLoop` for the co-simulation ``sim`` when
  every instance is a :class:`cosim.fmu_loader.FmuInstance` (or a subclass that keeps its
  per-step methods) whose per-step calls are the C extension's ``Calls``
  (``cosim/fmi_calls.c``; not the ctypes fallback) and the recorder, if any, has the block
  interface of :class:`cosim.recorder.CsvRecorder` (``buf`` a list, ``width``, ``block_rows``,
  ``next_row``, ``commit``); otherwise None, and the Python loop runs. ``COSIM_COMPILED_LOOP=0``
  always gives None (``1``, the default, uses it where it can; any other value is ignored with
  one warning line).
* :meth:`CompiledLoop.run(progress)` replaces the Python loop's steps 0..N-1 and row N, after
  ``sim.initialise()``: the same FMI calls in the same order with the same values, so the
  same rows, bytes and failures. The C loop (``_fmi_calls.Loop``) runs blocks of steps and
  writes their rows into the recorder's buffer; between blocks Python commits the rows (the
  recorder writes a full block), calls ``progress(k, N, t_k)`` at the Python loop's steps
  (every ``N // 100``), and keeps each instance's ``latest`` outputs and its FMU's ``time`` as
  the Python loop leaves them. A block never crosses the end of the recorder's block, of the
  source block (``sim._source_block``: the sources are evaluated for the same blocks of steps
  as in the Python loop) or a progress step.
* Failures: a call whose status is above warning, or outputs not finite or beyond their
  bound, raise the SimulationError that FmuInstance raises for it (its own message builders,
  ``_status_failure`` and ``output_failure``) with ``sim.k`` = the failing step and the rows
  before it committed. Ctrl-C: the C loop runs Python's signal handlers before every step and
  stops when ``interrupted`` is set (``CoSimulation._on_sigint`` sets it), so the interrupt is
  taken at the same step boundary as in the Python loop; an exception raised by a handler or
  left by an FMU's code is raised with ``sim.k`` = the step it interrupted.
"""
from __future__ import annotations


from .fmu_loader import FmuInstance

ENV = "COSIM_COMPILED_LOOP"
#: the call a failure names (the C loop's numbering) -> FmuInstance.fn key of the FMI function
_CALLS = {1: "set_real", 2: "get_real", 3: "step"}
_LIMIT = 4
_PER_STEP = ("set_inputs", "get_outputs", "do_step", "_status_failure", "output_failure")


def enabled() -> bool:
    """False when ``COSIM_COMPILED_LOOP=0`` asks for the Python loop."""
    from .processes import choice_setting
    return choice_setting(ENV, ("0", "1"), "1") == "1"


def _extension():
    from . import fmi_calls
    ext = fmi_calls.loaded_extension()     # loaded by the instances' calls_for, if it could be
    return ext if ext and hasattr(ext, "Loop") else None


def _takes_compiled(fmu, ext) -> bool:
    if not isinstance(fmu, FmuInstance):
        return False
    if any(getattr(type(fmu), m) is not getattr(FmuInstance, m) or m in vars(fmu) for m in _PER_STEP):
        return False
    calls = getattr(fmu, "_calls", None)
    return (type(calls) is ext.Calls and fmu._set == calls.set and fmu._get == calls.get
            and fmu._step == calls.step)


def _recorder_fits(rec) -> bool:
    return rec is None or (isinstance(getattr(rec, "buf", None), list) and isinstance(getattr(rec, "width", None), int)
                           and isinstance(getattr(rec, "block_rows", None), int)
                           and callable(getattr(rec, "next_row", None)) and callable(getattr(rec, "commit", None)))


def compiled_loop(sim) -> "CompiledLoop | None":
    """The compiled loop for ``sim`` (a CoSimulation), or None (see the module docstring)."""
    if not enabled() or not sim.insts:
        return None
    ext = _extension()
    if ext is None or not _recorder_fits(sim.recorder):
        return None
    for inst in sim.insts.values():
        fmu = inst.fmu
        if not _takes_compiled(fmu, ext) or fmu.n_in != inst.n_in or len(fmu.out_limit) != inst.n_out:
            return None
    return CompiledLoop(sim, ext)


class CompiledLoop:
    """The C loop over ``sim``'s instances (built once they are initialised)."""

    def __init__(self, sim, ext):
        self.sim = sim
        self.insts = list(sim.insts.values())          # declaration order: the C loop's indices
        index = {id(inst): i for i, inst in enumerate(self.insts)}
        wiring = [(inst.default_in, inst.latest, inst.fmu.out_limit,
                   [(i, index[id(prod)], o) for i, prod, o in inst.conn], inst.src, inst.ft_idx,
                   inst.all_ft, inst.records_as_fed, inst.read_before_step, inst.in_off, inst.out_off)
                  for inst in self.insts]
        self.c = ext.Loop([inst.fmu._calls for inst in self.insts], wiring,
                          [index[id(sim.insts[n])] for n in sim.order], sim.system.algorithm != "gauss-seidel",
                          len(sim.columns), len(sim.signals), sim.system.start_time, sim.h)
        self.c.interrupted = int(bool(sim.interrupted))

    def _sync(self) -> None:
        """Each instance's latest outputs and its FMU's time, as the Python loop leaves them."""
        c = self.c
        for i, inst in enumerate(self.insts):
            inst.latest = c.latest(i)
            t = c.time(i)
            if t == t:                  # NaN: not reached yet, the FMU keeps its time
                inst.fmu.time = t

    def _block(self, k0: int, k1: int, do_step: bool) -> None:
        """Steps k0..k1-1 (k1 <= the end of the source block holding k0), their rows committed;
        raises what the Python loop raises at the step where it raises it."""
        sim, c, rec = self.sim, self.c, self.sim.recorder
        src_k0, src = sim._source_block(k0)
        buf, off = (None, 0) if rec is None else (rec.buf, rec.next_row())
        sim.k = k0
        try:
            done = c.run(k0, k1, do_step, src, src_k0, buf, off)
        except BaseException:
            self._finish(k0, c.done)
            raise
        self._finish(k0, done)
        if done < k1 - k0:
            failure = c.failure
            if failure is not None:
                k, i, call, status, values = failure
                fmu = self.insts[i].fmu
                sim.k = k
                if call == _LIMIT:
                    raise fmu.output_failure(values)
                raise fmu._status_failure(fmu.fn[_CALLS[call]], status)
            raise KeyboardInterrupt          # interrupted before step k0 + done

    def _finish(self, k0: int, done: int) -> None:
        self._sync()
        rec = self.sim.recorder
        if done and rec is not None:
            self.sim.k = k0 + done - 1      # only the last commit can write the block
            commit_rows = getattr(rec, "commit_rows", None)
            if commit_rows is not None:
                commit_rows(done)
            else:
                commit = rec.commit
                for _ in range(done):
                    commit()
        self.sim.k = k0 + done

    def run(self, progress=None) -> None:
        """Steps 0..N-1 and row N (see the module docstring); ``sim.k`` = N at the end."""
        sim = self.sim
        n, rec = sim.N, sim.recorder
        every = max(1, n // 100)
        k = 0
        while k < n:
            end = min(n, sim._source_end(k))
            if progress is not None:
                end = min(end, (k + every - 1) // every * every + 1)   # through the next k % every == 0
            if rec is not None:
                end = min(end, k + rec.block_rows - rec.next_row() // rec.width)
            self._block(k, end, True)
            last = end - 1
            if progress is not None and last % every == 0:
                sim.k = last
                progress(last, n, sim.t(last))
            k = end
        self._block(n, n + 1, False)
        sim.k = n
