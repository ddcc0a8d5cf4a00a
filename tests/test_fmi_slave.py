"""The FMI wrapper (fmu_sources/servo/fmi_slave.py, signal_fmu.py, documentation.py) in-process.

A small model written for this test (known parameters, ports and dynamics) is
instantiated like pythonfmu does it and driven through the FMI callbacks directly: the
error contract word for word, the step-time tolerance at its edges, fixed parameters,
lazy outputs, FMU state, the GUID check, and the modelDescription additions of
:meth:`ServoSlave.to_xml`, each against hand-written expectations. The built FMUs are
checked end to end by test_fmi_contract.py, test_fmu_metadata.py and test_fmu_state.py.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest
from pythonfmu.enums import Fmi2Status

from fmu_sources.servo import documentation
from fmu_sources.servo.fmi_slave import InvalidValue, Port, ServoSlave
from fmu_sources.servo.parameters import Parameter
from fmu_sources.servo.signal_fmu import SignalSlave


class Toy(ServoSlave):
    """y = gain x + acc, acc' = x (held over the step); rate = acc (state only); outputs at t + h after a step."""

    PARAMETERS = (
        Parameter("gain", "V/rad", 2.0, "the gain", low=0.0, low_inclusive=False, high=10.0, source="paper"),
        Parameter("count", "1", 3.0, "a count", low=1.0, high=5.0, high_inclusive=False, integer=True),
        Parameter("bias", "", 0.0, "a bias"),
    )
    INPUTS = (Port("x", "rad", "input x", start=0.25), Port("z", "rad/s", "input z"))
    OUTPUTS = (Port("y", "V", "gain x + acc", depends_on=("x",)), Port("rate", "s", "acc", depends_on=()),
               Port("both", "N.m", "x + z"))
    DESCRIPTION = "A toy model."
    raise_in_advance = None

    def check_parameter_relations(self):
        return ["gain must exceed bias"] if self.gain <= self.bias else []

    def initialize_state(self):
        if self.bias == 7.0:
            raise RuntimeError("seven")
        self.state = {"acc": 0.0}

    def update_outputs(self):
        self.out_values = [self.gain * self.x + self.state["acc"], self.state["acc"], self.x + self.z]

    def advance(self, t, h):
        if self.raise_in_advance is not None:
            raise self.raise_in_advance
        self.seen = list(self.out_values)        # the outputs at t, as the step found them
        self.state["acc"] += h * self.x
        self.update_outputs()                    # plant-like: the outputs at t + h


def vr(slave, name):
    return {v.name: ref for ref, v in slave.vars.items()}[name]


def started(t0=0.0, **params):
    s = Toy(instance_name="toy")
    s.setup_experiment(t0)
    s.enter_initialization_mode()
    for k, v in params.items():
        s.set_real([vr(s, k)], [v])
    s.exit_initialization_mode()
    return s


def line_of(text: str) -> int:
    """The line of this file that holds ``text``."""
    return next(i for i, line in enumerate(Path(__file__).read_text().splitlines(), start=1) if text in line)


def last_log(s):
    m = s.log_queue[-1]
    return m.status, m.msg


def test_variables_are_registered_from_the_tables():
    s = Toy(instance_name="toy")
    names = [(v.name, str(v.causality), str(v.variability), v.description) for v in s.vars.values()]
    assert [n[0] for n in names] == ["gain", "count", "bias", "x", "z", "y", "rate", "both"]
    assert [n[3] for n in names[3:]] == ["input x", "input z", "gain x + acc", "acc", "x + z"]
    assert s.default_experiment is Toy.DEFAULT_EXPERIMENT
    assert names[0][3] == "the gain (paper)" and names[1][3] == "a count" and names[3][3] == "input x"
    assert [n[1] for n in names] == ["Fmi2Causality.parameter"] * 3 + ["Fmi2Causality.input"] * 2 + \
        ["Fmi2Causality.output"] * 3
    assert [n[2] for n in names] == ["Fmi2Variability.fixed"] * 3 + ["Fmi2Variability.continuous"] * 5
    assert (s.gain, s.count, s.bias, s.x, s.z) == (2.0, 3.0, 0.0, 0.25, 0.0)
    assert s.in_values == [0.25, 0.0] and s.out_values == [0.0, 0.0, 0.0]
    assert s.description == "A toy model." and s.time == 0.0 and s.failure is None and s.state == {}
    assert s.parameter_values() == {"gain": 2.0, "count": 3.0, "bias": 0.0}
    assert s.input_values() == {"x": 0.25, "z": 0.0}
    s.x = 3                                  # a port attribute is its list entry
    assert s.in_values[0] == 3 and s.input_values() == {"x": 3.0, "z": 0.0}
    assert type(s.input_values()["x"]) is float
    assert ServoSlave._describe("d", "") == "d" and ServoSlave._describe("d", "chosen") == "d"


