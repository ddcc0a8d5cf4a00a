"""results.npz (``cosim run --results npz``, cosim/results_npz.py): the values of results.csv
to the last bit, numpy.load and cosim.load read it, the measures and figures drawn from it
are those drawn from results.csv, a failed run keeps its rows, and a damaged or hostile file
is one ConfigError line."""
from __future__ import annotations

import io
import json
import math
import os
import random
import zipfile
from pathlib import Path

import numpy as np
import pytest

import cosim
from cli_helpers import copy_fmus, run_cli
from cosim.api import read_results
from cosim.errors import ConfigError, SimulationError
from cosim.recorder import CsvRecorder, iter_column_blocks, read_columns, results_file
from cosim.results_npz import NpzRecorder, _npy_header, read_all

FIGURES = ["fig2_friction.png", "fig3_load.png", "fig4_position.png", "fig5_tracking_error.png",
           "fig6_control.png"]


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint64)


def same_arrays(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and all(np.array_equal(bits(a[n]), bits(b[n])) for n in a.dtype.names)


def record(recorder, rows: list[list[float]], flush_at=()) -> None:
    for k, row in enumerate(rows):
        o = recorder.next_row()
        recorder.buf[o:o + len(row)] = row
        recorder.commit()
        if k in flush_at:
            recorder.flush()
    recorder.close()


SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, -1e-310, math.pi,
           0.1, 1 / 3, 1e16 + 1, -2.5e-7]


@pytest.mark.parametrize("block_rows", [1, 7, 500])
def test_npz_holds_the_values_of_results_csv_bit_for_bit(tmp_path, block_rows):
    """The same rows through both recorders (blocks of any size, flushes in between): the
    same array from either file, and the same blocks, laid out alike (the measures summed
    over them are then the same to the last bit)."""
    rnd = random.Random(block_rows)
    cols = ["time", "plant.theta", "controller.u"]
    rows = [[k * 1e-3, rnd.uniform(-1e3, 1e3), rnd.choice(SPECIAL) * rnd.choice([1, -1, 1e-300, 1e300])]
            for k in range(1234)] + [SPECIAL[i:i + 3] for i in range(0, 12, 3)]
    record(NpzRecorder(tmp_path / "results.npz", cols, block_rows), rows, flush_at=(3, 800))
    record(CsvRecorder(tmp_path / "results.csv", cols, block_rows), rows, flush_at=(3, 800))
    assert sorted(os.listdir(tmp_path)) == ["results.csv", "results.npz"]     # its temporary folder is gone
    npz, csv = read_all(tmp_path / "results.npz"), read_results(tmp_path / "results.csv")
    assert same_arrays(npz, csv) and len(npz) == len(rows)
    assert same_arrays(read_results(tmp_path / "results.npz"), csv)
    for a, b in zip(iter_column_blocks(tmp_path / "results.npz", ["time", "controller.u"], 300),
                    iter_column_blocks(tmp_path / "results.csv", ["time", "controller.u"], 300), strict=True):
        for n in a:
            assert np.array_equal(bits(a[n]), bits(b[n])) and a[n].strides == b[n].strides
    cols_npz = read_columns(tmp_path / "results.npz", ["controller.u"])
    assert np.array_equal(bits(cols_npz["controller.u"]), bits(csv["controller.u"]))
    with np.load(tmp_path / "results.npz") as z:                           # numpy's own reader
        assert z.files == cols and np.array_equal(bits(z["plant.theta"]), bits(csv["plant.theta"]))


def test_an_npz_of_no_rows(tmp_path):
    record(NpzRecorder(tmp_path / "results.npz", ["time", "a.x"]), [])
    assert read_all(tmp_path / "results.npz").shape == (0,)
    assert read_columns(tmp_path / "results.npz", ["a.x"])["a.x"].shape == (0,)


