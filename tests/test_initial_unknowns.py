"""The ``dependencies`` of every FMU's ModelStructure are what the FMU computes.

Every FMU built from ``fmu_sources/*.py`` is driven through fmpy (FMI 2.0, as any importer):

* in Initialization Mode, every known (input and parameter) is perturbed in turn, two
  perturbations of different size and sign (one count for whole-number parameters), and the
  InitialUnknowns are read back: each one that changes must list that known in its
  ``dependencies`` (a missing one lets an importer order the initialisation wrongly; listing
  every input, as no ``dependencies`` attribute means, makes OMSimulator see an algebraic loop
  through every feedback connection);
* a known declared ``dependenciesKind="constant"`` must enter with the same factor for every
  perturbation, value and configuration;
* where an FMU declares its dependencies itself (not the conservative default "all inputs and
  every parameter"), each one it lists must be seen to act in at least one configuration of
  :data:`CONFIGS` (the parameter values under which the defaults hide one, ``L = 0`` for the
  algebraic current, a velocity near the Stribeck velocity, noise switched on);
* after initialisation and one step, perturbing each input changes only the outputs whose
  ModelStructure/Outputs ``dependencies`` list it (and every listed one, where declared).
"""
from __future__ import annotations

import importlib
import random

import pytest

from conftest import FmuDriver
from cosim.build import discover_models

MODELS = sorted(discover_models())

#: parameter values (and a start time) beside the defaults, where the defaults hide a dependency
CONFIGS = {
    "DCMotor": [{"L": 0.0, "omega0": 0.012, "z0": 1e-5}, {"omega0": -0.015, "z0": -2e-5, "i_a0": 0.7}],
    "Sensor": [{"noise_std": 0.1, "counts_per_rev": 1000.0, "seed": 3.0, "delay_samples": 1.0}],
    "SineSignal": [{"phase": 0.4, "amplitude": 2.0, "frequency": 3.0, "offset": 0.5, "start_time": 0.25}],
    "StepSignal": [{"step_time": 0.5, "start_time": 1.0}],
    "RampSignal": [{"start": 0.1, "slope": 2.0, "offset": 0.3, "stop": 2.0, "start_time": 0.5}],
    "ConstantSignal": [{"value": 1.5}],
    "TableSignal": [{"table": "0 1; 1 3; 2 -1", "start_time": 0.5}],
}
#: a second value of a String parameter
OTHER_STRING = {"table": "0 0.5; 1 2; 3 4"}


def _knowns(md):
    inputs = [v for v in md.modelVariables if v.causality == "input"]
    params = [v for v in md.modelVariables if v.causality == "parameter"]
    return inputs, params


def _perturbed(v, x):
    """Other values of variable ``v`` near ``x``, within its min/max."""
    if v.type == "String":
        return [OTHER_STRING.get(v.name, x + " ")]
    if v.declaredType is not None and v.declaredType.name == "IntegerValuedReal":
        candidates = [x + 1.0, x - 1.0]
    else:
        scale = max(abs(x), 1.0)
        candidates = [x + 1e-3 * scale, x - 2.5e-3 * scale]
    lo = float(v.min) if v.min is not None else -float("inf")
    hi = float(v.max) if v.max is not None else float("inf")
    return [c for c in candidates if lo <= c <= hi]


class Probe:
    """One instance of an FMU in Initialization Mode at given parameter values and inputs."""

    def __init__(self, path, config: dict, seed: int):
        self.d = FmuDriver(path)
        md = self.d.md
        self.inputs, self.params = _knowns(md)
        config = dict(config)
        self.start_time = float(config.pop("start_time", 0.0))
        rng = random.Random(seed)
        self.base = {}
        for v in self.params:
            self.base[v.name] = config.get(v.name, v.start if v.type == "String" else float(v.start))
        for v in self.inputs:
            self.base[v.name] = round(rng.uniform(-0.5, 0.5), 3)
        self.unknowns = [u.variable.name for u in md.initialUnknowns]
        self.outputs = [u.variable.name for u in md.outputs]
        self.d.fmu.setupExperiment(startTime=self.start_time)
        self.d.fmu.enterInitializationMode()
        for name, value in self.base.items():
            self._set(name, value)

    def _set(self, name, value):
        if isinstance(value, str):
            self.d.fmu.setString([self.d.vr[name]], [value])
        else:
            self.d.fmu.setReal([self.d.vr[name]], [float(value)])

    def read(self, names):
        return dict(zip(names, self.d.get(names)))

    def effects(self, knowns, names):
        """known -> [(delta, {name: change})] for each perturbation of each known."""
        before = self.read(names)
        result = {}
        for v in knowns:
            x = self.base[v.name]
            result[v.name] = []
            for new in _perturbed(v, x):
                self._set(v.name, new)
                after = self.read(names)
                delta = None if isinstance(x, str) else new - x
                result[v.name].append((delta, {n: after[n] - before[n] for n in names if after[n] != before[n]}))
            self._set(v.name, x)
            assert self.read(names) == before, f"{v.name}: the values did not come back with the value"
        return before, result

    def close(self):
        self.d.close()


