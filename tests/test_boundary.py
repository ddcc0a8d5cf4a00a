"""cosim.boundary: the one name rule, the bounded reader of regular files, writing inside a folder."""
import os
from pathlib import Path

import pytest

from cosim import boundary
from cosim.errors import ConfigError


@pytest.mark.parametrize("name", ["plant", "controller", "motor 1", "afsmc-2", "x", "A_b-9", "a" * 64])
def test_names_that_follow_the_rule(name):
    assert boundary.check_name(name, "instance") == name


@pytest.mark.parametrize("name", ["", "..", ".", "../X", "x/../../tmp/NAME", "a/b", "a\\b", "C:x", "a.b", "1st",
                                  "_x", "-x", "x ", " x", "a\0b", "a\nb", "é", "a" * 65, None, 5, ["x"]])
def test_names_refused_in_one_line_naming_the_rule(name):
    with pytest.raises(ConfigError) as e:
        boundary.check_name(name, "instance")
    text = str(e.value)
    assert "\n" not in text and text.startswith("instance ") and "an ASCII letter first" in text


def test_a_long_name_is_quoted_short():
    with pytest.raises(ConfigError) as e:
        boundary.check_name("x/" * 10**6, "component")
    assert len(str(e.value)) < 400 and "2000000 characters" in str(e.value)


def test_child_stays_inside_its_folder(tmp_path):
    assert boundary.child(tmp_path, "plant", "run", ".csv") == tmp_path / "plant.csv"
    for bad in ("../x", "/etc/passwd", "a/b"):
        with pytest.raises(ConfigError):
            boundary.child(tmp_path, bad, "run")
    with pytest.raises(ConfigError, match="extension"):
        boundary.child(tmp_path, "plant", "run", ".sh")
    (tmp_path / "out").symlink_to("/")
    with pytest.raises(ConfigError, match="outside its folder"):
        boundary.child(tmp_path, "out", "run")


def test_file_name_with_extension():
    assert boundary.check_name_with_ext("fig2.png", "figure file", (".png",)) == ("fig2", ".png")
    for bad in ("../fig.png", "fig.svg", "fig", ".png", "a/b.png", 3):
        with pytest.raises(ConfigError, match="figure file"):
            boundary.check_name_with_ext(bad, "figure file", (".png",))


def test_non_regular_files_are_refused_before_they_are_read(tmp_path):
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)        # a read of it would block forever
    for path, kind in ((fifo, "named pipe"), (Path("/dev/zero"), "device"), (tmp_path, "folder")):
        with pytest.raises(ConfigError, match=kind):
            boundary.read_bytes(path, "system file", 1000)
        with pytest.raises(ConfigError, match=kind):
            boundary.check_regular_file(path, "system file")
    with pytest.raises(ConfigError, match="No such file"):
        boundary.read_bytes(tmp_path / "missing.toml", "system file", 1000)


def test_size_bound(tmp_path):
    f = tmp_path / "big.toml"
    f.write_bytes(b"#" * 101)
    with pytest.raises(ConfigError, match="101 bytes exceed the limit of 100 bytes"):
        boundary.read_bytes(f, "system file", 100)
    assert boundary.read_bytes(f, "system file", 101) == b"#" * 101


def test_text_is_utf8_with_or_without_a_bom_and_other_encodings_name_the_line(tmp_path):
    f = tmp_path / "s.toml"
    f.write_bytes(b"\xef\xbb\xbfa = 1\n")
    assert boundary.read_text(f, "system file", 100) == "a = 1\n"
    f.write_bytes("a = 1\nb = 'é'\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=r"s.toml:2: not UTF-8 text: byte 0xe9"):
        boundary.read_text(f, "system file", 100)
    f.write_bytes("a = 1\rb = 2\r\nc = 'é'\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=r"s.toml:3: not UTF-8 text"):
        boundary.read_text(f, "system file", 100)
    f.write_bytes("a = 1\n".encode("utf-16"))
    with pytest.raises(ConfigError, match=r":1: not UTF-8 text \(it looks like UTF-16\)"):
        boundary.read_text(f, "system file", 100)


@pytest.mark.parametrize("text,value", [("2", 2.0), (" -0.5 ", -0.5), ("1e-3", 1e-3), (".5", 0.5), ("+5.", 5.0)])
def test_decimal_reads_plain_numbers(text, value):
    assert boundary.decimal(text, "x") == value


@pytest.mark.parametrize("text,words", [("1_0", "is not a number"), ("\u0661", "is not a number"),
                                        ("\uff11", "is not a number"), ("0x10", "is not a number"),
                                        ("inf", "is not finite"), ("1e400", "is not finite"), ("", "is not a number")])
def test_decimal_refuses_what_float_would_misread(text, words):
    with pytest.raises(ConfigError, match=words):
        boundary.decimal(text, "x")


def test_a_set_value_and_a_grid_use_the_one_number_syntax():
    from cosim.system_files import load_builtin_system
    from cosim.system import override
    from cosim.sweep.design import parse_values
    system = load_builtin_system()
    assert override(system, ["plant.R=1.5"]).instances["plant"].parameters["R"] == 1.5
    with pytest.raises(ConfigError, match=r"--set 'plant.R=1_0': value: '1_0' is not a number"):
        override(system, ["plant.R=1_0"])
    with pytest.raises(ConfigError, match="is not a number"):
        parse_values("1_0,2", "--grid plant.R")


def test_child_file_keeps_the_extensions_case(tmp_path):
    assert boundary.child_file(tmp_path, "fig.PNG", "figure file", (".png",)) == tmp_path / "fig.PNG"
    with pytest.raises(ConfigError, match="figure file"):
        boundary.child_file(tmp_path, "../fig.png", "figure file", (".png",))