def test_a_killed_recorders_temporary_folder_is_cosims_own(tmp_path):
    """Its rows go to a hidden folder beside results.npz until the end; a process killed before
    leaves it under a name cosim.output removes (and never lists as a file of the run)."""
    from cosim.output import _STALE
    rec = NpzRecorder(tmp_path / "results.npz", ["time"])
    (parts,) = [p for p in tmp_path.iterdir()]
    assert parts.is_dir() and _STALE.match(parts.name) and not (tmp_path / "results.npz").exists()
    rec.close()
    assert [p.name for p in tmp_path.iterdir()] == ["results.npz"]


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("npz_fmus"), fmu_path, ("DCMotor", "AFSMC"))


@pytest.fixture(scope="module")
def runs(tmp_path_factory, fmu_dir):
    """The paper run (3 s, past the measure window's start) with each results format, by the
    Python API, and by the command with --results npz."""
    out = tmp_path_factory.mktemp("npz_runs")
    for fmt in ("csv", "npz"):
        cosim.run(stop_time=3.0, fmu_dir=fmu_dir, out=out / fmt, results=fmt)
    p = run_cli("run", "--stop-time", "3", "--results", "npz", "--out", str(out / "cli"), cwd=out, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    return out


def test_a_run_in_either_format_gives_the_same_values_measures_and_figures(runs):
    csv, npz, cli = (runs / "csv", runs / "npz", runs / "cli")
    assert (csv / "results.csv").is_file() and not (csv / "results.npz").exists()
    for d in (npz, cli):
        assert (d / "results.npz").is_file() and not (d / "results.csv").exists()
        assert results_file(d) == d / "results.npz"
    a, b, c = cosim.load(csv), cosim.load(npz), cosim.load(cli)
    assert a.columns == b.columns == c.columns and len(a.trajectories) == 3001
    assert same_arrays(a.trajectories, b.trajectories) and same_arrays(a.trajectories, c.trajectories)
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (csv, npz))
    ma.pop("wall_time_s"), mb.pop("wall_time_s")
    assert ma == mb                                          # the measures to the last bit
    from cosim.metrics import compute_metrics
    assert compute_metrics(a.system.metrics, npz / "results.npz") == compute_metrics(a.system.metrics,
                                                                                     csv / "results.csv")
    for name in FIGURES:
        ref = (csv / name).read_bytes()
        assert ref[:8] == b"\x89PNG\r\n\x1a\n"
        assert (npz / name).read_bytes() == ref and (cli / name).read_bytes() == ref, name


def test_figures_of_a_loaded_npz_run(runs, tmp_path):
    """RunResult.plot draws from the run folder's results.npz: the files of the csv run."""
    paths = cosim.load(runs / "npz").plot(tmp_path / "again")
    assert [p.name for p in paths] == FIGURES
    for p in paths:
        assert p.read_bytes() == (runs / "csv" / p.name).read_bytes(), p.name


def test_a_run_kept_in_memory(runs, fmu_dir):
    """Recorded as results.npz in its temporary folder (read back at a fraction of
    results.csv's cost): the values of the run folder's results.csv."""
    kept = cosim.run(stop_time=3.0, fmu_dir=fmu_dir)
    assert kept.folder is None and same_arrays(kept.trajectories, cosim.load(runs / "csv").trajectories)


def test_the_results_format_is_refused_in_its_own_words(runs, fmu_dir):
    with pytest.raises(ConfigError, match="results"):
        cosim.run(stop_time=0.1, fmu_dir=fmu_dir, results="parquet")
    p = run_cli("run", "--results", "parquet", cwd=runs, fmu_dir=fmu_dir)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "--results" in p.stderr