def test_outputs_in_initialisation_and_after_steps_by_hand():
    s = Toy(instance_name="toy")
    s.setup_experiment(1.5)
    s.enter_initialization_mode()
    s.set_real([vr(s, "gain")], [4.0])
    # read in initialisation mode: computed from the parameters and inputs now
    assert s.get_real([vr(s, "y"), vr(s, "both")]) == [1.0, 0.25]
    s.set_real([vr(s, "gain")], [-1.0])      # not valid yet: the outputs keep their values
    s.set_real([vr(s, "x")], [1.0])
    assert s.get_real([vr(s, "y")]) == [1.0]
    s.set_real([vr(s, "gain")], [4.0])
    s.exit_initialization_mode()
    assert s.failure is None and s.time == 1.5
    assert s.get_real([vr(s, "y"), vr(s, "rate"), vr(s, "both")]) == [4.0, 0.0, 1.0]
    assert s.do_step(1.5, 0.5) and s.time == 2.0
    assert s.get_real([vr(s, "y"), vr(s, "rate")]) == [4.5, 0.5]
    s.set_real([vr(s, "x"), vr(s, "z")], [2.0, 3.0])          # the input vector: lazily recomputed
    assert s.get_real([vr(s, "y"), vr(s, "rate"), vr(s, "both")]) == [8.5, 0.5, 5.0]
    assert s.do_step(2.0, 0.25) and s.time == 2.25
    assert s.get_real([vr(s, "rate")]) == [1.0]
    assert s.log_queue == []


def test_inputs_that_feed_no_output_leave_the_outputs_after_initialisation():
    s = started()
    s.inputs_feed_outputs = False
    s.set_real([vr(s, "x"), vr(s, "z")], [2.0, 3.0])
    assert s.get_real([vr(s, "both")]) == [0.25]             # not recomputed
    s.set_real([vr(s, "x")], [5.0])                            # one input: always marks
    assert s.get_real([vr(s, "both")]) == [8.0]
    fresh = Toy(instance_name="toy")
    fresh.inputs_feed_outputs = False
    fresh.setup_experiment(0.0)
    fresh.enter_initialization_mode()
    fresh.set_real([vr(fresh, "x"), vr(fresh, "z")], [2.0, 3.0])   # before initialisation: marks
    assert fresh.get_real([vr(fresh, "both")]) == [5.0]


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf])
def test_step_sizes_that_are_not_finite_and_positive_are_refused(h):
    s = started(t0=0.5)
    assert s.do_step(0.5, h) is False
    message = (f"Toy: doStep with communicationStepSize = {h!r} s at t = 0.5 s; it must be a finite number > 0")
    assert s.failure == message and last_log(s) == (Fmi2Status.error, message)
    assert s.time == 0.5
    # every further step fails, naming the first failure
    assert s.do_step(0.5, 1e-3) is False
    assert last_log(s) == (Fmi2Status.error, f"Toy: cannot step after an earlier failure: {message}")
    assert s.failure == message and s.time == 0.5


