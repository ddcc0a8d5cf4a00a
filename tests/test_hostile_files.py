"""Hostile or broken input files are refused with one line (exit 2) before anything runs,
and nothing is written outside the run folder (which is not even created).

FMU and SSP archives: entries escaping the extraction folder ('../', absolute paths,
symlinks), too many entries, too much uncompressed data, not a zip, a missing or
malformed modelDescription.xml, no binary for this platform. System files: an input fed
twice, a connection between variables of different types. Table CSV files: huge,
truncated, binary.
"""
import glob
import os
import stat
import tempfile
import uuid
import zipfile
from pathlib import Path

import pytest

from cosim import fmu_loader
from cosim.errors import ConfigError
from cosim.fmu_loader import ModelInfo, safe_extract
from cli_helpers import copy_fmus, run_cli
from fixtures.build_test_fmus import build_fmus

PAPER = Path(__file__).parents[1] / "cosim" / "systems" / "paper.toml"


def cosim(*args, cwd, fmu_dir, extra_env=None):
    """Run the CLI with a private TMPDIR (cwd/tmp), so that leftovers can be checked."""
    return run_cli(*args, cwd=cwd, fmu_dir=fmu_dir, private_tmp=True, timeout=300,
                   COSIM_SSP_CACHE=Path(cwd) / "ssp_cache", **(extra_env or {}))


@pytest.fixture(scope="module")
def fmus():
    return build_fmus()


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("hostile_fmus"), fmu_path, ("DCMotor",))


def rewrite(src, dest, *, drop=(), rename=None, add=(), md=None):
    """Copy the zip ``src`` to ``dest``: drop names, rename (old -> new), add (ZipInfo|name, data),
    replace modelDescription.xml by ``md``."""
    rename = rename or {}
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            if item.filename in drop:
                continue
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml" and md is not None:
                data = md
            name = item.filename
            for old, new in rename.items():
                if name.startswith(old):
                    name = new + name[len(old):]
            item.filename = name
            zout.writestr(item, data)
        for info, data in add:
            zout.writestr(info, data)
    return dest


def link_entry(name, target):
    info = zipfile.ZipInfo(name)
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    return info, target


def cosim_dirs(root=None):
    return set(glob.glob(os.path.join(root or tempfile.gettempdir(), "cosim_*")))


ESCAPE = f"cosim_escape_{uuid.uuid4().hex}.txt"


