"""Results show themselves in a Jupyter notebook (``_repr_html_``, cosim/notebook.py).

The HTML is parsed (html.parser), never matched as text: the tables hold the values of
``measures`` / ``table`` / ``summary`` / ``scorecard`` (the full value in ``data-value``, the
shown one to 4 significant digits), the key figure is an ``<img>`` holding a real PNG, every
text from a file or a caller is escaped, a failed run shows its message, a damaged result
gives a note instead of raising, and nothing is written anywhere.
"""
from __future__ import annotations

import base64
import copy
import dataclasses
import math
import struct
import tempfile
import warnings
from html.parser import HTMLParser

import numpy as np
import pytest

import cosim
from cli_helpers import copy_fmus
from cosim import notebook
from cosim.api import SweepResult, records_array

STOP = 2.1          # just past the paper system's measure window start (2 s): measures defined


class Page(HTMLParser):
    """The parsed HTML: every element (tag, attrs), the tables as lists of rows of cells
    (text, attrs), the whole text."""

    def __init__(self, text: str):
        super().__init__()
        self.elements, self.tables, self.texts = [], [], []
        self._cell = None
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.elements.append((tag, attrs))
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = ["", attrs]

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append(tuple(self._cell))
            self._cell = None

    def handle_data(self, data):
        self.texts.append(data)
        if self._cell is not None:
            self._cell[0] += data

    @property
    def text(self) -> str:
        return "".join(self.texts)

    def tags(self, name: str) -> list[dict]:
        return [a for t, a in self.elements if t == name]

    def rows(self, table: int = 0) -> list[list[str]]:
        return [[c[0] for c in r] for r in self.tables[table]]


def png_size(img: dict) -> tuple[int, int]:
    """(width, height) of the PNG in an ``<img>``'s data URL (asserting it is one)."""
    head, data = img["src"].split(",", 1)
    assert head == "data:image/png;base64"
    raw = base64.b64decode(data, validate=True)
    assert raw[:8] == b"\x89PNG\r\n\x1a\n" and raw[12:16] == b"IHDR"
    return struct.unpack(">II", raw[16:24])


def assert_one_figure(page: Page, min_width: int = 300) -> None:
    [img] = page.tags("img")
    w, h = png_size(img)
    assert min_width <= w <= 3000 and 150 <= h <= 3000
    assert "figure not shown" not in page.text


def assert_values(cells, values) -> None:
    """Each cell (text, attrs) holds the value: None/NaN as undefined, a number in full in
    data-value and to 4 significant digits as its text."""
    for (text, attrs), v in zip(cells, values, strict=True):
        if v is None or (isinstance(v, float) and math.isnan(v)):
            assert text == "undefined"
        else:
            assert float(attrs["data-value"]) == v
            assert text == f"{v:.4g}" if isinstance(v, float) else text == str(v)


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("notebook_fmus"), fmu_path, ("DCMotor", "AFSMC", "PID"))


@pytest.fixture(scope="module")
def run(fmu_dir):
    return cosim.run(stop_time=STOP, fmu_dir=fmu_dir)


@pytest.fixture(scope="module")
def comparison(fmu_dir):
    return cosim.compare_controllers(["afsmc", "pid"], stop_time=STOP, fmu_dir=fmu_dir)


def test_a_run_shows_what_ran_its_measures_and_its_tracking_error(run):
    page = Page(run._repr_html_())
    assert "ok" in page.text and f"{run.steps} steps" in page.text
    assert run.system.name in page.text and "controller = AFSMC" in page.text
    rows = page.tables[0]
    assert [c[0] for c in rows[0]] == ["measure", "value", "unit"]
    assert [r[0][0] for r in rows[1:]] == list(run.measures)
    assert_values([r[1] for r in rows[1:]], list(run.measures.values()))
    units = {r[0][0]: r[2][0] for r in rows[1:]}
    assert units["rms_tracking_error"] == "rad" and units["control_tv_per_s"] == "V/s"
    assert units["lumped_nrmse"] == "-"
    assert notebook.key_figure(run.system).file == "fig5_tracking_error.png"
    assert_one_figure(page)