@pytest.mark.parametrize("now, offset, ok", [
    (0.5, 0.9e-9, True), (0.5, -0.9e-9, True), (0.5, 1.1e-9, False), (0.5, -1.1e-9, False),
    (-0.5, 0.9e-9, True), (-0.5, -1.1e-9, False),
    (1.0, 0.9e-9, True), (1.0, 1.1e-9, False),
    (100.0, 0.9e-7, True), (100.0, -0.9e-7, True), (100.0, 1.1e-7, False), (100.0, -1.1e-7, False),
    (-100.0, 0.9e-7, True), (-100.0, -0.9e-7, True), (-100.0, 1.1e-7, False), (-100.0, -1.1e-7, False),
    (1.5, 1.4e-9, True), (1.5, -1.4e-9, True), (-1.5, 1.4e-9, True), (-1.5, -1.4e-9, True),
    (0.0, 1e-9, True), (0.0, -1e-9, True), (0.0, 1.01e-9, False),
    (0.5, math.nan, False),
])
def test_step_start_tolerance_is_relative_above_one_second(now, offset, ok):
    s = started(t0=now)
    t = now + offset
    assert s.do_step(t, 0.25) is ok
    if ok:
        assert s.time == t + 0.25 and s.failure is None
    else:
        assert s.time == now
        assert s.failure == (f"Toy: doStep from currentCommunicationPoint = {t!r} s, but the FMU is at "
                             f"t = {now!r} s (a step starts where the previous one ended, at the start time "
                             "or at a restored FMU state)")


def test_non_finite_inputs_and_errors_in_the_model_fail_the_step_in_one_line():
    s = started(t0=0.5)
    s.set_real([vr(s, "z")], [math.nan])
    assert s.do_step(0.5, 0.1) is False
    assert s.failure == "Toy: input z = nan at t = 0.5 s is not finite"
    s = started()
    s.set_real([vr(s, "x")], [-math.inf])
    assert not s.do_step(0.0, 0.1) and s.failure == "Toy: input x = -inf at t = 0 s is not finite"
    s = started(t0=0.123456789012)
    s.raise_in_advance = ZeroDivisionError("float division by zero")
    assert not s.do_step(0.123456789012, 0.1)
    # the last frame in the model's code: Toy.advance's raise, in this file
    assert s.failure == ("Toy: ZeroDivisionError in the step from t = 0.123456789 s: float division by zero "
                         f"(test_fmi_slave.py:{line_of('raise self.raise_in_advance')} in advance)")
    assert last_log(s) == (Fmi2Status.error, s.failure)
    s = started()
    s.raise_in_advance = InvalidValue("Toy: x too large")
    assert not s.do_step(0.0, 0.1) and s.failure == "Toy: x too large" and s.time == 0.0
    # a good step first refreshes outputs that an input change left stale
    s = started()
    s.set_real([vr(s, "x")], [1.0])
    assert s._dirty
    assert s.do_step(0.0, 0.1) and not s._dirty
    assert s.seen == [2.0, 0.0, 1.0] and s.out_values == [2.1, 0.1, 1.0]


def test_invalid_parameters_fail_initialisation_naming_each():
    s = started(gain=0.0, count=2.5)
    assert s.failure == ("Toy: parameter gain = 0 V/rad is out of range; allowed range: 0 < gain <= 10; "
                         "parameter count = 2.5 is not an integer; gain must exceed bias")
    assert last_log(s) == (Fmi2Status.error, s.failure)
    assert not s.do_step(0.0, 0.1)
    s = started(count=5.0)
    assert s.failure == "Toy: parameter count = 5 1 is out of range; allowed range: 1 <= count < 5"
    s = started(bias=7.0, gain=8.0)
    raised = line_of('raise RuntimeError("seven")')
    assert s.failure == f"Toy: RuntimeError during initialisation: seven (test_fmi_slave.py:{raised} in initialize_state)"
    assert started(gain=10.0, count=1.0).failure is None


def test_fixed_parameters_are_refused_after_initialisation():
    s = Toy(instance_name="toy")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.set_real([vr(s, "gain")], [3.0])
    assert s.gain == 3.0 and s.log_queue == []
    s.exit_initialization_mode()
    s.set_real([vr(s, "gain")], [5.0])
    assert s.gain == 3.0
    assert last_log(s) == (Fmi2Status.error, "Toy: parameter gain is fixed and cannot be set after initialisation "
                                             "(value 5.0 refused, 3.0 kept; fmi2Reset and initialise again to "
                                             "change it)")
    assert s.failure is None and s.do_step(0.0, 0.1)
    assert s.get_real([vr(s, "gain"), vr(s, "y")]) == [3.0, 0.75 + 0.025]


