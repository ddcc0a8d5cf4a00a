#!/usr/bin/env python3
"""Per-step cost of the FMI 3.0 FMUs against the FMI 2.0 ones, in one process.

    python benchmarks/fmi3_calls.py [--steps N] [--repeats R] [--models DCMotor,AFSMC]

For each model, the FMI 2.0 FMU (<model>.fmu) and the FMI 3.0 FMU (<model>_fmi3.fmu) are
built into a temporary folder and driven through the same loop, one step = set every input,
doStep, get every output, in two ways:

* ``ctypes``: the FMI functions called directly with prebuilt ctypes arrays (what a C host
  or cosim/fmi_calls.c pays: the FMU's own cost);
* ``fmpy``: through fmpy's FMU2Slave / FMU3Slave (its wrappers build ctypes arguments per call).

The runs are interleaved (2, 3, 2, 3, ...) and the best of R is kept. Prints microseconds
per step and the FMI 3.0 / FMI 2.0 ratio.
"""
from __future__ import annotations

import argparse
import ctypes
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _slave(path: Path, unzip: Path):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave
    md = read_model_description(str(path))
    d = extract(str(path), unzipdir=str(unzip))
    cls = FMU3Slave if md.fmiVersion.startswith("3") else FMU2Slave
    s = cls(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    s.instantiate()
    if cls is FMU3Slave:
        s.enterInitializationMode(startTime=0.0)
    else:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
    s.exitInitializationMode()
    ins = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    return md, s, ins, outs


def loop_fmpy(s, version, ins, outs, steps, t, h=1e-3):
    setv = s.setFloat64 if version == 3 else s.setReal
    getv = s.getFloat64 if version == 3 else s.getReal
    values = [0.01] * len(ins)
    t0 = time.perf_counter()
    for _ in range(steps):
        if ins:
            setv(ins, values)
        s.doStep(t, h)
        getv(outs)
        t += h
    return (time.perf_counter() - t0) / steps * 1e6, t


def loop_ctypes(s, version, ins, outs, steps, t, h=1e-3):
    dll, inst = s.dll, s.component
    n_in, n_out = len(ins), len(outs)
    vin = (ctypes.c_uint32 * max(n_in, 1))(*ins)
    vout = (ctypes.c_uint32 * n_out)(*outs)
    xin = (ctypes.c_double * max(n_in, 1))(*([0.01] * n_in))
    xout = (ctypes.c_double * n_out)()
    if version == 3:
        setf, getf, step = dll.fmi3SetFloat64, dll.fmi3GetFloat64, dll.fmi3DoStep
        flags = [ctypes.c_bool() for _ in range(3)]
        last = ctypes.c_double()
        refs = [ctypes.byref(f) for f in flags] + [ctypes.byref(last)]
    else:
        setf, getf, step = dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep
    step.restype = setf.restype = getf.restype = ctypes.c_int
    c_h = ctypes.c_double(h)
    t0 = time.perf_counter()
    for _ in range(steps):
        if version == 3:
            if n_in:
                setf(inst, vin, n_in, xin, n_in)
            if step(inst, ctypes.c_double(t), c_h, ctypes.c_bool(True), *refs) != 0:
                raise RuntimeError("fmi3DoStep failed")
            getf(inst, vout, n_out, xout, n_out)
        else:
            if n_in:
                setf(inst, vin, n_in, xin)
            if step(inst, ctypes.c_double(t), c_h, 1) != 0:
                raise RuntimeError("fmi2DoStep failed")
            getf(inst, vout, n_out, xout)
        t += h
    return (time.perf_counter() - t0) / steps * 1e6, t


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--models", default="DCMotor,AFSMC")
    args = parser.parse_args(argv)
    from cosim.build import build_fmu
    print("| model | way | FMI 2.0 (us/step) | FMI 3.0 (us/step) | 3.0 / 2.0 |\n| --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for model in args.models.split(","):
            slaves, now = {}, {2: 0.0, 3: 0.0}
            for v in (2, 3):
                fmu = build_fmu(model, tmp / "fmus", fmi=v)
                md, s, ins, outs = _slave(fmu, tmp / f"{model}{v}")
                slaves[v] = (s, ins, outs)
            for way, loop in (("ctypes", loop_ctypes), ("fmpy", loop_fmpy)):
                best = {2: float("inf"), 3: float("inf")}
                for _ in range(args.repeats):
                    for v in (2, 3):
                        s, ins, outs = slaves[v]
                        us, now[v] = loop(s, v, ins, outs, args.steps, now[v])
                        best[v] = min(best[v], us)
                print(f"| {model} | {way} | {best[2]:.2f} | {best[3]:.2f} | {best[3] / best[2]:.2f} |")
            for s, _, _ in slaves.values():
                s.terminate()
                s.freeInstance()
    return 0


if __name__ == "__main__":
    sys.exit(main())
