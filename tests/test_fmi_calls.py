"""The fewest FMI calls per step (cosim/loop.py): one fmi2SetReal of all inputs and one
fmi2GetReal of all outputs after doStep per instance, and a fmi2GetReal before doStep only
for an instance with a feedthrough output whose row shows what it reads there (not one
recorded as fed). Checked by counting the calls the master makes on the paper system under
both algorithms, and by comparing, on a user's FMU from examples/ and on the built-in
controllers, the trajectory against the one the master gives when it also reads every
feedthrough instance before its doStep (the call pattern of the earlier master): the same
bytes in results.csv."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cli_helpers import copy_fmus, run_cli
from cosim.system_files import load_builtin_system

ROOT = Path(__file__).resolve().parents[1]
PD = ROOT / "examples" / "pd_controller" / "PDFeedforward.py"


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("calls_fmus"), fmu_path, ("DCMotor", "AFSMC", "SMC", "PID"))


@pytest.fixture(scope="module")
def pd_fmu(tmp_path_factory, fmu_dir):
    out = tmp_path_factory.mktemp("calls_pd")
    p = run_cli("build", str(PD), "--out", str(out), cwd=out, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    return out / "PDFeedforward.fmu"


def paper(fmu_dir, algorithm, controller=None, stop=0.05):
    s = load_builtin_system("paper")
    s.instances["plant"].fmu = str(fmu_dir / "DCMotor.fmu")
    s.instances["controller"].fmu = str(controller or fmu_dir / "AFSMC.fmu")
    s.algorithm, s.stop_time = algorithm, stop
    return s


#: runs one simulation in a fresh process (the FMUs, a raw pythonfmu one among them, are
#: loaded outside the test process) and prints what it saw
CHILD = r"""
import json, sys
from pathlib import Path
from cosim.loop import CoSimulation
from cosim.master import load_models, open_instances
from cosim.recorder import CsvRecorder
from cosim.system import system_from_dict

job = json.loads(sys.argv[1])
system = system_from_dict(job["system"])
log = []


class Counting:
    # wraps an instance's set_inputs/get_outputs/do_step and logs (call, instance)
    def __init__(self, name, inst):
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "inst", inst)

    def __getattr__(self, attr):
        return getattr(self.inst, attr)

    def __setattr__(self, attr, value):
        setattr(self.inst, attr, value)

    def set_inputs(self, values):
        log.append(("set", self.name))
        return self.inst.set_inputs(values)

    def get_outputs(self):
        log.append(("get", self.name))
        return self.inst.get_outputs()

    def do_step(self, t, h):
        log.append(("step", self.name))
        return self.inst.do_step(t, h)


models = load_models(system)
insts = open_instances(system, models)
result = {}
try:
    sim = CoSimulation(system, models, {n: Counting(n, i) for n, i in insts.items()})
    if job["old"]:
        for inst in sim.insts.values():
            inst.read_before_step = bool(inst.ft_idx)
    out = Path(job["out"])
    out.mkdir(parents=True, exist_ok=True)
    with CsvRecorder(out / "results.csv", sim.columns) as rec:
        sim.recorder = rec
        if job["calls"]:
            sim.initialise()
            step = sim.step_gauss_seidel if system.algorithm == "gauss-seidel" else sim.step_jacobi
            log.clear()
            step(0)
            result["step"] = list(log)
            log.clear()
            step(1, do_step=False)
            result["last"] = list(log)
        else:
            sim.run()
finally:
    for i in insts.values():
        i.close()