def test_fmu_state_round_trip_into_a_fresh_instance():
    s = started(gain=3.0)
    s.set_real([vr(s, "x")], [1.0])
    assert s.do_step(0.0, 0.5)
    snap = s._get_fmu_state()
    assert snap == {"variables": {"gain": 3.0, "count": 3.0, "bias": 0.0, "x": 1.0, "z": 0.0, "y": 3.5,
                                  "rate": 0.5, "both": 1.0},
                    "state": {"acc": 0.5}, "time": 0.5, "failure": None, "dirty": False, "initialized": True}
    s.state["acc"] = 99.0
    assert snap["state"] == {"acc": 0.5}               # a copy
    other = Toy(instance_name="other")
    other._set_fmu_state(snap)
    snap["state"]["acc"] = -1.0
    assert other.state == {"acc": 0.5} and other.time == 0.5 and other.gain == 3.0 and other._initialized
    assert other.do_step(0.5, 0.5) and other.get_real([vr(other, "rate"), vr(other, "y")]) == [1.0, 4.0]
    # a snapshot taken before initialisation restores an uninitialised instance
    fresh = Toy(instance_name="fresh")
    early = fresh._get_fmu_state()
    assert early["initialized"] is False and early["dirty"] is True
    other._set_fmu_state(early)
    assert not other._initialized and other.state == {} and other.time == 0.0 and other._dirty
    failed = started(gain=-1.0)
    snap = failed._get_fmu_state()
    assert snap["failure"] == failed.failure and snap["initialized"] is False
    other._set_fmu_state(snap)
    assert other.failure == failed.failure and not other.do_step(0.0, 0.1)


def test_guid_is_stable_and_follows_the_interface(tmp_path):
    a, b = Toy(instance_name="a"), Toy(instance_name="b")
    assert a.guid == b.guid and len(a.guid) == 36

    class Toy2(Toy):
        PARAMETERS = Toy.PARAMETERS[:2] + (Parameter("bias", "", 1.0, "a bias"),)

    class Toy3(Toy):
        OUTPUTS = Toy.OUTPUTS[:2] + (Port("both", "V", "x + z"),)

    assert len({a.guid, Toy2(instance_name="c").guid, Toy3(instance_name="d").guid}) == 3
    resources = tmp_path / "resources"
    resources.mkdir()
    assert Toy(instance_name="e", resources=str(resources)).guid == a.guid     # no modelDescription.xml: fine
    (tmp_path / "modelDescription.xml").write_text(f'<fmiModelDescription guid="{{{a.guid}}}"/>')
    Toy(instance_name="f", resources=str(resources))                          # the same guid: fine
    (tmp_path / "modelDescription.xml").write_text('<fmiModelDescription guid="{0000}"/>')
    with pytest.raises(InvalidValue) as exc:
        Toy(instance_name="g", resources=str(resources))
    assert str(exc.value) == (f"Toy: fmi2Instantiate refused: the modelDescription.xml of this FMU has guid "
                              f"'{{0000}}', but the model is {a.guid!r} (the file was changed or comes from "
                              "another build)")
    (tmp_path / "modelDescription.xml").write_text("<not xml")
    Toy(instance_name="h", resources=str(resources))                          # unreadable: nothing to compare


