"""Figures a reader can read: chattering drawn as band + detail window, titles that say what
ran, axes with units, log colour scales where values span decades (cosim.plots,
cosim.sweep.plots)."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from cosim.plots import band, chatters, make_figures, read_window, run_subtitle
from cosim.sweep.plots import heatmap_norm, histogram_bins, measure_unit, parameter_unit
from cosim.system import FigureSpec, MetricsSpec, SeriesSpec, system_from_dict


def _png_size(path):
    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def _write_csv(path, t, columns):
    """A results.csv as the master writes it (header of column names, one row per point)."""
    np.savetxt(path, np.column_stack([t, *columns.values()]), delimiter=",", fmt="%.17g",
               header=",".join(["time", *columns]), comments="")


def test_chatters_tells_switching_from_smooth():
    t = np.linspace(0, 10, 10001)
    smooth = np.sin(2 * np.pi * t)
    switching = 5 * np.sin(2 * np.pi * t) + 10 * (-1.0) ** np.arange(t.size)
    assert not chatters(smooth)
    assert chatters(switching)
    assert not chatters(switching[:500])                  # short series are drawn as lines anyway
    noisy = smooth + 0.05 * np.random.default_rng(1).standard_normal(t.size)
    assert chatters(noisy)                                # noise reverses at about 2/3 of the samples


def test_band_holds_min_max_and_mean_of_each_column():
    t = np.arange(12.0)
    y = np.array([0, 2, 1, 5, 3, 4, -1, 0, 1, 7, 7, 7], dtype=float)
    tb, lo, hi, mean = band(t, y, columns=4)
    assert np.allclose(lo, [0, 3, -1, 7]) and np.allclose(hi, [2, 5, 1, 7])
    assert np.allclose(mean, [1, 4, 0, 7]) and np.allclose(tb, [1, 4, 7, 10])


def test_read_window_is_the_last_rows_across_blocks(tmp_path, monkeypatch):
    import cosim.recorder as recorder
    t = np.arange(1000) * 1e-3
    _write_csv(tmp_path / "r.csv", t, {"a.u": np.arange(1000.0)})
    monkeypatch.setattr(recorder, "READ_BLOCK_ROWS", 64)      # many blocks, the last one short
    (tw, yw), = read_window(tmp_path / "r.csv", ["a.u"], [lambda c: c["a.u"]], rows=100)
    assert np.array_equal(yw, np.arange(900.0, 1000.0)) and np.allclose(tw, t[900:])


@pytest.mark.parametrize("rows, block, buckets", [(1000, 64, 5000), (1000, 64, 30), (37, 10, 5000)])
def test_one_pass_reads_what_the_two_readers_read(tmp_path, monkeypatch, rows, block, buckets):
    """make_figures' single pass (read_curves): the envelope of read_decimated and the tail
    of read_window, across blocks (the last one short) and with decimation."""
    import cosim.plots as plots
    import cosim.recorder as recorder
    rng = np.random.default_rng(rows + block)
    t = np.arange(rows) * 1e-3
    _write_csv(tmp_path / "r.csv", t, {"a.u": rng.standard_normal(rows), "b.y": rng.standard_normal(rows)})
    for mod in (plots, recorder):
        monkeypatch.setattr(mod, "READ_BLOCK_ROWS", block)
    monkeypatch.setattr(plots, "MAX_PLOT_BUCKETS", buckets)
    fns = [lambda c: c["a.u"], lambda c: c["a.u"] - c["b.y"]]
    curves, windows = plots.read_curves(tmp_path / "r.csv", ["a.u", "b.y"], fns, 100)
    for (t1, y1), (t2, y2) in zip(curves, plots.read_decimated(tmp_path / "r.csv", ["a.u", "b.y"], fns)):
        assert np.array_equal(t1, t2) and np.array_equal(y1, y2)
    for (t1, y1), (t2, y2) in zip(windows, read_window(tmp_path / "r.csv", ["a.u", "b.y"], fns, rows=100)):
        assert np.array_equal(t1, t2) and np.array_equal(y1, y2) and len(y1) == min(rows, 100)
    assert np.array_equal(windows[1][1], (lambda c: c["a.u"] - c["b.y"])(
        {"a.u": np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=1, usecols=1)[-100:],
         "b.y": np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=1, usecols=2)[-100:]}))


def test_a_chattering_series_gets_a_detail_panel_and_a_smooth_one_does_not(tmp_path):
    t = np.arange(6001) * 1e-3
    u = 5 * np.sin(2 * np.pi * t) + 10 * (-1.0) ** np.arange(t.size)
    _write_csv(tmp_path / "r.csv", t, {"c.u": u, "p.x": np.sin(2 * np.pi * t)})
    figs = [FigureSpec("u.png", [SeriesSpec(label="u", column="c.u")], "Control input", "u [V]"),
            FigureSpec("x.png", [SeriesSpec(label="x", column="p.x")], "Position", "x [rad]")]
    make_figures(figs, tmp_path / "r.csv", tmp_path, dpi=100, subtitle="paper; controller = SMC")
    (wu, hu), (wx, hx) = _png_size(tmp_path / "u.png"), _png_size(tmp_path / "x.png")
    assert wu == 960 and wx == 700 and hu == hx           # 9.6 in (main + detail) against 7 in


def test_run_subtitle_names_the_system_and_every_model():
    assert run_subtitle("paper scenario", {"plant": "DCMotor", "controller": "SMC"}) == \
        "paper scenario; plant = DCMotor, controller = SMC"
    assert run_subtitle("", {"controller": "PID"}) == "controller = PID"


def test_units_of_measures_and_parameters_come_from_the_columns():
    spec = MetricsSpec(window_start=2.0, tracking=("plant.theta", "controller.theta_ref"), control="controller.u")
    units = {"plant.theta": "rad", "controller.u": "V", "plant.F_c": "N.m", "plant.T_load": "N.m"}
    assert measure_unit("rms_tracking_error", spec, units) == "rad"
    assert measure_unit("control_tv_per_s", spec, units) == "V/s"
    assert measure_unit("load_nrmse", spec, units) == "-"
    system = system_from_dict({
        "stop_time": 1.0, "step": 1e-3,
        "instances": {"plant": {"fmu": "DCMotor"}},
        "sources": [{"kind": "sine", "amplitude": 10.0, "frequency": 1.0, "targets": {"plant.T_load": 0}}]})
    assert parameter_unit("plant.F_c", system, units) == "N.m"
    assert parameter_unit("source.1.amplitude", system, units) == "N.m"
    assert parameter_unit("source.1.frequency", system, units) == "Hz"
    assert parameter_unit("source.1.phase", system, units) == "rad"
    assert parameter_unit("source.7.amplitude", system, units) == ""


@pytest.mark.parametrize("lo, hi, log", [(3e-5, 0.04, True), (0.25, 1.0, False), (1.0, 1.0, False), (-1.0, 5.0, False)])
def test_heat_maps_use_a_log_scale_when_values_span_decades(lo, hi, log):
    from matplotlib.colors import LogNorm
    norm = heatmap_norm(lo, hi)
    assert isinstance(norm, LogNorm) == log
    if log:   # a good controller's small errors are told apart: the decade below the middle is mid-scale
        assert 0.3 < float(norm(math.sqrt(lo * hi) / 3)) < 0.5


def test_histogram_bins_are_shared_and_log_spaced_across_decades():
    edges, log = histogram_bins(np.array([800.0, 850.0, 11800.0, 12500.0]), 10)
    assert log and edges[0] == 800.0 and math.isclose(edges[-1], 12500.0) and np.all(np.diff(np.log(edges)) > 0)
    edges, log = histogram_bins(np.array([0.25, 0.3, 1.0]), 10)
    assert not log and np.allclose(np.diff(edges), np.diff(edges)[0])
    edges, log = histogram_bins(np.array([1.0, 1.0]), 10)
    assert edges[0] < 1.0 < edges[-1]


def _png_size(path):
    import struct
    data = path.read_bytes()
    return struct.unpack(">II", data[16:24])


def test_a_transient_that_hides_the_measure_window_gets_a_panel_at_its_own_scale(tmp_path):
    """Fig. 5: a start-up error of 7e-3 rad made the 3e-5 rad error the measures report a flat
    line; the figure now also shows the window t >= window_start at its own scale."""
    from cosim.plots import make_figures, with_measure_window, _zoom
    from cosim.system import FigureSpec, MetricsSpec, SeriesSpec
    t = np.linspace(0.0, 10.0, 10001)
    e = -7e-3 * np.exp(-t / 0.1) * np.sin(np.pi * np.minimum(t, 0.3) / 0.3) + 3e-5 * np.sin(2 * np.pi * t)
    csv = tmp_path / "results.csv"
    csv.write_text("time,a.e\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, e)))
    fig = FigureSpec(file="err.png", series=[SeriesSpec(label="error", column="a.e")], ylabel="rad")
    plain = make_figures([fig], csv, tmp_path)[0]
    h_plain = _png_size(plain)[1]
    [zoomed] = with_measure_window([fig], MetricsSpec(window_start=2.0))
    assert zoomed.zoom_from == 2.0 and with_measure_window([fig], None)[0].zoom_from is None
    out = tmp_path / "z"
    out.mkdir()
    path = make_figures([zoomed], csv, out)[0]
    assert _png_size(path)[1] > 1.4 * h_plain                # the second panel
    parts = [((t, e), False, None)]
    assert _zoom(zoomed, parts) == (2.0, 10.0)
    steady = [((t, 3e-5 * np.sin(2 * np.pi * t)), False, None)]   # no transient: no panel
    assert _zoom(zoomed, steady) is None
    late = FigureSpec(file="x.png", series=fig.series, zoom_from=20.0)   # a window after the run
    assert _zoom(late, parts) is None


def test_several_series_are_drawn_in_line_styles_of_their_own(tmp_path, monkeypatch):
    """Fig. 4: the reference was hidden under the position (both solid)."""
    from cosim import plots
    from cosim.system import FigureSpec, SeriesSpec
    seen = []
    real = plots.draw_series

    def spy(ax, t, y, label="", color=None, linewidth=1.0, linestyle="-"):
        seen.append(linestyle)
        return real(ax, t, y, label, color, linewidth, linestyle)

    monkeypatch.setattr(plots, "draw_series", spy)
    csv = tmp_path / "results.csv"
    csv.write_text("time,a.x,a.y\n0,0,0\n1,1,1\n")
    fig = FigureSpec(file="f.png", series=[SeriesSpec("ref", "a.x"), SeriesSpec("pos", "a.y")])
    plots.make_figures([fig], csv, tmp_path)
    assert seen == ["-", "--"]