print("RESULT" + json.dumps(result))
"""


def simulate(system, out: Path, old_pattern: bool = False, calls: bool = False):
    """results.csv of ``system`` run by cosim.loop in a fresh process (``old_pattern``: every
    instance with a feedthrough output read before its doStep, as the master did before);
    with ``calls``: the FMI calls of step 0 and of the last row, as (call, instance)."""
    job = {"system": system.to_dict(), "out": str(out), "old": old_pattern, "calls": calls}
    p = subprocess.run([sys.executable, "-c", CHILD, json.dumps(job)], capture_output=True, text=True,
                       timeout=600, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 0, p.stderr
    result = json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("RESULT")][-1][6:])
    if calls:
        return [tuple(c) for c in result["step"]], [tuple(c) for c in result["last"]]
    return (out / "results.csv").read_bytes()


def test_calls_per_step_gauss_seidel(fmu_dir, tmp_path):
    """Order controller, plant: the controller (u feeds the plant later in the step, recorded
    as fed) is not read before its doStep; the plant (i_a has direct feedthrough and is
    recorded as read once u is set) is. The last row reads both after setting their inputs."""
    step, last = simulate(paper(fmu_dir, "gauss-seidel"), tmp_path, calls=True)
    assert step == [("set", "controller"), ("step", "controller"), ("get", "controller"),
                    ("set", "plant"), ("get", "plant"), ("step", "plant"), ("get", "plant")]
    assert last == [("set", "controller"), ("get", "controller"), ("set", "plant"), ("get", "plant")]


def test_calls_per_step_jacobi(fmu_dir, tmp_path):
    """Jacobi records the controller as it was after the previous step (recorded as fed):
    no read before its doStep; the plant's feedthrough i_a is read once u is set."""
    step, last = simulate(paper(fmu_dir, "jacobi"), tmp_path, calls=True)
    assert step == [("set", "plant"), ("get", "plant"), ("set", "controller"),
                    ("step", "plant"), ("step", "controller"), ("get", "plant"), ("get", "controller")]
    assert last == [("set", "plant"), ("get", "plant"), ("set", "controller"), ("get", "controller")]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_user_fmu_same_trajectory_as_with_every_read(fmu_dir, pd_fmu, tmp_path, algorithm):
    """The examples' PD controller (u computed in its doStep, every output declared with
    feedthrough) in closed loop with DCMotor: the same bytes as with the read before doStep."""
    s = paper(fmu_dir, algorithm, controller=pd_fmu, stop=0.5)
    new = simulate(s, tmp_path / "new")
    old = simulate(s, tmp_path / "old", old_pattern=True)
    assert len(new.splitlines()) == 502
    assert new == old


@pytest.mark.parametrize("controller", ["AFSMC", "SMC", "PID"])
def test_builtin_controllers_same_trajectory_as_with_every_read(fmu_dir, tmp_path, controller):
    s = paper(fmu_dir, "gauss-seidel", controller=fmu_dir / f"{controller}.fmu", stop=0.5)
    assert simulate(s, tmp_path / "new") == simulate(s, tmp_path / "old", old_pattern=True)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_feedthrough_output_recorded_as_read_is_read_before_the_step(tmp_path, algorithm):
    """A gain y = k u whose output feeds no one is recorded as read once u(t_k) is set:
    it keeps its read before doStep under both algorithms (row k: y = k u(t_k))."""
    import numpy as np

    from cosim.recorder import read_columns
    from cosim.system import system_from_dict
    from fixtures.build_test_fmus import build_fmus
    s = system_from_dict({"stop_time": 1.0, "step": 0.1, "algorithm": algorithm,
                          "instances": {"g": {"fmu": str(build_fmus()["gain"]), "parameters": {"k": 3.0}}},
                          "sources": [{"kind": "ramp", "slope": 2.0, "targets": {"g.u": 0}}]})
    step, last = simulate(s, tmp_path / "calls", calls=True)
    assert step == [("set", "g"), ("get", "g"), ("step", "g"), ("get", "g")]
    simulate(s, tmp_path / "run")
    c = read_columns(tmp_path / "run" / "results.csv", ["time", "g.u", "g.y"])
    np.testing.assert_allclose(c["g.u"], 2.0 * c["time"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(c["g.y"], 6.0 * c["time"], rtol=0, atol=1e-12)
