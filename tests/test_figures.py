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


# ---------------------------------------------------------------- what a reader sees
# (the Figure objects cosim.plots.build_figure draws, inspected without reading pixels;
# tests/figure_checks.py measures them independently of cosim.plots)

from figure_checks import legend_hits, offset_texts, outside_figure   # noqa: E402

LONG_NAME = "LeadLagControllerWithAnUnusuallyLongModelNameForTheServo_v22"


def _parts(*series):
    return [((np.asarray(t, dtype=float), np.asarray(y, dtype=float)), False, None) for t, y in series]


def test_a_long_controller_name_is_wrapped_into_the_figure_not_cut_off():
    """A 60-character controller name ran past the figure's edge in the subtitle."""
    from cosim.plots import build_figure
    assert len(LONG_NAME) == 60
    t = np.linspace(0, 1, 200)
    subtitle = run_subtitle("paper scenario: DC motor position control, LuGre friction, sine load",
                            {"plant": "DCMotor", "controller": LONG_NAME})
    spec = FigureSpec("u.png", [SeriesSpec("u", "c.u")], f"Control input of {LONG_NAME} and {LONG_NAME}", "u [V]")
    fig = build_figure(spec, _parts((t, np.sin(t))), subtitle)
    sub = fig.axes[0]._left_title
    assert LONG_NAME in sub.get_text() and "controller = " + LONG_NAME in sub.get_text().replace("\n", " ")
    assert "\n" in fig._suptitle.get_text()                    # two names do not fit one line: wrapped
    assert outside_figure(fig, [fig._suptitle, sub]) == []
    # beside a detail panel the subtitle ends where the main axes end (the panel has its own title)
    u = 5 * np.sin(2 * np.pi * t.repeat(30)) + 10 * (-1.0) ** np.arange(t.size * 30)
    tt = np.linspace(0, 1, u.size)
    fig = build_figure(spec, [((tt, u), True, (tt[-100:], u[-100:]))], subtitle)
    ax, dax = fig.axes[:2]
    fig.canvas.draw()
    box = ax._left_title.get_window_extent(fig.canvas.get_renderer())
    assert box.x1 <= dax.get_window_extent().x0 and outside_figure(fig, [fig._suptitle, ax._left_title]) == []


@pytest.mark.parametrize("dpi", [80, 100, 120, 150])
def test_a_word_wider_than_the_figure_shrinks_then_breaks(dpi):
    """At any resolution: hinting rounds each glyph to whole pixels, so a word's width at the
    smaller size is measured, not scaled from its width at the title's own size."""
    from cosim.plots import MIN_TITLE_SIZE, build_figure
    t = np.linspace(0, 1, 50)
    fig = build_figure(FigureSpec("x.png", [SeriesSpec("x", "p.x")], "X" * 150, "x"), _parts((t, t)), dpi=dpi)
    title = fig._suptitle
    assert title.get_fontsize() == MIN_TITLE_SIZE and title.get_text().replace("\n", "") == "X" * 150
    assert outside_figure(fig, [title]) == []


def _fake_models(system, lacking: dict):
    """ModelInfo stand-ins: every variable the system names, but ``lacking`` (instance -> names)."""
    from pathlib import Path
    from types import SimpleNamespace
    names: dict = {inst: {} for inst in system.instances}
    for c in system.connections:
        for ref, causality in ((c.source, "output"), (c.target, "input")):
            inst, name = ref.split(".", 1)
            names[inst][name] = causality
    for s in system.sources:
        for ref in s.targets:
            inst, name = ref.split(".", 1)
            names[inst][name] = "input"
    for ref in system.referenced_columns():
        inst, name = ref.split(".", 1)
        names[inst].setdefault(name, "output")
    out = {}
    for inst, vs in names.items():
        vs = {n: SimpleNamespace(causality=c) for n, c in vs.items() if n not in lacking.get(inst, ())}
        out[inst] = SimpleNamespace(variables=vs, parameter_names=[], path=Path(f"{inst}.fmu"), model_name=inst,
                                    inputs=[n for n, v in vs.items() if v.causality == "input"],
                                    outputs=[n for n, v in vs.items() if v.causality == "output"])
    return out


