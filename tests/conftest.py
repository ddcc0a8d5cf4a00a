"""Shared fixtures: FMUs built once per test session, and a small fmpy driver.

The driver talks to the FMUs through fmpy's FMI 2.0 API only (independent of the
project's master), so tests see what any FMI master sees: statuses and log messages.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from cosim.build import build_fmu
from hypothesis import Phase, settings

# `--hypothesis-profile=mutation` (the mutmut configuration in pyproject.toml): fixed seed, no
# shrinking and no example database, so that a mutant fails at its first counterexample.
settings.register_profile("mutation", phases=[Phase.explicit, Phase.generate], database=None,
                          derandomize=True, print_blob=False)
from fmi_callbacks import make_callbacks

STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


def pytest_configure(config):
    config.addinivalue_line("markers", "ci_must_run(tool): a test whose tool CI installs (.ci/run): under "
                                       "CI=true a skip of it is a failure (unless .ci/run named the tool in "
                                       "COSIM_CI_MISSING), so a missing install cannot pass unseen")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    marker = item.get_closest_marker("ci_must_run")
    missing = os.environ.get("COSIM_CI_MISSING", "").split(",")     # what .ci/run could not install
    if (report.skipped and marker is not None and os.environ.get("CI") == "true"
            and not set(marker.args) & set(missing)):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"skipped in CI, where it must run ({reason}): .ci/run installs its tool"


@pytest.fixture(scope="session")
def fmu_path(tmp_path_factory):
    """``fmu_path("DCMotor")`` -> path of that FMU, built once per session."""
    out = tmp_path_factory.mktemp("fmus")
    cache = {}

    def get(model: str) -> Path:
        if model not in cache:
            cache[model] = build_fmu(model, out)
        return cache[model]

    return get


@pytest.fixture(scope="session")
def fmu3_path(tmp_path_factory):
    """``fmu3_path("DCMotor")`` -> path of that model's FMI 3.0 FMU (DCMotor_fmi3.fmu), built
    once per session."""
    out = tmp_path_factory.mktemp("fmus3")
    cache = {}

    def get(model: str) -> Path:
        if model not in cache:
            cache[model] = build_fmu(model, out, fmi=3)
        return cache[model]

    return get


class FmuDriver:
    """Drive one FMI 2.0 co-simulation instance with fmpy and keep its log messages."""

    def __init__(self, path, instance_name="instance", logging_on=False):
        self.path = Path(path)
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variables = {v.name: v for v in self.md.modelVariables}
        self._dir = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="fmu_test_"))
        self.messages = []  # (status name, message)

        self._callbacks = make_callbacks(lambda status, msg: self.messages.append((STATUS[status], msg)))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
        self._open = True

    def initialize(self, parameters=None, inputs=None, start_time=0.0):
        """Setup, set parameters and inputs in initialisation mode, exit it."""
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        self.set({**(parameters or {}), **(inputs or {})})
        self.fmu.exitInitializationMode()

    def set(self, values: dict):
        if values:
            self.fmu.setReal([self.vr[k] for k in values], [float(v) for v in values.values()])

    def get(self, names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def step(self, t, h):
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self):
        if self._open:
            self._open = False
            try:
                self.fmu.terminate()
            except FMICallException:
                pass
            self.fmu.freeInstance()
            shutil.rmtree(self._dir, ignore_errors=True)


@pytest.fixture
def driver():
    """``driver(path, ...)`` opens an :class:`FmuDriver`; all are closed after the test."""
    opened = []

    def open_(path, **kwargs):
        d = FmuDriver(path, **kwargs)
        opened.append(d)
        return d

    yield open_
    for d in opened:
        d.close()