def test_model_description_additions_by_hand(monkeypatch):
    monkeypatch.delenv("SOURCE_DATE_EPOCH", raising=False)
    root = Toy(instance_name="toy").to_xml()
    assert "generationDateAndTime" not in root.attrib
    assert root.get("description").startswith("A toy model. Model code in Python (pythonfmu), run by a CPython ")
    children = [c.tag for c in root]
    assert children[children.index("CoSimulation") + 1:children.index("CoSimulation") + 3] == \
        ["UnitDefinitions", "TypeDefinitions"]
    assert {u.tag for u in root.find("UnitDefinitions")} == {"Unit"}
    assert {u.tag for u in root.find("ModelStructure/Outputs")} == {"Unknown"}
    assert {u.tag for u in root.find("ModelStructure/InitialUnknowns")} == {"Unknown"}
    assert [e.tag for e in root.find("DefaultExperiment").iter()] == ["DefaultExperiment"]
    assert {k: float(v) for k, v in root.find("DefaultExperiment").attrib.items()} == \
        {"startTime": 0.0, "stopTime": 10.0, "stepSize": 1e-3}
    units = {u.get("name"): (u.find("BaseUnit").attrib if u.find("BaseUnit") is not None else None)
             for u in root.find("UnitDefinitions")}
    assert units == {"1": None, "N.m": {"kg": "1", "m": "2", "s": "-2"}, "V": {"kg": "1", "m": "2", "s": "-3", "A": "-1"},
                     "V/rad": {"kg": "1", "m": "2", "s": "-3", "A": "-1", "rad": "-1"}, "rad": {"rad": "1"},
                     "rad/s": {"rad": "1", "s": "-1"}, "s": {"s": "1"}}
    assert [u.get("name") for u in root.find("UnitDefinitions")] == sorted(units)
    simple = root.find("TypeDefinitions/SimpleType")
    assert simple.attrib == {"name": "IntegerValuedReal",
                             "description": "a Real that takes whole numbers only (a count, a switch or a seed)"}
    assert simple.find("Real") is not None
    svs = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    gain, count, bias = (svs[n].find("Real") for n in ("gain", "count", "bias"))
    assert (gain.get("unit"), gain.get("min"), gain.get("max"), gain.get("declaredType")) == ("V/rad", "0", "10", None)
    assert (count.get("unit"), count.get("min"), count.get("max"), count.get("declaredType")) == \
        ("1", "1", "5", "IntegerValuedReal")
    assert (bias.get("unit"), bias.get("min"), bias.get("max")) == (None, None, None)
    assert svs["gain"].find("Annotations/Tool").attrib == {"name": "servo-cosim"}
    assert svs["gain"].find("Annotations/Tool/Range").attrib == {"minExclusive": "true"}
    assert svs["count"].find("Annotations/Tool/Range").attrib == {"maxExclusive": "true"}
    assert svs["bias"].find("Annotations") is None
    assert [svs[n].find("Real").get("unit") for n in ("x", "z", "y", "rate", "both")] == ["rad", "rad/s", "V", "s", "N.m"]
    index = {name: str(i) for i, name in enumerate(svs, start=1)}
    outputs = [u.attrib for u in root.find("ModelStructure/Outputs")]
    assert outputs == [{"index": index["y"], "dependencies": index["x"]}, {"index": index["rate"], "dependencies": ""},
                       {"index": index["both"], "dependencies": f"{index['x']} {index['z']}"}]
    # Initialization Mode, by default: the direct inputs and every parameter (ascending indices)
    params = " ".join(index[n] for n in ("gain", "count", "bias"))
    assert [u.attrib for u in root.find("ModelStructure/InitialUnknowns")] == \
        [{"index": index["y"], "dependencies": f"{params} {index['x']}"},
         {"index": index["rate"], "dependencies": params},
         {"index": index["both"], "dependencies": f"{params} {index['x']} {index['z']}"}]
    assert [c.tag for c in root.find("ModelStructure")] == ["Outputs", "InitialUnknowns"]
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "86400")
    root = Toy(instance_name="toy").to_xml()
    assert root.get("generationDateAndTime") == "1970-01-02T00:00:00Z"

    class Plain(Toy):             # no integer parameter: no TypeDefinitions; a description naming Python kept
        PARAMETERS = Toy.PARAMETERS[:1]
        DESCRIPTION = "Runs in Python."

    root = Plain(instance_name="p").to_xml()
    assert root.find("TypeDefinitions") is None and root.get("description") == "Runs in Python."

    class Bare(Toy):              # no description at all: the run-time requirements alone
        DESCRIPTION = ""

    from fmu_sources.servo.fmi_slave import RUNTIME_REQUIREMENTS
    assert Bare(instance_name="b").to_xml().get("description") == RUNTIME_REQUIREMENTS