def hostile_fmus(base: Path, tmp: Path) -> dict:
    """name -> (path, expected text in the one-line message)."""
    md = zipfile.ZipFile(base).read("modelDescription.xml")
    ident = zipfile.ZipFile(base).namelist()
    cases = {
        "parent": (rewrite(base, tmp / "parent.fmu", add=[(f"../../{ESCAPE}", b"x")]), "'..'"),
        "absolute": (rewrite(base, tmp / "absolute.fmu", add=[(f"/tmp/{ESCAPE}", b"x")]), "absolute path"),
        "symlink": (rewrite(base, tmp / "symlink.fmu", add=[link_entry("resources/evil", "/etc/passwd")]), "link"),
        "backslash": (rewrite(base, tmp / "backslash.fmu", add=[(f"..\\{ESCAPE}", b"x")]), "'..' or"),
        "not_zip": (tmp / "not_zip.fmu", "not a zip archive"),
        "no_md": (rewrite(base, tmp / "no_md.fmu", drop=("modelDescription.xml",)), "no modelDescription.xml"),
        "bad_md": (rewrite(base, tmp / "bad_md.fmu", md=md[: len(md) // 2]), "cannot read modelDescription"),
        "platform": (rewrite(base, tmp / "platform.fmu", rename={"binaries/linux64/": "binaries/win64/"}),
                     "no binary for this platform"),
        "many": (rewrite(base, tmp / "many.fmu", add=[(f"resources/f{i}", b"") for i in range(10_001)]),
                 "exceed the limit of 10000"),
    }
    (tmp / "not_zip.fmu").write_bytes(b"PK\x03\x04 this is not really a zip archive")
    assert any(n.startswith("binaries/linux64/") for n in ident)
    return cases


CASES = ["parent", "absolute", "symlink", "backslash", "not_zip", "no_md", "bad_md", "platform", "many"]


@pytest.fixture(scope="module")
def hostile(fmus, tmp_path_factory):
    return hostile_fmus(fmus["fakeplant"], tmp_path_factory.mktemp("hostile"))


@pytest.mark.parametrize("case", CASES)
def test_hostile_fmu_is_refused_in_process(hostile, case, tmp_path):
    path, expected = hostile[case]
    with pytest.raises(ConfigError) as ei:
        ModelInfo.read(path)
    assert expected in str(ei.value) and "\n" not in str(ei.value)
    if case not in ("not_zip", "no_md", "bad_md", "platform"):
        with pytest.raises(ConfigError):
            safe_extract(path, tmp_path)          # extraction checks every member again
    assert not (Path(tempfile.gettempdir()) / ESCAPE).exists()
    assert not (tmp_path.parent / ESCAPE).exists() and not (tmp_path.parent.parent / ESCAPE).exists()


@pytest.mark.parametrize("case", ["parent", "symlink", "not_zip", "bad_md", "platform"])
def test_hostile_fmu_through_the_cli(hostile, fmus, fmu_dir, tmp_path, case):
    path, expected = hostile[case]
    p = cosim("run", "--plant", str(path), "--controller", str(fmus["fakectrl"]), "--out", str(tmp_path / "run"),
              cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert p.stderr.count("\n") == 1 and expected in p.stderr and p.stderr.startswith("cosim: error:")
    assert not (tmp_path / "run").exists()
    assert not (Path(tempfile.gettempdir()) / ESCAPE).exists()
    assert list((tmp_path / "tmp").iterdir()) == []     # no extraction folder left behind


def test_size_cap_counts_real_bytes(fmus, tmp_path, monkeypatch):
    """The cap holds against a zip directory that lies about sizes: extraction counts bytes."""
    big = rewrite(fmus["fakeplant"], tmp_path / "big.fmu", add=[("resources/zeros", b"\0" * 300_000)])
    monkeypatch.setattr(fmu_loader, "MAX_UNCOMPRESSED_BYTES", 200_000)
    with pytest.raises(ConfigError, match="exceed the limit"):
        ModelInfo.read(big)
    lying = tmp_path / "lying.fmu"
    data = bytearray(big.read_bytes())
    with zipfile.ZipFile(big) as zf:
        info = zf.getinfo("resources/zeros")
    # patch the declared uncompressed size of the entry in the central directory to 1 byte
    idx = data.find(b"resources/zeros", data.find(b"PK\x01\x02"))
    hdr = data.rfind(b"PK\x01\x02", 0, idx)
    data[hdr + 24:hdr + 28] = (1).to_bytes(4, "little")
    lying.write_bytes(bytes(data))
    out = tmp_path / "x"
    out.mkdir()
    with pytest.raises(ConfigError):
        safe_extract(lying, out)
    assert info.file_size == 300_000


def test_temp_folder_removed_after_a_run(fmus, tmp_path, monkeypatch):
    from cosim.master import run_system
    from cosim.system import system_from_dict
    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))
    run_system(system_from_dict({"stop_time": 0.2, "step": 0.1,
                                 "instances": {"g": {"fmu": str(fmus["gain"])}}, "unconnected": ["g.u"]}),
               tmp_path / "r", figures=False)
    assert list(private.iterdir()) == []


def _ssp(path, entries):
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("SystemStructure.ssd", "<x/>")
        for info, data in entries:
            zf.writestr(info, data)
    return path


@pytest.mark.parametrize("case,expected", [("parent", "'..'"), ("absolute", "absolute path"),
                                           ("symlink", "link"), ("not_zip", "not an SSP archive")])
def test_hostile_ssp_through_the_cli(fmu_dir, tmp_path, case, expected):
    path = tmp_path / f"{case}.ssp"
    if case == "not_zip":
        path.write_bytes(b"not a zip")
    else:
        entry = {"parent": (f"resources/../../{ESCAPE}", b"x"), "absolute": (f"/tmp/{ESCAPE}", b"x"),
                 "symlink": link_entry("resources/x.fmu", "/etc/passwd")}[case]
        _ssp(path, [entry])
    p = cosim("run", "--system", str(path), "--out", str(tmp_path / "run"), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and expected in p.stderr, p.stderr
    assert not (tmp_path / "run").exists() and not (Path(tempfile.gettempdir()) / ESCAPE).exists()
    assert not any((tmp_path / "ssp_cache").glob("*/SystemStructure.ssd"))


def _system_file(tmp_path, fmus, extra_instances="", connections=None, sources=""):
    conns = connections or '[["src.y", "g.u"]]'
    text = f"""stop_time = 0.5
step = 0.1
connections = {conns}
[instances.src]
fmu = "{fmus['faulty']}"
[instances.g]
fmu = "{fmus['gain']}"
{extra_instances}
[[sources]]
kind = "ramp"
slope = 1.0
targets = {{ "src.u" = 0 }}
{sources}
"""
    path = tmp_path / "system.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("what,connections,sources,expected", [
    ("input fed twice by two connections", '[["src.y", "g.u"], ["g.y", "g.u"]]', "", "g.u is fed twice"),
    ("input fed by a connection and a source", None, '[[sources]]\nkind = "constant"\nvalue = 1.0\ntargets = { "g.u" = 0 }',
     "g.u is fed twice"),
    ("Integer output into a Real input", '[["src.count", "g.u"]]', "", "has type Integer"),
])
def test_broken_system_file_through_the_cli(fmus, fmu_dir, tmp_path, what, connections, sources, expected):
    path = _system_file(tmp_path, fmus, connections=connections, sources=sources)
    p = cosim("run", "--system", str(path), "--out", str(tmp_path / "run"), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and expected in p.stderr, (what, p.stderr)
    assert not (tmp_path / "run").exists()


def _table_system(tmp_path, table: Path):
    text = PAPER.read_text()
    text = text.replace('''[[sources]]
kind = "sine"
amplitude = 10.0          # [N.m]
frequency = 1.0           # [Hz]
targets = { "plant.T_load" = 0 }''', f'''[[sources]]
kind = "table"
file = "{table.name}"
interpolation = "linear"
targets = {{ "plant.T_load" = 0 }}''')
    assert 'kind = "table"' in text
    path = tmp_path / "table_system.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("case,expected", [
    ("huge", "exceed the limit"), ("truncated", "expected 2 columns"), ("truncated_cell", "malformed row"),
    ("binary", "binary data"), ("latin1", "not UTF-8"), ("nan", "non-finite"), ("empty", "no data rows"),
])
def test_broken_table_through_the_cli(fmus, fmu_dir, tmp_path, case, expected):
    table = tmp_path / "load.csv"
    if case == "huge":
        with open(table, "wb") as f:          # sparse: 100 MiB without writing them
            f.write(b"time,value\n0,0\n")
            f.truncate(100 * 1024 * 1024)
    else:
        table.write_bytes({"truncated": b"time,value\n0,0\n0.5,1\n1.0",
                           "truncated_cell": b"time,value\n0,0\n0.5,1\n1.0,",
                           "binary": b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR",
                           "latin1": b"time,value\n0,0\n0.5,1 \xe9\n",
                           "nan": b"0,0\n1,nan\n", "empty": b"# nothing\n"}[case])
    path = _table_system(tmp_path, table)
    p = cosim("run", "--system", str(path), "--controller", str(fmus["fakectrl"]), "--out", str(tmp_path / "run"),
              cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and expected in p.stderr, p.stderr
    assert "load.csv" in p.stderr and not (tmp_path / "run").exists()
