"""The measures of a run accumulated as its rows are written (cosim.metrics.RecordedMeasures,
the recorder's tap) equal, to the last bit, those read back from results.csv
(compute_metrics): over random rows, block sizes and windows, and on the paper run."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.master import run_system
from cosim.metrics import RecordedMeasures, compute_metrics
from cosim.recorder import READ_BLOCK_ROWS, CsvRecorder
from cosim.system import EstimateSpec, MetricsSpec
from cosim.system_files import load_builtin_system

COLUMNS = ["time", "p.theta", "c.ref", "c.u", "c.f_hat", "p.f", "c.l_hat", "p.l"]
SPEC = MetricsSpec(window_start=0.3, tracking=("p.theta", "c.ref"), control="c.u",
                   estimates={"friction": EstimateSpec("c.f_hat", "p.f"), "load": EstimateSpec("c.l_hat", "p.l")})


def same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in
                                        ((a[k], b[k]) for k in a))


@settings(max_examples=25, deadline=None)
@given(rows=st.integers(0, 2 * READ_BLOCK_ROWS + 3), block=st.integers(1, 700), seed=st.integers(0, 2**31),
       start=st.sampled_from([0.0, 0.3, 5.0]))
def test_tap_equals_the_file(tmp_path_factory, rows, block, seed, start):
    rng = np.random.default_rng(seed)
    data = rng.standard_normal((rows, len(COLUMNS))) * 10.0 ** rng.integers(-9, 4, len(COLUMNS))
    data[:, 0] = np.arange(rows) * 1e-3
    spec = MetricsSpec(**{**SPEC.__dict__, "window_start": start})
    path = tmp_path_factory.mktemp("tap") / "results.csv"
    tap = RecordedMeasures(spec, COLUMNS)
    with CsvRecorder(path, COLUMNS, block) as rec:
        rec.tap = tap
        for r in data:
            at = rec.next_row()
            rec.buf[at:at + len(COLUMNS)] = r.tolist()
            rec.commit()
    assert same(tap.result(), compute_metrics(spec, path))


def test_a_missing_column_is_refused():
    with pytest.raises(KeyError):
        RecordedMeasures(SPEC, COLUMNS[:-1])


def test_paper_run_measures_as_read_back(tmp_path, fmu_path):
    s = load_builtin_system("paper")
    s.instances["plant"].fmu = str(fmu_path("DCMotor"))
    s.instances["controller"].fmu = str(fmu_path("AFSMC"))
    s.stop_time = 12.0                   # 12001 rows: a full block of READ_BLOCK_ROWS and a part
    run_system(s, tmp_path, figures=False)
    written = json.loads((tmp_path / "metrics.json").read_text())
    again = compute_metrics(s.metrics, tmp_path / "results.csv")
    assert {k: written[k] for k in again} == again and len(again) == 6