def test_a_failed_run_keeps_its_rows_in_results_npz(tmp_path):
    """As results.csv keeps them: every complete row before the failing step."""
    from fixtures.build_test_fmus import build_fmus
    from test_master_failure import faulty_system
    from cosim.master import run_system
    with pytest.raises(SimulationError):
        run_system(faulty_system(build_fmus(), 1, name="fltn"), tmp_path, results="npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "results.npz", "system.json"]
    data = read_all(tmp_path / "results.npz")
    assert np.array_equal(data["time"], np.arange(5) * 0.1)
    assert json.loads((tmp_path / "metrics.json").read_text())["steps_done"] == 5


# ---------------------------------------------------------------------- untrusted files
def npy(a) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=True)
    return buf.getvalue()


def archive(path: Path, members, compression=zipfile.ZIP_STORED) -> Path:
    with zipfile.ZipFile(path, "w", compression) as zf:
        for name, data in members:
            zf.writestr(name, data)
    return path


def lying_sizes(path: Path) -> Path:
    """A member whose zip headers declare the size its .npy header needs (2**24 rows, 128 MiB),
    of which the archive holds 8 bytes: read as declared, it would allocate what the file
    does not hold."""
    import struct
    archive(path, [("time.npy", _npy_header(2 ** 24) + b"\0" * 8)])
    data = bytearray(path.read_bytes())
    size = len(_npy_header(2 ** 24)) + 8 * 2 ** 24
    struct.pack_into("<II", data, 18, size, size)                     # the local header's sizes
    cd = data.index(b"PK\x01\x02")
    struct.pack_into("<II", data, cd + 20, size, size)                # the central directory's
    path.write_bytes(bytes(data))
    return path


def archive_twice(path: Path) -> Path:
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)           # zipfile's 'Duplicate name'
        return archive(path, [("time.npy", npy(np.zeros(1)))] * 2)


HOSTILE = {
    "not a zip": (lambda p: p.write_bytes(b"time,a\n1,2\n"), "not a zip archive"),
    "pickled objects": (lambda p: archive(p, [("time.npy", npy(np.array([{}], dtype=object)))]), "object"),
    "integers": (lambda p: archive(p, [("time.npy", npy(np.arange(3)))]), "int64"),
    "two dimensions": (lambda p: archive(p, [("time.npy", npy(np.zeros((2, 2))))]), "shape (2, 2)"),
    "a column twice": (lambda p: archive_twice(p), "appears twice"),
    "a comma in a name": (lambda p: archive(p, [("a,b.npy", npy(np.zeros(1)))]), "no comma"),
    "not .npy": (lambda p: archive(p, [("time.txt", b"1")]), "not <column>.npy"),
    "columns of two lengths": (lambda p: archive(p, [("time.npy", npy(np.zeros(1))), ("x.npy", npy(np.zeros(2)))]),
                               "has 2 rows"),
    "compressed": (lambda p: archive(p, [("time.npy", npy(np.zeros(9)))], zipfile.ZIP_DEFLATED), "compressed"),
    "data short of its header's rows": (lambda p: archive(p, [("time.npy", _npy_header(2 ** 40) + b"\0" * 8)]),
                                        "bytes of data for"),
    "a size the archive does not hold": (lambda p: lying_sizes(p), "more than the archive holds"),
    "no column": (lambda p: archive(p, []), "no column"),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_a_hostile_results_npz_is_one_line(tmp_path, case):
    make, words = HOSTILE[case]
    make(tmp_path / "results.npz")
    with pytest.raises(ConfigError) as e:
        read_all(tmp_path / "results.npz")
    assert "\n" not in str(e.value) and "results.npz: not a results.npz" in str(e.value) and words in str(e.value)


def test_a_damaged_run_folder_is_one_line(runs, tmp_path):
    """A results.npz cut short or with a value changed (the CRC-32 of its member, the time
    column, which every reader reads): cosim.load, the measures and the figures of the folder
    refuse it with one line."""
    import shutil
    from cosim.metrics import compute_metrics
    from cosim.plots import make_figures
    good = (runs / "npz" / "results.npz").read_bytes()
    system = cosim.load(runs / "npz").system
    for how in ("cut", "flipped"):
        d = tmp_path / how
        shutil.copytree(runs / "npz", d)
        data = bytearray(good)
        if how == "cut":
            data = data[: len(data) // 2]
        else:
            with zipfile.ZipFile(runs / "npz" / "results.npz") as zf:
                info = zf.getinfo("time.npy")
            at = info.header_offset + 30 + len("time.npy") + 128 + 8 * 1000   # local header, .npy header
            data[at] ^= 0x40                                # the time of row 1000
        (d / "results.npz").write_bytes(bytes(data))
        for read in (lambda: cosim.load(d), lambda: compute_metrics(system.metrics, d / "results.npz"),
                     lambda: make_figures(system.figures, d / "results.npz", tmp_path / f"{how}-figs")):
            with pytest.raises(ConfigError) as e:
                read()
            assert "\n" not in str(e.value) and "results.npz" in str(e.value), (how, str(e.value))


def test_random_damage_is_one_line_or_the_same_values(tmp_path):
    """Bytes changed, cut, inserted or removed anywhere: either the values read are the file's
    (a change the zip does not check, a date) or one ConfigError line; nothing else."""
    rows = [[k * 0.1, k * 1.5, -k] for k in range(120)]
    record(NpzRecorder(tmp_path / "good.npz", ["time", "a.x", "b.y"], 50), rows)
    good = (tmp_path / "good.npz").read_bytes()
    expected = read_all(tmp_path / "good.npz")
    rnd = random.Random(33)
    for _ in range(400):
        data = bytearray(good)
        kind = rnd.randrange(4)
        i = rnd.randrange(len(data))
        if kind == 0:
            data[i] ^= 1 << rnd.randrange(8)
        elif kind == 1:
            data = data[:i]
        elif kind == 2:
            data[i:i] = bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 16)))
        else:
            del data[i:i + rnd.randint(1, 32)]
        (tmp_path / "results.npz").write_bytes(bytes(data))
        try:
            got = read_all(tmp_path / "results.npz")
        except ConfigError as e:
            assert "\n" not in str(e)
        else:
            assert same_arrays(got, expected)