def test_initial_unknowns_as_declared_and_a_wrong_declaration_refused():
    class Declared(Toy):          # rate starts at bias (constant factor); y from x and gain; both from nothing
        OUTPUTS = (Port("y", "V", "", depends_on=("x",), initial_depends_on=("x", "gain")),
                   Port("rate", "s", "", depends_on=(), initial_depends_on=("bias",), initial_constant=("bias",)),
                   Port("both", "N.m", "", initial_depends_on=()))

    root = Declared(instance_name="d").to_xml()
    index = {sv.get("name"): str(i) for i, sv in enumerate(root.find("ModelVariables"), start=1)}
    assert [u.attrib for u in root.find("ModelStructure/InitialUnknowns")] == [
        {"index": index["y"], "dependencies": f"{index['gain']} {index['x']}"},
        {"index": index["rate"], "dependencies": index["bias"], "dependenciesKind": "constant"},
        {"index": index["both"], "dependencies": ""}]
    html = documentation.render(Declared)
    assert "<td>x, gain</td>" in html and "<td>bias</td></tr>" in html and "<td>none</td></tr>" in html

    class Mixed(Toy):             # kinds follow the ascending indices: gain (constant) before x (dependent)
        OUTPUTS = (Port("y", "V", "", depends_on=("x",), initial_depends_on=("x", "gain"), initial_constant=("gain",)),
                   Toy.OUTPUTS[1], Toy.OUTPUTS[2])

    y = Mixed(instance_name="m").to_xml().find("ModelStructure/InitialUnknowns/Unknown")
    assert y.get("dependenciesKind") == "constant dependent"

    for wrong, constant, message in (
            (("x", "y"), (), "Wrong: output y: initial dependency 'y' is neither an input nor a parameter"),
            (("x",), ("gain",), "Wrong: output y: 'gain' is declared constant but is not among its initial dependencies")):
        class Wrong(Toy):         # an output is no known; a constant known must be among the dependencies
            OUTPUTS = (Port("y", "V", "", initial_depends_on=wrong, initial_constant=constant),)

        with pytest.raises(ValueError) as exc:
            Wrong(instance_name="w").to_xml()
        assert str(exc.value) == message


def interface(inputs, outputs, parameters=()):
    class Same(ServoSlave):       # one model name: the GUID then depends on the interface alone
        PARAMETERS = parameters
        INPUTS = inputs
        OUTPUTS = outputs

        def advance(self, t, h):
            pass
    return Same(instance_name="s").guid


def test_guid_depends_on_names_causality_units_and_parameters():
    p, q = Port("p", "rad", "p"), Port("q", "rad", "q")
    base = interface((p,), (q,), (Parameter("k", "1", 1.0, "k"),))
    assert base == interface((p,), (q,), (Parameter("k", "1", 1.0, "another description"),))
    others = [interface((p,), (Port("r", "rad", "q"),), (Parameter("k", "1", 1.0, "k"),)),     # a name
              interface((), (p, q), (Parameter("k", "1", 1.0, "k"),)),                          # a causality
              interface((p,), (Port("q", "s", "q"),), (Parameter("k", "1", 1.0, "k"),)),        # a unit
              interface((p,), (q,), (Parameter("k", "1", 2.0, "k"),)),                          # a default
              interface((p,), (q,), (Parameter("k", "s", 1.0, "k"),))]                          # a parameter unit
    assert len({base, *others}) == 6


def test_port_attributes_are_documented_list_entries():
    class Local(Toy):
        INPUTS = (Port("a", "rad", "input a"), Port("b", "rad", "input b"))
        OUTPUTS = (Port("c", "V", "output c"),)

        def update_outputs(self):
            self.out_values = [self.a - self.b]

    assert (Local.a.__doc__, Local.b.__doc__, Local.c.__doc__) == ("input a", "input b", "output c")
    s = Local(instance_name="l")
    s.b = 2.0
    assert s.in_values == [0.0, 2.0] and s.b == 2.0
    s.out_values[0] = 5.0
    assert s.c == 5.0
    s.c = 7.0
    assert s.out_values == [7.0]


def test_a_guid_mismatch_is_logged_as_fatal(tmp_path):
    logged = []

    class Logging(Toy):
        def log(self, msg, status=Fmi2Status.ok, category=None, debug=None):
            logged.append((status, msg))

    (tmp_path / "resources").mkdir()
    (tmp_path / "modelDescription.xml").write_text('<fmiModelDescription guid="{0000}"/>')
    with pytest.raises(InvalidValue) as exc:
        Logging(instance_name="g", resources=str(tmp_path / "resources"))
    assert logged == [(Fmi2Status.fatal, str(exc.value))]


