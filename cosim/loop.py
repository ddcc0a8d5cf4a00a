"""Fixed-step co-simulation algorithms (Gauss-Seidel and Jacobi) with recording.

Contract of ``CoSimulation(system, models, instances, recorder).run(progress)``:

* Time grid: t_k = start + k*h for the integer k = 0..N, N = round((stop-start)/h).
* Initialisation: every instance is instantiated and set up (start, stop), enters
  initialisation mode and gets its parameters; then, in passes over the step order,
  each instance's inputs are set (sources at t_0; connected inputs from the producers'
  values known so far, else the input's start value) and its outputs are read, until a
  pass changes no output (at most n_instances+1 passes: initial values propagate through
  chains and cycles). Then all exit initialisation mode and all outputs are read again
  (the values "after step -1").
* Gauss-Seidel step k, for each instance in ``order``: set inputs (sources at t_k,
  connected inputs from the producers' latest values), read the feedthrough outputs,
  doStep(t_k, h), read all outputs (the latest values used downstream in the same step
  and by everyone in step k+1).
* Jacobi step k: all inputs are built from the values after step k-1 (+ sources at t_k)
  and set, feedthrough outputs are read, then every instance does doStep(t_k, h), then
  all outputs are read.
* FMI calls per step and instance: one fmi2SetReal of all its Real inputs (if it has
  any), one fmi2GetReal of all its Real outputs before doStep only if it has an output
  with direct feedthrough and is not recorded as fed (below; the values read there are
  used by the row alone), one fmi2DoStep, one fmi2GetReal of all its outputs after it.
  Row N reads the feedthrough outputs of every instance that has them.
* Recording: row k holds t_k, every input as set for the step [t_k, t_k+h) and every
  output at t_k; an instance that feeds another through an output with direct
  feedthrough (a value computed from the inputs of the step, such as a controller's
  ``u``) is recorded as the instances it feeds got its outputs for that step
  (``records_as_fed``), so that ``controller.u`` in row k is the ``plant.u`` the plant
  got over step k, whether the controller computes ``u`` when its inputs are set or in
  its doStep. Gauss-Seidel: such an instance feeding one later in the step order is
  recorded as its outputs read after its doStep(t_k, h); any other instance as its
  outputs read at t_k once its inputs are set (feedthrough outputs read before doStep,
  the others the values after step k-1). Jacobi: such an instance is recorded as its
  outputs were after step k-1 (everyone steps from those), any other as read once its
  inputs are set. Row N is produced after the last step by setting the inputs once more
  (no doStep). Columns: ``time``, then per instance in system declaration order its
  inputs then its outputs, each in modelDescription order, named
  ``<instance>.<variable>``. Inputs fed by nothing are set to their modelDescription start
  value (0 if none).
* Step order (``derive_order``): the explicit ``order`` if given; otherwise a
  topological sort of the connection graph restricted to edges whose source output has
  direct feedthrough; ties are broken by declaration order, and a cycle is broken by
  taking the first remaining instance in declaration order.
* Any FMI failure raises ``SimulationError``; ``self.k`` then holds the failing step.
  Rows completed before it are committed to the recorder (the caller closes it).
* Ctrl-C: while ``run`` runs in the main thread with Python's default SIGINT handler,
  SIGINT only sets a flag, checked between steps, so that it never lands inside an
  FMU's Python code (a pythonfmu FMU would turn it into fmi2Fatal) nor in a half-filled
  row; ``run`` then raises KeyboardInterrupt with ``self.k`` = the first step not done.
  A step still running ``INTERRUPT_GRACE_S`` after the Ctrl-C (a long step) is
  interrupted where it is (SIGALRM raises KeyboardInterrupt; inside a pythonfmu FMU that
  becomes an FMI error of that step, which the caller reports as the interrupt because
  ``self.interrupted`` is set); a second Ctrl-C raises at once. The previous handlers are
  restored on return.
* Compiled loop: when every instance's per-step calls are the C extension's
  (cosim/fmi_calls.c), ``run`` does steps 0..N-1 and row N in C (cosim/compiled_loop.py):
  everything above holds unchanged, the same rows to the byte; ``self.compiled`` says
  whether it ran. ``COSIM_COMPILED_LOOP=0`` keeps these steps in Python (``_run_steps``,
  the reference), which also runs any other system.
"""

from __future__ import annotations

import signal as _signal
import threading as _threading
import time as _time
from typing import Callable, Mapping