def test_a_sweeps_runs_in_either_format(tmp_path, fmu_dir):
    """Kept runs as results.csv or results.npz hold the same values; a run that is not kept is
    recorded as results.npz internally, and the measures of summary.csv are the same."""
    kw = dict(grid={"plant.R": [1.0, 2.0]}, stop_time=2.5, workers=1, fmu_dir=fmu_dir)
    kept = {fmt: cosim.parameter_sweep(**kw, out=tmp_path / fmt, keep_runs=True, results=fmt, figures=False)
            for fmt in ("csv", "npz")}
    unkept = cosim.parameter_sweep(**kw, out=tmp_path / "unkept", figures=False)
    measures = ["rms_tracking_error", "max_tracking_error", "control_tv_per_s", "friction_nrmse", "load_nrmse",
                "lumped_nrmse"]
    rows = {k: [{m: r[m] for m in measures + ["case_id"]} for r in v.rows] for k, v in {**kept, "unkept": unkept}.items()}
    assert rows["csv"] == rows["npz"] == rows["unkept"] and len(rows["csv"]) == 2
    assert not (tmp_path / "unkept" / "runs").exists()
    for case in (r["case_id"] for r in rows["csv"]):
        a, b = (tmp_path / "csv" / "runs" / case), (tmp_path / "npz" / "runs" / case)
        assert sorted(p.name for p in a.iterdir()) == ["metrics.json", "results.csv", "system.json"]
        assert sorted(p.name for p in b.iterdir()) == ["metrics.json", "results.npz", "system.json"]
        assert same_arrays(cosim.load(a).trajectories, cosim.load(b).trajectories)


def test_the_apis_formats_are_the_recorders():
    from cosim import api
    from cosim.recorder import RESULTS_FILES
    assert api.RESULTS_FORMATS == tuple(RESULTS_FILES)