def _declared(unknowns, md):
    """unknown name -> (set of known names, {known: kind})"""
    out = {}
    for u in unknowns:
        assert u.dependencies is not None, f"{u.variable.name}: no dependencies attribute"
        names = [v.name for v in u.dependencies]
        kinds = u.dependenciesKind or ["dependent"] * len(names)
        out[u.variable.name] = (set(names), dict(zip(names, kinds)))
    return out


def _ports(model):
    cls = getattr(importlib.import_module(f"fmu_sources.{model}"), model)
    return {p.name: p for p in cls.OUTPUTS}


@pytest.mark.parametrize("model", MODELS)
def test_initial_unknowns_depend_on_what_the_fmu_computes(model, fmu_path):
    path = fmu_path(model)
    ports = _ports(model)
    seen: dict = {}             # unknown -> known names seen to act on it
    factors: dict = {}          # (unknown, known) -> factors seen
    configs = [{}] + CONFIGS.get(model, [])
    declared = None
    for k, config in enumerate(configs):
        probe = Probe(path, config, seed=k)
        try:
            md = probe.d.md
            declared = _declared(md.initialUnknowns, md)
            assert set(probe.unknowns) == set(probe.outputs)
            _, effects = probe.effects(probe.inputs + probe.params, probe.unknowns)
        finally:
            probe.close()
        for known, trials in effects.items():
            for delta, changes in trials:
                for unknown, change in changes.items():
                    deps, kinds = declared[unknown]
                    assert known in deps, (f"{model}: the initial {unknown} changes with {known} "
                                           f"(configuration {config}), which its InitialUnknowns dependencies omit")
                    seen.setdefault(unknown, set()).add(known)
                    if delta is not None:
                        factors.setdefault((unknown, known), []).append(change / delta)
                # a constant factor acts whatever the values: never a zero change
                for unknown, (deps, kinds) in declared.items():
                    if kinds.get(known) == "constant":
                        assert unknown in changes, f"{model}: {unknown} declared constant in {known}, unchanged"
    for (unknown, known), values in factors.items():
        if declared[unknown][1].get(known) == "constant":
            assert max(values) - min(values) <= 1e-9 * max(1.0, abs(values[0])), (unknown, known, values)
    inputs = {v.name for v in probe.inputs}
    for unknown, (deps, _) in declared.items():
        port = ports[unknown]
        must = set()
        if port.initial_depends_on is not None:
            must = deps
        elif port.depends_on is not None:
            must = deps & inputs
        missing = must - seen.get(unknown, set())
        assert not missing, f"{model}: initial {unknown} is declared to depend on {sorted(missing)}, never seen to"


@pytest.mark.parametrize("model", [m for m in MODELS if not m.endswith("Signal")])
def test_outputs_at_a_communication_point_depend_on_the_declared_inputs(model, fmu_path):
    path = fmu_path(model)
    ports = _ports(model)
    seen: dict = {}
    declared = None
    for k, config in enumerate([{}] + CONFIGS.get(model, [])):
        probe = Probe(path, config, seed=10 + k)
        try:
            declared = _declared(probe.d.md.outputs, probe.d.md)
            probe.d.fmu.exitInitializationMode()
            probe.d.step(probe.start_time, 1e-3)
            for v in probe.inputs:    # the inputs of t + h set: a sampled controller's held outputs recomputed
                probe._set(v.name, probe.base[v.name])
            _, effects = probe.effects(probe.inputs, probe.outputs)
        finally:
            probe.close()
        for known, trials in effects.items():
            for _, changes in trials:
                for output in changes:
                    assert known in declared[output][0], (f"{model}: {output} changes with the input {known} at a "
                                                          f"communication point, which its dependencies omit")
                    seen.setdefault(output, set()).add(known)
    for output, (deps, _) in declared.items():
        if ports[output].depends_on is not None:
            assert deps <= seen.get(output, set()), f"{model}: {output} declared on {sorted(deps)}"