def test_a_figure_without_some_of_its_series_is_titled_by_what_it_draws():
    """Fig. 2 kept "Friction torque and its estimate" under a controller without an estimate
    output; the title is now that of the series drawn (each series' ``title``), for every
    figure that loses a series, and a figure that keeps all of them keeps its title."""
    from cosim.degrade import usable
    from cosim.plots import build_figure
    from cosim.system_files import load_builtin_system
    system = load_builtin_system("paper")
    system.swapped = {"controller", "plant"}
    kept, skipped = usable(system, _fake_models(system, {"controller": {"T_friction_hat", "T_load_hat"}}))
    titles = {f.file: f.title for f in kept.figures}
    assert titles["fig2_friction.png"] == "Friction torque" and titles["fig3_load.png"] == "Load torque"
    assert titles["fig4_position.png"] == "Position and reference"          # all its series: as written
    assert "fig2_friction.png: estimate" in skipped["series"]
    fig2 = next(f for f in kept.figures if f.file == "fig2_friction.png")
    t = np.linspace(0, 1, 100)
    assert build_figure(fig2, _parts((t, np.sin(t))))._suptitle.get_text() == "Friction torque"
    kept, _ = usable(system, _fake_models(system, {"plant": {"T_friction"}}))   # a plant without friction output
    assert {f.file: f.title for f in kept.figures}["fig2_friction.png"] == "Friction torque estimate"
    # a spec whose series carry no title: named by their labels, after the y quantity
    spec = FigureSpec("f.png", [SeriesSpec("true", "p.T"), SeriesSpec("estimate", "c.T_hat")],
                      "Torque and its estimate", "torque [N.m]")
    assert spec.title_of(spec.series[:1]) == "Torque: true" and spec.title_of(spec.series) == spec.title


def test_a_series_that_is_zero_throughout_says_so_in_the_legend():
    """PID's estimate output is 0 at every step: drawn, its legend entry says it is 0."""
    from cosim.plots import build_figure
    t = np.linspace(0, 1, 100)
    spec = FigureSpec("f.png", [SeriesSpec("true", "p.T"), SeriesSpec("estimate", "c.T_hat")], "T", "T [N.m]")
    fig = build_figure(spec, _parts((t, np.sin(t)), (t, np.zeros_like(t))))
    assert [x.get_text() for x in fig.axes[0].get_legend().get_texts()] == ["true", "estimate (0 throughout)"]


def test_the_legend_covers_no_peak_of_the_curves():
    """Two-inertia fig. 2: a friction torque whose +-3.3 N.m plateaus fill the axes from edge to
    edge, and a zero estimate through the middle; the legend sat on the peaks ("best" found no
    free place). It is now where no curve is, the y range given headroom where none is free."""
    from cosim.plots import build_figure
    t = np.linspace(0, 4, 8001)
    friction = 3.3 * np.tanh(40 * np.sin(2 * np.pi * t)) * (1 - 0.2 * np.cos(4 * np.pi * t) ** 2)
    spec = FigureSpec("fig2.png", [SeriesSpec("true", "plant.T_friction"), SeriesSpec("estimate", "c.T_hat")],
                      "Friction torque and its estimate", "torque [N.m]")
    for parts in (_parts((t, friction), (t, np.zeros_like(t))), _parts((t, friction), (t, 0.9 * friction))):
        fig = build_figure(spec, parts, "two-inertia; plant = TwoInertiaDrive, controller = AFSMC")
        fig.canvas.draw()
        assert legend_hits(fig.axes[0], fig.canvas.get_renderer()) == 0
    # where there is room, the data keep the axes' full height: no headroom added
    calm = _parts((t, np.sin(2 * np.pi * t) * np.exp(-t)), (t, 0.9 * np.sin(2 * np.pi * t) * np.exp(-t)))
    fig = build_figure(spec, calm)
    fig.canvas.draw()
    assert legend_hits(fig.axes[0], fig.canvas.get_renderer()) == 0 and fig.axes[0].get_ylim()[1] < 1.2


def test_no_axis_of_a_run_figure_has_an_offset_text():
    """A value of 21.29 that moves by 1e-3 was drawn as ticks 0.001-0.004 and '+2.129e1' at the
    end of the axis; an error of 3e-5 as ticks 1-3 and '1e-5'. Each tick now carries its value."""
    from cosim.plots import build_figure
    t = np.linspace(2.000, 2.003, 400)
    spec = FigureSpec("tv.png", [SeriesSpec("tv", "c.tv")], "TV", "tv [V/s]", zoom_from=2.0015)
    tv = 21.291 + (t - 2.0) + 0.5 * (t < 2.0002)               # a start-up: the window panel too
    fig = build_figure(spec, _parts((t, tv)))
    assert len(fig.axes) == 2 and offset_texts(fig) == []
    labels = [x.get_text() for x in fig.axes[0].get_yticklabels()]
    assert any(x.startswith("21.") for x in labels) and any(x.startswith("2.00") for x in
                                                            (y.get_text() for y in fig.axes[0].get_xticklabels()))
    fig = build_figure(FigureSpec("e.png", [SeriesSpec("e", "a.e")], "E", "e [rad]"), _parts((t, 3e-5 * np.sin(t * 1e3))))
    assert offset_texts(fig) == []
    assert any("e-5" in x.get_text().replace("\N{MINUS SIGN}", "-") for x in fig.axes[0].get_yticklabels())