def test_undefined_measures_are_shown_as_such_with_the_reason(fmu_dir):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = cosim.run(stop_time=0.5, fmu_dir=fmu_dir)
    assert set(res.measures.values()) == {None}
    page = Page(res._repr_html_())
    assert [r[1][0] for r in page.tables[0][1:]] == ["undefined"] * len(res.measures)
    assert res.metrics["measures_note"] in page.text


def test_a_failed_run_shows_its_status_and_message(fmu_dir):
    with pytest.raises(cosim.SimulationError) as info:
        cosim.run(stop_time=0.5, params={"plant.J": 1e-4}, fmu_dir=fmu_dir)
    res = info.value.result
    assert res.status == "failed" and "SubstepLimitError" in res.message
    page = Page(res._repr_html_())
    assert f"failed, after {res.steps} steps of a run to t = 0.5 s" in page.text and res.message in page.text


def test_a_system_without_figures_shows_no_image_and_no_error(run):
    bare = copy.copy(run)
    bare.system = dataclasses.replace(run.system, figures=[])
    page = Page(bare._repr_html_())
    assert page.tags("img") == [] and "figure not shown" not in page.text
    assert len(page.tables[0]) == 1 + len(run.measures)


def test_a_figure_that_cannot_be_drawn_gives_a_note_and_the_table(run):
    damaged = copy.copy(run)
    damaged.trajectories = run.trajectories[["time", "plant.u"]]      # the tracked columns are gone
    page = Page(damaged._repr_html_())
    assert page.tags("img") == []
    assert "figure not shown: ValueError: the results hold no column of fig5_tracking_error.png" in page.text
    assert_values([r[1] for r in page.tables[0][1:]], list(run.measures.values()))


def test_a_result_that_cannot_be_shown_gives_its_repr_and_why(run):
    broken = copy.copy(run)
    broken.metrics = None
    page = Page(broken._repr_html_())           # never raises in a notebook
    assert "cannot show this result as HTML: TypeError" in page.text
    assert page.tags("pre")


def test_texts_from_files_are_escaped(run, comparison):
    evil = "<script>alert(1)</script>"
    res = copy.copy(run)
    res.system = dataclasses.replace(run.system, name=evil)
    res.metrics = {**run.metrics, "status": "failed", "message": "<img src=x onerror=alert(1)>",
                   "measures_note": "<iframe src=x>"}
    page = Page(res._repr_html_())
    assert evil in page.text and "<img src=x onerror=alert(1)>" in page.text and "<iframe src=x>" in page.text
    assert not page.tags("iframe")
    assert not page.tags("script") and all("onerror" not in a for a in page.tags("img"))
    cmp = copy.copy(comparison)
    cmp.results = {evil: comparison.results["afsmc"], '"><b>x': comparison.results["pid"]}
    page = Page(cmp._repr_html_())
    assert [r[0] for r in page.rows()[1:]] == [evil, '"><b>x']
    assert not page.tags("script") and not page.tags("b")[1:]     # our one <b> heading only
    sweep = SweepResult(records_array(["case_id", "<i>p</i>", "status", "message"],
                                      [["c1", "1.5", "failed", "<svg onload=alert(1)>"]]), {"study": evil})
    page = Page(sweep._repr_html_())
    assert page.rows()[0][1] == "<i>p</i>" and page.rows()[1][3] == "<svg onload=alert(1)>"
    assert evil in page.text and not page.tags("i") and not page.tags("svg") and not page.tags("script")