import numpy as np

from . import compiled_loop as _compiled
from .fmu_loader import FmuInstance, ModelInfo
from .recorder import CsvRecorder
from .system import System, split_ref

ProgressFn = Callable[[int, int, float], None]   # (k, N, t_k)
#: the co-simulation running in the main thread, if any (see :func:`interrupt_running`)
_RUNNING: list = []


def interrupt_running(frame=None) -> bool:
    """Interrupt the co-simulation running in the main thread as its Ctrl-C handler does
    (at the next step boundary; the second request at once), also when SIGINT itself is
    ignored (a background job): for SIGTERM. False if no co-simulation runs."""
    if not _RUNNING:
        return False
    _RUNNING[-1]._on_sigint(_signal.SIGINT, frame)
    return True


#: seconds a step may still run after Ctrl-C before it is interrupted where it is
INTERRUPT_GRACE_S = 0.5


def derive_order(system: System, models: Mapping[str, ModelInfo]) -> list[str]:
    """Gauss-Seidel order (see module docstring)."""
    if system.order is not None:
        return list(system.order)
    names = list(system.instances)
    succ: dict[str, set[str]] = {n: set() for n in names}
    indeg = {n: 0 for n in names}
    for c in system.connections:
        src, out = split_ref(c.source)
        dst, _ = split_ref(c.target)
        if src != dst and models[src].feedthrough.get(out, True) and dst not in succ[src]:
            succ[src].add(dst)
            indeg[dst] += 1
    order: list[str] = []
    remaining = list(names)
    while remaining:
        ready = [n for n in remaining if indeg[n] == 0]
        pick = ready[0] if ready else remaining[0]   # cycle: declaration order breaks it
        remaining.remove(pick)
        order.append(pick)
        for d in succ[pick]:
            if d in remaining:
                indeg[d] -= 1
    return order


def algebraic_loop(system: System, models: Mapping[str, ModelInfo]) -> str | None:
    """A one-line description of an algebraic loop that Gauss-Seidel breaks silently, or None.

    An algebraic loop is a cycle of connections between instances whose source outputs
    all have direct feedthrough: no step order gives every instance its inputs of the
    same step. ``derive_order`` breaks it by declaration order, so the first instance of
    the cycle reads the others' values of the previous step. None for Jacobi (every
    connection reads the previous step's values anyway) and for an explicit ``order``
    (the user chose where the loop is cut).
    """
    if system.algorithm != "gauss-seidel" or system.order is not None:
        return None
    succ: dict[str, list[str]] = {n: [] for n in system.instances}
    for c in system.connections:
        src, out = split_ref(c.source)
        dst, _ = split_ref(c.target)
        if src != dst and models[src].feedthrough.get(out, True) and dst not in succ[src]:
            succ[src].append(dst)
    state: dict[str, int] = {}          # 1 on the current path, 2 done
    path: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        path.append(n)
        for d in succ[n]:
            if state.get(d) == 1:
                return path[path.index(d):] + [d]
            if d not in state:
                found = visit(d)
                if found:
                    return found
        path.pop()
        state[n] = 2
        return None

    for n in system.instances:
        if n not in state:
            cycle = visit(n)
            if cycle:
                order = derive_order(system, models)
                first = next(m for m in order if m in cycle)
                return (f"algebraic loop {' -> '.join(cycle)} (every output on it has direct feedthrough): "
                        f"Gauss-Seidel runs {', '.join(order)} and '{first}' "
                        "reads the others' values of the previous step; set 'order' in the system to choose "
                        "where it is cut, or use --algorithm jacobi")
    return None


def _start_value(info: ModelInfo, name: str) -> float:
    md = info.description
    if md is not None:
        for v in md.modelVariables:
            if v.name == name and v.start not in (None, ""):
                try:
                    return float(v.start)
                except (TypeError, ValueError):
                    return 0.0
    return 0.0