def _sweep_plan(grid, controllers=("afsmc", "pid"), random=()):
    from types import SimpleNamespace
    from cosim.system_files import load_builtin_system
    system = load_builtin_system("paper")
    models = {c: {"plant": SimpleNamespace(path="/nonexistent/DCMotor.fmu", model_name="TwoInertiaDrive"),
                  "controller": SimpleNamespace(path="/nonexistent/c.fmu", model_name=c.upper())}
              for c in controllers}
    design = SimpleNamespace(controllers=list(controllers), grid=grid, random=list(random))
    return SimpleNamespace(design=design, name="study", variants={c: system for c in controllers}, models=models)


def test_no_axis_of_a_sweep_figure_has_an_offset_text_and_its_ticks_tell_values_apart():
    """The sweep figure's control_tv_per_s axis read '+2.129e1' over ticks 0.001-0.004."""
    from types import SimpleNamespace
    from cosim.sweep.plots import sweep_figures
    axis = SimpleNamespace(name="plant.F_c", values=[2.0, 2.001, 2.002, 2.003], log=False)
    rows = [{"status": "ok", "controller": c, "plant.F_c": repr(v), "rms_tracking_error": repr(2.4e-5 + k * 1e-8),
             "control_tv_per_s": repr(21.291 + v - 2.0 + k * 1e-3), "friction_nrmse": "0.1"}
            for k, c in enumerate(("afsmc", "pid")) for v in axis.values]
    [(name, fig, _)] = sweep_figures(_sweep_plan([axis]), rows)
    assert name == "sweep_plant.F_c.png" and offset_texts(fig) == []
    assert "plant = TwoInertiaDrive" in fig._suptitle.get_text().replace("\n", " ")
    assert legend_hits(fig.axes[0], fig.canvas.get_renderer()) == 0
    axis2 = SimpleNamespace(name="plant.sigma2", values=[1.0, 1.5], log=False)
    rows = [dict(r, **{"plant.sigma2": repr(s)}) for r in rows for s in axis2.values]
    figures = sweep_figures(_sweep_plan([axis, axis2]), rows)
    assert {n for n, _, _ in figures} >= {"heatmap_control_tv_per_s.png"}
    for _, fig, _ in figures:
        assert offset_texts(fig) == []
        # the grid's values told apart at their ticks (they read 2, 2, 2, 2)
        assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["2", "2.001", "2.002", "2.003"]


def test_the_labels_of_a_short_log_axis_do_not_run_into_each_other():
    """The Monte Carlo histograms' rms axis (3e-5 to 3e-4, log) labelled every minor tick in
    mathtext ('3x10^-5 4x10^-5 6x10^-5'), on top of each other."""
    from types import SimpleNamespace
    from cosim.sweep.plots import sweep_figures
    rows = [{"status": "ok", "controller": c, "rms_tracking_error": repr(v), "control_tv_per_s": repr(w)}
            for c, vs, w in (("afsmc", (2.5e-5, 2.7e-5, 2.9e-5, 3.0e-5), 21.0), ("pid", (2.9e-4, 3.1e-4, 3.3e-4), 1.2e4))
            for v in vs]
    random = [SimpleNamespace(name="plant.sigma0", dist=SimpleNamespace(text="uniform:150:400"))]
    [(name, fig, _)] = sweep_figures(_sweep_plan([], random=random), rows)
    assert name == "histograms.png" and offset_texts(fig) == []
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        boxes = sorted((t.get_window_extent(renderer) for t in ax.get_xticklabels(which="both")
                        if t.get_visible() and t.get_text()), key=lambda b: b.x0)
        assert len(boxes) >= 2
        assert all(a.x1 < b.x0 for a, b in zip(boxes, boxes[1:])), [t.get_text() for t in ax.get_xticklabels()]
