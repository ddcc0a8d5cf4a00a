"""System files and interfaces at the input boundary: a file that cannot be a system is refused
in one line before it is read (a FIFO, a device, another encoding, an FMU), a field whose
default would change the experiment is required, a name never becomes a path, an input that
nothing feeds is warned about (or declared), and a swapped-in FMU needs only what makes it
part of the loop."""
import json
import os
import textwrap
import warnings
from pathlib import Path

import pytest

import cosim
from cosim.errors import ConfigError, CosimWarning
from cosim.system_files import load_system
from cli_helpers import copy_fmus, run_cli

ROOT = Path(__file__).parents[1]
PAPER = (ROOT / "cosim" / "systems" / "paper.toml").read_text()
THETA_LINK = '  { from = "plant.theta", to = "controller.theta" },\n'


def write(tmp_path, text, name="sys.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def refused(path) -> str:
    with pytest.raises(ConfigError) as e:
        load_system(path)
    text = str(e.value)
    assert "\n" not in text
    return text


# ------------------------------------------------------------------ files that are no system
@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_a_fifo_is_refused_before_it_is_read(tmp_path, suffix):
    fifo = tmp_path / f"pipe{suffix}"
    os.mkfifo(fifo)                 # reading it would block forever
    assert "named pipe (FIFO)" in refused(fifo)


def test_a_device_is_refused(tmp_path):
    assert "/dev/zero is a device" in refused(Path("/dev/zero"))


@pytest.mark.parametrize("encoding,words", [("utf-16", "looks like UTF-16"), ("latin-1", ":1: not UTF-8 text: byte 0xe9")])
def test_another_encoding_names_the_line(tmp_path, encoding, words):
    path = tmp_path / "sys.toml"
    path.write_bytes(PAPER.replace("paper scenario", "paper scénario").encode(encoding))
    assert words in refused(path)


def test_an_fmu_given_as_the_system_names_the_right_option(tmp_path):
    path = tmp_path / "Model.fmu"
    path.write_bytes(b"PK\x05\x06" + b"\0" * 18)
    text = refused(path)
    assert "not a system file" in text and "--controller" in text and "--plant" in text


def test_a_json_key_given_twice_is_refused(tmp_path):
    path = write(tmp_path, '{"stop_time": 1.0, "step": 0.1, "stop_time": 2.0, "instances": {}}', "sys.json")
    assert "'stop_time' appears twice" in refused(path)


def test_deep_nesting_is_one_line(tmp_path):
    path = write(tmp_path, "[" * 100_000 + "]" * 100_000, "sys.json")
    assert "invalid JSON" in refused(path)


# ------------------------------------------------------------------ meaning never changed silently
def test_targets_written_as_a_list_are_refused_not_given_order_zero(tmp_path):
    text = PAPER.replace('targets = { "controller.theta_ref" = 0, "controller.omega_ref" = 1, "controller.alpha_ref" = 2 }',
                         'targets = ["controller.theta_ref", "controller.omega_ref", "controller.alpha_ref"]')
    assert text != PAPER
    msg = refused(write(tmp_path, text))
    assert "source #1: 'targets' must be a table of input -> derivative order" in msg


def test_the_measure_window_is_written_not_assumed(tmp_path):
    msg = refused(write(tmp_path, PAPER.replace("window_start = 2.0", "")))
    assert "metrics: 'window_start' is required" in msg


@pytest.mark.parametrize("field,value,words", [
    ("name", '"x"', None),
    ("name", '"' + "n" * 1000 + '"', "at most 200 characters"),
    ("name", "5", "system name must be a string"),
])
def test_the_system_name_is_bounded_text(tmp_path, field, value, words):
    text = PAPER.replace('name = "paper scenario: DC motor position control, LuGre friction, sine load"',
                         f"{field} = {value}")
    if words is None:
        assert load_system(write(tmp_path, text)).name == "x"
    else:
        assert words in refused(write(tmp_path, text))


def test_broken_mathtext_in_a_label_is_refused_before_the_run(tmp_path):
    msg = refused(write(tmp_path, PAPER.replace('ylabel = "torque [N.m]"', 'ylabel = "$x^$"', 1)))
    assert "figure 'fig2_friction.png' ylabel '$x^$': broken mathtext" in msg
    ok = load_system(write(tmp_path, PAPER.replace('ylabel = "angle [rad]"', r'ylabel = "$\\theta$ [rad], cost in $"')))
    assert ok.figures[2].ylabel.startswith("$")


@pytest.mark.parametrize("name", ["../X", "x/../../etc/NAME", "a.b", "", "1st"])
def test_an_instance_name_is_never_a_path(tmp_path, name):
    text = PAPER.replace("[instances.plant]", f'[instances."{name}"]')
    assert "a name is 1-64 characters" in refused(write(tmp_path, text))


@pytest.mark.parametrize("file", ["../fig.png", "/tmp/fig.png", "sub/fig.png", "fig.svg"])
def test_a_figure_file_is_a_plain_name(tmp_path, file):
    assert "figure file" in refused(write(tmp_path, PAPER.replace('file = "fig2_friction.png"', f'file = "{file}"')))


# ------------------------------------------------------------------ inputs nothing feeds
def _run_warnings(system, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = cosim.run(system, stop_time=0.01, figures=False, **kw)
    return res, [str(w.message) for w in caught if issubclass(w.category, CosimWarning)]


def test_a_deleted_connection_is_warned_about_naming_the_input_and_its_value(tmp_path):
    assert THETA_LINK in PAPER
    path = write(tmp_path, PAPER.replace(THETA_LINK, ""))
    res, caught = _run_warnings(str(path))
    assert len(caught) == 1, caught
    assert "fed by no connection or source: controller.theta (held at 0" in caught[0]
    assert (res["controller.theta"] == 0).all()
    assert res.metrics["unfed_inputs"] == {"controller.theta": 0.0} and "unfed_inputs" not in res.measures
    _, none = _run_warnings(str(ROOT / "cosim" / "systems" / "paper.toml"))
    assert none == []


def test_an_input_declared_unconnected_is_not_warned_about(tmp_path):
    text = PAPER.replace(THETA_LINK, "").replace("connections = [", 'unconnected = ["controller.theta"]\nconnections = [')
    system = load_system(write(tmp_path, text))
    assert system.unconnected == ["controller.theta"]
    assert json.loads(system.to_json())["unconnected"] == ["controller.theta"]
    _, caught = _run_warnings(system)
    assert caught == []


def test_an_input_declared_unconnected_but_fed_is_refused(tmp_path):
    text = PAPER.replace("connections = [", 'unconnected = ["controller.theta"]\nconnections = [')
    assert "declared unconnected but is fed by connection from plant.theta" in refused(write(tmp_path, text))


def test_every_interface_problem_is_listed_at_once(tmp_path):
    text = PAPER.replace('to = "controller.omega"', 'to = "controller.omegaa"').replace(
        'from = "plant.theta"', 'from = "plant.thetaa"')
    with pytest.raises(ConfigError) as e:
        cosim.run(str(write(tmp_path, text)), stop_time=0.01, figures=False)
    msg = str(e.value)
    assert "\n" not in msg and "'thetaa'" in msg and "'omegaa'" in msg
    assert "did you mean 'omega'?" in msg        # omega is fed by nothing: the hint is right


# ------------------------------------------------------------------ a swapped-in controller
CONTROLLER = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real


class {name}(Fmi2Slave):
    """P controller on the inputs {inputs}: u = -k (theta - theta_ref)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 50.0
        self.u = 0.0
        for n in {inputs!r}:
            setattr(self, n, 0.0)
            self.register_variable(Real(n, causality=Fmi2Causality.input))
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        self.u = -self.k * (getattr(self, "theta", 0.0) - getattr(self, "theta_ref", 0.0))
        return True
'''


@pytest.fixture(scope="module")
def small_controllers(tmp_path_factory):
    from pythonfmu import FmuBuilder
    out = tmp_path_factory.mktemp("small_ctrl")
    fmus = {}
    for name, inputs in (("ThetaOnly", ("theta_ref", "theta")), ("RefOnly", ("theta_ref",))):
        script = out / f"{name}.py"
        script.write_text(CONTROLLER.format(name=name, inputs=inputs))
        fmus[name] = Path(FmuBuilder.build_FMU(script, dest=out))
    return fmus


def test_a_controller_with_theta_ref_and_theta_only_runs(small_controllers):
    res, caught = _run_warnings(None, controller=str(small_controllers["ThetaOnly"]))
    assert "controller.theta" in res.columns and "controller.omega" not in res.columns
    notes = " ".join(caught)
    assert "links skipped" in notes and "plant.omega -> controller.omega" in notes
    assert "fed by no connection" not in notes
    assert res["plant.theta"][-1] != 0 and (res["controller.u"] != 0).any()


def test_a_controller_without_a_measured_input_is_refused_naming_them(small_controllers):
    with pytest.raises(ConfigError) as e:
        cosim.run(controller=str(small_controllers["RefOnly"]), stop_time=0.01, figures=False)
    msg = str(e.value)
    assert "instance 'controller' (RefOnly.fmu) has none of the inputs the system connects (theta, omega)" in msg


# ------------------------------------------------------------------ through the command
def test_fifo_and_device_through_the_command_never_hang(tmp_path, fmu_path):
    fmu_dir = copy_fmus(tmp_path / "fmus", fmu_path, ("DCMotor", "AFSMC"))
    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    for target in (fifo, "/dev/zero"):
        p = run_cli("run", "--system", str(target), cwd=tmp_path, fmu_dir=fmu_dir, timeout=60)
        assert p.returncode == 2 and p.stderr.count("\n") == 1 and p.stderr.startswith("cosim: error: "), p.stderr
    p = run_cli("run", "--system", str(write(tmp_path, PAPER.replace(THETA_LINK, ""))), "--stop-time", "0.01",
                "--no-figures", "--out", str(tmp_path / "run"), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert p.stderr.splitlines()[0].startswith("cosim: warning: input fed by no connection or source: controller.theta")


def test_an_ssp_export_keeps_the_declared_unconnected_inputs_and_the_limits(tmp_path, fmu_path, monkeypatch):
    """Both were lost on export: the imported system then warned about an input its author had
    declared, and ran with the default bound instead of the file's (inf = unbounded)."""
    from cosim.ssp import import_ssp
    fmu_dir = copy_fmus(tmp_path / "fmus", fmu_path, ("DCMotor", "AFSMC", "SineSignal"))
    monkeypatch.setenv("COSIM_SSP_CACHE", str(tmp_path / "cache"))
    text = PAPER.replace(THETA_LINK, "").replace("connections = [", 'unconnected = ["controller.theta"]\nconnections = [')
    text += '\n[limits]\n"plant.theta" = 50.0\ndefault = inf\n'
    out = cosim.export_ssp(tmp_path / "s.ssp", str(write(tmp_path, text)), fmu_dir=fmu_dir)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CosimWarning)
        system = import_ssp(out)
    assert system.unconnected == ["controller.theta"]
    assert system.limits == {"plant.theta": 50.0, "default": float("inf")}


@pytest.mark.parametrize("kind,words", [("fifo", "is a named pipe (FIFO)"), ("dir", "is a folder"),
                                        ("dev", "/dev/zero is a device")])
def test_an_fmu_that_is_no_regular_file_is_named_never_opened(tmp_path, kind, words):
    if kind == "fifo":
        target = tmp_path / "c.fmu"
        os.mkfifo(target)            # zipfile would block on it forever
    elif kind == "dir":
        target = tmp_path / "c.fmu"
        target.mkdir()
    else:
        target = Path("/dev/zero")
    for keyword in ("controller", "plant") if kind != "dev" else ("plant",):   # a controller ends in .fmu
        with pytest.raises(ConfigError) as e:
            cosim.run(**{keyword: str(target)}, stop_time=0.01, figures=False)
        assert words in str(e.value) and str(e.value).startswith(f"{keyword}=")
    path = write(tmp_path, PAPER.replace('fmu = "AFSMC"', f'fmu = "{target}"'))
    with pytest.raises(ConfigError) as e:
        cosim.run(str(path), stop_time=0.01, figures=False)
    assert str(e.value).startswith("instance 'controller': FMU file ") and words in str(e.value)


# ------------------------------------------------------------------ found by the fuzz suite
@pytest.mark.parametrize("old,new,words", [
    ("stop_time = 10.0", "stop_time = " + "9" * 400, "stop_time = 999999999999... (400 digits): a number too large"),
    ("fmu = \"DCMotor\"", "fmu = \"DCMotor\"\nparameters = { R = -" + "1" * 500 + " }",
     "instances.plant.parameters.R = -11111111111... (501 digits)"),
    ('kind = "sine"', 'kind = ["sine"]', "unknown source kind ['sine']"),
])
def test_damage_the_fuzzer_found_is_one_line(tmp_path, old, new, words):
    assert words in refused(write(tmp_path, PAPER.replace(old, new, 1)))


def test_a_scenario_base_of_200000_characters_is_one_short_line(tmp_path):
    path = write(tmp_path, f'[scenario]\nbase = "{"é" * 200_000}"\n')
    msg = refused(path)
    assert "unknown base system" in msg and len(msg) < 600


@pytest.mark.parametrize("name", ["sys.toml", "scenario.toml"])
def test_a_toml_line_beyond_the_limit_is_refused_before_parsing_naming_the_limit(tmp_path, name):
    """A line of 10^7 characters (a string TOML's parser reads in about a second) is refused at
    once, in one line naming the line and the limit; a line at the limit is parsed. JSON, read
    by a fast parser (and often written on one line), has no line limit."""
    import time
    from cosim.system_files import MAX_TOML_LINE
    head = "[scenario]\n" if name.startswith("scenario") else ""
    path = write(tmp_path, f'{head}name = "x"\nbase = "{"x" * 10**7}"\n', name)
    start = time.process_time()
    msg = refused(path)
    assert time.process_time() - start < 0.5
    assert msg == (f"{path}:{2 + bool(head)}: a line of {10**7 + 9} characters, more than the limit of {MAX_TOML_LINE} "
                   f"characters of a TOML line (an array may span several lines; a long table belongs in a CSV file)")
    assert cosim_prepare_refusal(path) == msg
    at_limit = 'base = "' + "é" * (MAX_TOML_LINE - 9) + '"'
    assert len(at_limit) == MAX_TOML_LINE
    assert "unknown base system" in refused(write(tmp_path, f"[scenario]\n{at_limit}\n", name))
    assert "base" in refused(write(tmp_path, json.dumps({"scenario": {"base": "é" * 10**6}}), "sys.json"))


def cosim_prepare_refusal(path) -> str:
    """The refusal of ``cosim.prepare(system=path)`` (the command's way in)."""
    with pytest.raises(ConfigError) as e:
        cosim.prepare(system=str(path))
    return str(e.value)


def test_a_line_break_quoted_from_an_input_stays_on_one_line(tmp_path):
    import json as _json
    data = _json.loads(_json.dumps(load_system(ROOT / "cosim" / "systems" / "paper.toml").to_dict()))
    data["metrics"]["tracking"]["actual"] = "ff\x0cname.theta\u2028"
    msg = refused(write(tmp_path, _json.dumps(data), "s.json"))
    assert len(msg.splitlines()) == 1 and "ff\\x0cname" in msg


def test_load_of_a_damaged_folder_is_a_config_error(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "results.csv").write_text("time,a,b\n0,1,2\n0.1,1\n")
    (run / "metrics.json").write_text('{"status": "ok"}')
    (run / "system.json").write_text(load_system(ROOT / "cosim" / "systems" / "paper.toml").to_json())
    with pytest.raises(ConfigError) as e:
        cosim.load(run)
    assert "\n" not in str(e.value) and "results.csv" in str(e.value)
    with pytest.raises(ConfigError, match="a path of at most 4096 characters"):
        cosim.load("x" * 100_000)


def test_export_ssp_warns_about_an_unfed_input_as_run_does(tmp_path, fmu_path, monkeypatch):
    fmu_dir = copy_fmus(tmp_path / "fmus", fmu_path, ("DCMotor", "AFSMC", "SineSignal"))
    path = write(tmp_path, PAPER.replace(THETA_LINK, ""))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cosim.export_ssp(tmp_path / "s.ssp", str(path), fmu_dir=fmu_dir)
    assert any("fed by no connection or source: controller.theta" in str(w.message) for w in caught)


def test_a_hostile_key_of_200000_characters_is_a_short_line_quickly(tmp_path):
    """(A longer line is refused before parsing: test_a_toml_line_beyond_the_limit_...)"""
    msg = refused(write(tmp_path, '"' + "a\u2028" * 100_000 + '" = 1\n' + PAPER))
    assert len(msg) < 2000 and "unknown key" in msg and len(msg.splitlines()) == 1


def test_a_refused_command_prints_its_one_line_and_no_warning_of_the_run_it_never_ran(tmp_path, fmu_path,
                                                                                       small_controllers):
    """The swapped-in controller's skipped links are warned about while the run is set up; the
    direct backend then refuses the FMU: one line, the refusal. Run with the FMI backend, the
    same warning comes first, before the run's output."""
    fmu_dir = copy_fmus(tmp_path / "fmus", fmu_path, ("DCMotor", "AFSMC", "SineSignal"))
    ctrl = str(small_controllers["ThetaOnly"])
    p = run_cli("run", "--controller", ctrl, "--backend", "direct", "--stop-time", "0.01", "--no-figures",
                cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and p.stderr.startswith("cosim: error: "), p.stderr
    p = run_cli("run", "--controller", ctrl, "--stop-time", "0.01", "--no-figures", "--out", str(tmp_path / "r"),
                cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0 and p.stderr.startswith("cosim: warning: links skipped"), p.stderr


def test_a_skipped_links_hint_never_names_an_input_that_is_fed_already(small_controllers):
    """ThetaOnly has theta_ref (fed by the reference): 'did you mean theta_ref?' for the
    skipped omega_ref and alpha_ref links was a wrong hint."""
    _, caught = _run_warnings(None, controller=str(small_controllers["ThetaOnly"]))
    notes = " ".join(caught)
    assert "source #1 -> controller.omega_ref" in notes and "did you mean 'theta_ref'" not in notes


def test_a_warning_is_reported_at_the_users_line_and_once_per_call_site_by_pythons_rules(tmp_path):
    """The warning points at the line that called the API (not at a line inside cosim), so
    Python's default filter shows it once per call site: two calls on two lines warn twice,
    the same line in a loop once."""
    path = str(write(tmp_path, PAPER.replace(THETA_LINK, "")))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        for _ in range(2):
            cosim.run(path, stop_time=0.01, figures=False)          # one call site, twice
        cosim.run(path, stop_time=0.01, figures=False)              # another call site
    ours = [w for w in caught if issubclass(w.category, CosimWarning)]
    assert {w.filename for w in ours} == {__file__}, [(w.filename, w.lineno) for w in ours]
    assert len(ours) == 2 and ours[0].lineno != ours[1].lineno
