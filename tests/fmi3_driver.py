"""Drive an FMI 3.0 co-simulation FMU with fmpy's FMU3Slave behind the interface of the
FMI 2.0 test driver (conftest.FmuDriver), so that the FMI 2.0 tests' probes run unchanged
on the FMI 3.0 variant of each model.

``Fmu3Driver(path).fmu`` answers the FMI 2.0 calls the tests make (setupExperiment,
enterInitializationMode, setReal, getReal, setString, doStep, ...) with their FMI 3.0
counterparts: setupExperiment's start and stop time go to fmi3EnterInitializationMode,
Real is Float64. Log messages are kept as (status name, text), as FmuDriver keeps them.
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave

STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL"]


class Fmi2Calls:
    """FMI 2.0 method names over an fmpy FMU3Slave."""

    def __init__(self, slave: FMU3Slave):
        self.slave = slave
        self.start_time, self.stop_time, self.tolerance = 0.0, None, None

    def setupExperiment(self, tolerance=None, startTime=0.0, stopTime=None):
        self.start_time, self.stop_time, self.tolerance = startTime, stopTime, tolerance

    def enterInitializationMode(self):
        self.slave.enterInitializationMode(tolerance=self.tolerance, startTime=self.start_time,
                                           stopTime=self.stop_time)

    def exitInitializationMode(self):
        self.slave.exitInitializationMode()

    def setReal(self, vrs, values):
        self.slave.setFloat64(vrs, values)

    def getReal(self, vrs):
        return self.slave.getFloat64(vrs)

    def setString(self, vrs, values):
        self.slave.setString(vrs, values)

    def getString(self, vrs):
        return self.slave.getString(vrs)

    def doStep(self, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint=True):
        self.slave.doStep(currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint)

    def terminate(self):
        self.slave.terminate()

    def reset(self):
        self.slave.reset()

    def freeInstance(self):
        self.slave.freeInstance()

    def __getattr__(self, name):         # getFMUState, setFMUState, ... as they are
        return getattr(self.slave, name)


class Fmu3Driver:
    """One FMI 3.0 co-simulation instance, with conftest.FmuDriver's methods."""

    def __init__(self, path, instance_name="instance", logging_on=False):
        self.path = Path(path)
        self.md = read_model_description(str(path))
        assert self.md.fmiVersion == "3.0", self.md.fmiVersion
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variables = {v.name: v for v in self.md.modelVariables}
        self._dir = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="fmu3_test_"))
        self.messages = []  # (status name, message)
        self.slave = FMU3Slave(guid=self.md.guid, unzipDirectory=self._dir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        self.slave.instantiate(loggingOn=logging_on, logMessage=self._log)
        self.fmu = Fmi2Calls(self.slave)
        self._open = True

    def _log(self, env, status, category, message):
        self.messages.append((STATUS[status] if 0 <= status < len(STATUS) else str(status),
                              message.decode("utf-8", "replace")))

    def initialize(self, parameters=None, inputs=None, start_time=0.0):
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