class _Inst:
    """Per-instance wiring for the loop (plain lists: the per-step path allocates one
    input list and gets one output list per read, nothing else)."""

    def __init__(self, fmu: FmuInstance, info: ModelInfo, in_off: int, out_off: int):
        self.fmu = fmu
        self.info = info
        self.n_in = len(info.inputs)
        self.n_out = len(info.outputs)
        self.in_off = in_off
        self.out_off = out_off
        ft = [bool(info.feedthrough[o]) for o in info.outputs]
        self.ft_idx = [i for i, f in enumerate(ft) if f]
        self.all_ft = all(ft)
        self.default_in = [_start_value(info, n) for n in info.inputs]
        self.latest = [_start_value(info, n) for n in info.outputs]
        self.conn: list[tuple[int, "_Inst", int]] = []     # (input idx, producer, output idx)
        self.records_as_fed = False        # outputs recorded as the instances it feeds got them
        # outputs read between the set of the inputs and doStep (see CoSimulation.__init__)
        self.read_before_step = bool(self.ft_idx)
        self.src: list[tuple[int, int]] = []               # (input idx, source-row idx)
        self.known = False                                   # outputs read at least once


class CoSimulation:
    def __init__(self, system: System, models: Mapping[str, ModelInfo],
                 instances: Mapping[str, FmuInstance], recorder: CsvRecorder | None = None,
                 block_rows: int = 500):
        self.system = system
        self.models = models
        self.N = system.n_steps
        self.h = system.step
        self.k = 0
        self.initialised = False          # True once every instance left initialisation mode
        self.wall_time_s = 0.0
        self.interrupted = False
        self.order = derive_order(system, models)
        self.recorder = recorder
        self.block = max(1, int(block_rows))
        self.columns = ["time"]
        self.insts: dict[str, _Inst] = {}
        col = 1
        for name in system.instances:
            info = models[name]
            instances[name].set_limits(system.limits_for(name), system.default_limit)
            self.insts[name] = _Inst(instances[name], info, col, col + len(info.inputs))
            self.columns += [f"{name}.{v}" for v in info.inputs + info.outputs]
            col += len(info.inputs) + len(info.outputs)
        for c in system.connections:
            pi, pv = split_ref(c.source)
            ci, cv = split_ref(c.target)
            prod = self.insts[pi]
            self.insts[ci].conn.append((models[ci].inputs.index(cv), prod, models[pi].outputs.index(pv)))
        self.signals = []   # (signal, order) per source row
        for s in system.sources:
            sig = s.make(system.base_dir)
            for tgt, order in s.targets.items():
                ii, iv = split_ref(tgt)
                self.insts[ii].src.append((models[ii].inputs.index(iv), len(self.signals)))
                self.signals.append((sig, int(order)))
        self._src_rows: list[list[float]] = []   # source values per step of the current block
        self._src_block = np.zeros((0, len(self.signals)))   # the same as an array
        self._src_k0 = 0
        self._compiled = None                    # the compiled loop while it runs (cosim.compiled_loop)
        self.compiled = False                    # whether the last run's steps ran in the compiled loop
        self._order_insts = [self.insts[n] for n in self.order]
        position = {n: i for i, n in enumerate(self.order)}
        for c in system.connections:
            (pi, pv), ci = split_ref(c.source), split_ref(c.target)[0]
            if models[pi].feedthrough.get(pv, True) and (system.algorithm != "gauss-seidel"
                                                           or position[ci] > position[pi]):
                self.insts[pi].records_as_fed = True
        for inst in self.insts.values():
            # the fewest FMI calls per step: the feedthrough outputs read once the inputs are
            # set are recorded (and seen by no one else: every output is read again after
            # doStep before anyone uses it), so an instance recorded as fed, whose row shows
            # its outputs after doStep (Gauss-Seidel) or after the previous step (Jacobi),
            # is not read before its doStep; in the last row (no doStep) it is
            inst.read_before_step = bool(inst.ft_idx) and not inst.records_as_fed

    # ------------------------------------------------------------------ helpers
    def t(self, k: int) -> float:
        return self.system.start_time + k * self.h

    def _sources_at(self, k: int) -> list:
        """Source values at t_k (list of floats), evaluated vectorised for blocks of steps."""
        j = k - self._src_k0
        if j < 0 or j >= len(self._src_rows):
            self._source_block(k)
            j = 0
        return self._src_rows[j]

    def _source_block(self, k: int) -> tuple:
        """``(k0, rows)``: the source values of the block of steps that holds step ``k``, row j
        those of step k0 + j (a C-contiguous float64 array of shape (steps, sources)). A step
        outside the current block starts a new one there, of ``block`` steps (fewer at the end):
        stepping through 0..N evaluates the same blocks whichever loop asks."""
        j = k - self._src_k0
        if j < 0 or j >= len(self._src_rows):
            self._src_k0 = k
            ks = np.arange(k, min(k + self.block, self.N + 1))
            ts = self.system.start_time + ks * self.h
            block = np.array([np.asarray(sig.value(ts, o), dtype=float) for sig, o in self.signals]
                             ).reshape(len(self.signals), len(ks))
            self._src_block = np.ascontiguousarray(block.T)
            self._src_rows = self._src_block.tolist()
        return self._src_k0, self._src_block

    def _source_end(self, k: int) -> int:
        """The first step after the source block that holds step ``k``."""
        k0, rows = self._source_block(k)
        return k0 + len(rows)

    def _inputs(self, inst: _Inst, src: list, init: bool = False) -> list:
        u = inst.default_in[:]
        for i, prod, o in inst.conn:
            if not init or prod.known:
                u[i] = prod.latest[o]
        for i, r in inst.src:
            u[i] = src[r]
        return u

    def _set_and_record(self, inst: _Inst, u: list, row: int, do_step: bool = True) -> None:
        """Set inputs, read feedthrough outputs (unless the instance is recorded as fed and
        steps next: no one sees them, see ``read_before_step``), fill the instance's part of
        row ``row`` (an offset in the recorder's buffer; negative: not recording) with the
        inputs and the outputs at t_k, or, for an instance ``records_as_fed``, as they were
        after the previous step (what the instances it feeds got)."""
        before = inst.latest
        inst.fmu.set_inputs(u)
        if do_step and not inst.read_before_step:
            pass
        elif inst.all_ft:
            inst.latest = inst.fmu.get_outputs()
        elif inst.ft_idx:
            y = inst.fmu.get_outputs()
            latest = inst.latest = inst.latest[:]
            for i in inst.ft_idx:
                latest[i] = y[i]
        if row >= 0:
            buf = self._buf
            a = row + inst.in_off
            buf[a:a + inst.n_in] = u
            a = row + inst.out_off
            buf[a:a + inst.n_out] = before if inst.records_as_fed else inst.latest

    # ------------------------------------------------------------------ phases
    def initialise(self) -> None:
        s = self.system
        for inst in self.insts.values():
            inst.fmu.instantiate(s.start_time, s.stop_time)
        for inst in self.insts.values():
            inst.fmu.enter_initialization()
        src = self._sources_at(0)
        for name in self.order:
            self.insts[name].fmu.set_parameters(s.instances[name].parameters)
        for _ in range(len(self.insts) + 1):      # propagate initial values to a fixed point
            changed = False
            for name in self.order:
                inst = self.insts[name]
                inst.fmu.set_inputs(self._inputs(inst, src, init=True))
                y = inst.fmu.get_outputs()
                changed = changed or not inst.known or y != inst.latest
                inst.latest = y
                inst.known = True
            if not changed:
                break
        for inst in self.insts.values():
            inst.fmu.exit_initialization()
        for inst in self.insts.values():
            inst.latest = inst.fmu.get_outputs()
        self.initialised = True

    def _row(self, k: int) -> int:
        """Offset of row k in the recorder's buffer, its time set; -1 if not recording."""
        if self.recorder is None:
            return -1
        self._buf = self.recorder.buf
        row = self.recorder.next_row()
        self._buf[row] = self.t(k)
        return row

    def _commit(self) -> None:
        if self.recorder is not None:
            self.recorder.commit()

    def step_gauss_seidel(self, k: int, do_step: bool = True) -> None:
        # _inputs and _set_and_record inlined: this is the per-step path of every run
        t = self.system.start_time + k * self.h
        h = self.h
        src = self._sources_at(k)
        rec = self.recorder
        if rec is not None:
            buf = rec.buf
            row = rec.next_row()
            buf[row] = t
        for inst in self._order_insts:
            fmu = inst.fmu
            fmu.time = t
            u = inst.default_in[:]
            for i, prod, o in inst.conn:
                u[i] = prod.latest[o]
            for i, r in inst.src:
                u[i] = src[r]
            fmu.set_inputs(u)
            if do_step and not inst.read_before_step:
                pass                         # recorded as fed: read after its doStep only
            elif inst.all_ft:
                inst.latest = fmu.get_outputs()
            elif inst.ft_idx:
                y = fmu.get_outputs()
                latest = inst.latest = inst.latest[:]
                for i in inst.ft_idx:
                    latest[i] = y[i]
            if rec is not None:
                a = row + inst.in_off
                buf[a:a + inst.n_in] = u
                if not inst.records_as_fed:
                    a = row + inst.out_off
                    buf[a:a + inst.n_out] = inst.latest
            if do_step:
                fmu.do_step(t, h)
                inst.latest = fmu.get_outputs()
            if rec is not None and inst.records_as_fed:
                a = row + inst.out_off       # the values the instances after it get in this step
                buf[a:a + inst.n_out] = inst.latest
        if rec is not None:
            rec.commit()

    def step_jacobi(self, k: int, do_step: bool = True) -> None:
        t = self.t(k)
        src = self._sources_at(k)
        row = self._row(k)
        insts = list(self.insts.values())
        us = [self._inputs(inst, src) for inst in insts]
        for inst, u in zip(insts, us):
            inst.fmu.time = t
            self._set_and_record(inst, u, row, do_step)
        if do_step:
            for inst in self.insts.values():
                inst.fmu.do_step(t, self.h)
            for inst in self.insts.values():
                inst.latest = inst.fmu.get_outputs()
        self._commit()

    def _on_sigint(self, signum, frame) -> None:
        if self.interrupted:
            raise KeyboardInterrupt
        self.interrupted = True
        if self._compiled is not None:
            self._compiled.c.interrupted = 1     # stops before its next step
        # a step that does not reach the next boundary within INTERRUPT_GRACE_S is
        # interrupted where it is: SIGALRM raises KeyboardInterrupt in the FMU's own Python
        # code (pythonfmu) or as soon as a C FMU returns
        try:
            self._old_alarm = _signal.signal(_signal.SIGALRM, self._on_alarm)
            _signal.setitimer(_signal.ITIMER_REAL, INTERRUPT_GRACE_S)
        except (AttributeError, ValueError, OSError):  # pragma: no cover - no SIGALRM (Windows)
            self._old_alarm = None

    def _on_alarm(self, signum, frame) -> None:
        if self.interrupted:
            raise KeyboardInterrupt

    def _disarm_alarm(self) -> None:
        if getattr(self, "_old_alarm", None) is not None:
            try:
                _signal.setitimer(_signal.ITIMER_REAL, 0.0)
                _signal.signal(_signal.SIGALRM, self._old_alarm)
            except (ValueError, OSError):  # pragma: no cover
                pass
            self._old_alarm = None

    def _install_sigint(self):
        """Defer SIGINT to the next step boundary (see module docstring); returns the old handler."""
        if _threading.current_thread() is not _threading.main_thread():
            return None
        try:
            old = _signal.getsignal(_signal.SIGINT)
            if old is not _signal.default_int_handler:
                return None
            _signal.signal(_signal.SIGINT, self._on_sigint)
            return old
        except (ValueError, OSError):  # pragma: no cover - not the main interpreter
            return None

    def _run_steps(self, progress: ProgressFn | None) -> None:
        """Steps 0..N-1 and row N in Python (the reference of cosim.compiled_loop)."""
        step = self.step_gauss_seidel if self.system.algorithm == "gauss-seidel" else self.step_jacobi
        every = max(1, self.N // 100)
        for k in range(self.N):
            self.k = k
            if self.interrupted:
                raise KeyboardInterrupt
            step(k)
            if progress is not None and k % every == 0:
                progress(k, self.N, self.t(k))
        self.k = self.N
        if self.interrupted:
            raise KeyboardInterrupt
        step(self.N, do_step=False)

    def run(self, progress: ProgressFn | None = None) -> int:
        """Initialise, do N steps, record N+1 rows; returns N. wall_time_s = loop only."""
        self.interrupted = False
        old_handler = self._install_sigint()
        t0 = _time.perf_counter()
        main = _threading.current_thread() is _threading.main_thread()
        if main:
            _RUNNING.append(self)
        try:
            self.initialise()
            compiled = _compiled.compiled_loop(self)
            self.compiled = compiled is not None
            t0 = _time.perf_counter()
            if compiled is not None:
                self._compiled = compiled
                compiled.run(progress)
            else:
                self._run_steps(progress)
        finally:
            self._compiled = None
            if main and _RUNNING and _RUNNING[-1] is self:
                _RUNNING.pop()
            self.wall_time_s = _time.perf_counter() - t0
            self._disarm_alarm()
            if old_handler is not None:
                try:
                    _signal.signal(_signal.SIGINT, old_handler)
                except (ValueError, OSError):  # pragma: no cover
                    pass
        if progress is not None:
            progress(self.N, self.N, self.t(self.N))
        return self.N