def test_documentation_page_and_tables_by_hand():
    page = documentation.render(Toy)
    assert "<title>Toy</title>" in page and "<h1>Toy</h1>" in page and "<p>A toy model.</p>" in page
    assert ("<tr><td>gain</td><td>V/rad</td><td>2</td><td>0 &lt; gain &lt;= 10</td><td>the gain</td>"
            "<td>paper</td></tr>") in page
    assert "<tr><td>x</td><td>rad</td><td>input x</td></tr>" in page
    assert "<tr><td>y</td><td>V</td><td>gain x + acc</td><td>x</td><td>x, every parameter</td></tr>" in page
    assert "<tr><td>rate</td><td>s</td><td>acc</td><td>none (state only)</td><td>every parameter</td></tr>" in page
    assert ("<tr><td>both</td><td>N.m</td><td>x + z</td><td>all inputs</td><td>all inputs and every parameter</td>"
            "</tr>") in page
    assert "<th>name</th><th>unit</th><th>default</th><th>allowed range</th>" in page
    assert "<p>start 0.0 s, stop 10.0 s, communication step 0.001 s.</p>" in page
    assert "<h2>Equations</h2><ul></ul>" in page

    class WithEquations(Toy):
        EQUATIONS = ("y = g x", "a < b")

    assert "<ul><li><code>y = g x</code></li><li><code>a &lt; b</code></li></ul>" in documentation.render(WithEquations)
    assert ("<h2>Inputs</h2><table><thead><tr><th>name</th><th>unit</th><th>description</th></tr></thead><tbody>"
            "<tr><td>x</td><td>rad</td><td>input x</td></tr><tr><td>z</td><td>rad/s</td><td>input z</td></tr>"
            "</tbody></table>") in page
    assert ("<h2>Outputs</h2><table><thead><tr><th>name</th><th>unit</th><th>description</th>"
            "<th>direct dependency on</th><th>in Initialization Mode depends on</th></tr></thead>") in page
    assert ("<h2>Parameters</h2><table><thead><tr><th>name</th><th>unit</th><th>default</th><th>allowed range</th>"
            "<th>description</th><th>source</th></tr></thead>") in page

    class TwoInputs(Toy):
        OUTPUTS = (Port("y", "V", "from both", depends_on=("x", "z")),)

    assert "<tr><td>y</td><td>V</td><td>from both</td><td>x, z</td><td>x, z, every parameter</td></tr>" in documentation.render(TwoInputs)
    assert documentation.markdown_ports_table((Port("flag", "", "a flag"),), ()).endswith(
        "| `flag` | input | - | a flag |\n")
    assert documentation.markdown_parameter_table(Toy.PARAMETERS) == (
        "| name | unit | default | allowed range | description | source |\n"
        "| --- | --- | --- | --- | --- | --- |\n"
        "| `gain` | V/rad | 2 | 0 < gain <= 10 | the gain | paper |\n"
        "| `count` | 1 | 3 | 1 <= count < 5 | a count | chosen |\n"
        "| `bias` | - | 0 | bias finite | a bias | chosen |\n")
    assert documentation.markdown_ports_table(Toy.INPUTS, Toy.OUTPUTS[:1]) == (
        "| variable | causality | unit | description |\n| --- | --- | --- | --- |\n"
        "| `x` | input | rad | input x |\n| `z` | input | rad/s | input z |\n| `y` | output | V | gain x + acc |\n")


class Ramp2(SignalSlave):
    PARAMETERS = (Parameter("k", "1", 2.0, "slope"),)

    def shape(self, t, order):
        if t > 5.0:
            raise ValueError("past the end")
        return (self.k * t * t, 2 * self.k * t, 2 * self.k)[order]


def test_signal_slave_outputs_at_the_communication_points():
    s = Ramp2(instance_name="r")
    assert s.INPUTS == () and [p.name for p in s.OUTPUTS] == ["y", "dy", "d2y"]
    assert all(p.depends_on == () for p in s.OUTPUTS)
    s.setup_experiment(1.5)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s.state == {} and s.out_values == [4.5, 6.0, 4.0]
    assert s.do_step(1.5, 0.5) and s.out_values == [8.0, 8.0, 4.0]
    assert s.do_step(2.0, 3.5) is False
    assert s.failure == "Ramp2: past the end at t = 5.5 s"
    late = Ramp2(instance_name="late")
    late.setup_experiment(6.0)
    late.enter_initialization_mode()
    late.exit_initialization_mode()
    assert late.failure == "Ramp2: past the end at t = 6 s"
    with pytest.raises(NotImplementedError):
        SignalSlave.shape(s, 0.0, 0)