def test_a_comparison_shows_a_row_per_controller_and_the_overlay(comparison):
    page = Page(comparison._repr_html_())
    rows = page.tables[0]
    header = [c[0] for c in rows[0]]
    assert header[:3] == ["controller", "status", "steps"] and header[3] == "rms_tracking_error [rad]"
    measures = [h.split(" [")[0] for h in header[3:]]
    assert [r[0][0] for r in rows[1:]] == list(comparison.results)
    for r, (label, result) in zip(rows[1:], comparison.results.items()):
        assert r[1][0] == "ok"
        assert_values(r[3:], [result.metrics[m] for m in measures])
        assert_values(r[3:], [comparison.table[comparison.table["controller"] == label][m][0] for m in measures])
    assert_one_figure(page)
    # the plain-text form Jupyter stores beside the HTML: one short line, not the dataclass's dump
    assert repr(comparison) == (f"Comparison(controllers={{'afsmc': 'ok', 'pid': 'ok'}}, "
                                f"system={comparison.system.name!r})")


def test_a_sweep_shows_its_summary_failed_count_and_figure(fmu_dir, tmp_path):
    sweep = cosim.parameter_sweep({"plant.J": [0.9, 1.1]}, stop_time=STOP, workers=1, fmu_dir=fmu_dir,
                                  out=tmp_path / "sweep")
    page = Page(sweep._repr_html_())
    assert "2 cases, 0 failed" in page.text and "plant.J" in page.text
    header = page.rows()[0]
    assert "wall_time_s" not in header and "message" not in header
    for r, row in zip(page.tables[0][1:], sweep.rows, strict=True):
        assert_values([c for c, h in zip(r, header) if h not in ("case_id", "status")],
                      [row[h] for h in header if h not in ("case_id", "status")])
    assert_one_figure(page)
    assert repr(sweep) == f"SweepResult(cases=2, failed=0, figures={len(sweep.figures)}, folder={str(sweep.folder)!r})"
    in_memory = dataclasses.replace(sweep, folder=None, figures=[])
    page = Page(in_memory._repr_html_())
    assert page.tags("img") == [] and "figures: none in memory" in page.text


def test_a_long_table_shows_its_first_rows_and_how_many_more():
    n = notebook.MAX_ROWS + 7
    rows = [[f"c{i}", str(i), "ok" if i % 3 else "failed", "" if i % 3 else "diverged"] for i in range(n)]
    sweep = SweepResult(records_array(["case_id", "plant.R", "status", "message"], rows), {})
    page = Page(sweep._repr_html_())
    assert len(page.tables[0]) == 1 + notebook.MAX_ROWS
    assert f"7 more rows ({n} in all)" in page.text
    assert f"{n} cases, {sweep.failed} failed" in page.text and sweep.failed == 9


def test_a_benchmark_shows_its_medians_scorecard_and_figure(fmu_dir, tmp_path):
    bench = cosim.benchmark(["pid"], suite="tiny", stop_time=2.5, baselines=(), workers=1, fmu_dir=fmu_dir,
                            out=tmp_path / "bench")
    page = Page(bench._repr_html_())
    header, *rows = page.tables[0]
    header = [c[0] for c in header]
    assert header[:3] == ["controller", "runs", "failed"]
    [row] = rows
    assert [c[0] for c in row[:3]] == ["pid", str(len(bench.scorecard)), "0"]
    for (text, attrs), h in zip(row[3:], header[3:], strict=True):
        column = h.removesuffix(" (median)")
        assert float(attrs["data-value"]) == float(np.median(bench.scorecard[column]))
    scorecard = page.rows(1)
    assert scorecard[0] == list(bench.scorecard.dtype.names) and len(scorecard) == 1 + len(bench.scorecard)
    assert_one_figure(page)
    assert repr(bench) == (f"BenchResult(controllers=['pid'], scorecard_rows={len(bench.scorecard)}, "
                           f"runs={len(bench.runs)}, figures={len(bench.figures)}, folder={str(bench.folder)!r})")


def test_showing_results_writes_nothing_and_keeps_the_backend(run, comparison, tmp_path, monkeypatch):
    import matplotlib
    backend = matplotlib.rcParams._get("backend")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.chdir(tmp_path)
    for result in (run, comparison):
        assert "<img" in result._repr_html_()
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["tmp"]
    assert matplotlib.rcParams._get("backend") == backend
