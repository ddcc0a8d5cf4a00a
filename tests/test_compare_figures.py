"""The figures of ``cosim compare`` as a reader sees them (cosim.compare.comparison_figures,
inspected as matplotlib Figures, no pixels read): every controller overlaid on the same axes
at the same scale, the measure window at its own scale where the start-up hides it, and a
subtitle that names the FMU each instance ran."""
from __future__ import annotations

import json

import numpy as np
import pytest

from cosim.compare import comparison_figures
from cosim.system_files import load_builtin_system
from figure_checks import legend_hits, offset_texts, outside_figure

T = np.arange(10001) * 1e-3


def _run(folder, error, u, models):
    """A run folder as the master writes it: results.csv and metrics.json (its "fmus")."""
    folder.mkdir(parents=True)
    theta_ref = 0.05 * np.sin(2 * np.pi * T)
    cols = {"controller.theta_ref": theta_ref, "plant.theta": theta_ref + error, "controller.u": u}
    np.savetxt(folder / "results.csv", np.column_stack([T, *cols.values()]), delimiter=",", fmt="%.17g",
               header=",".join(["time", *cols]), comments="")
    fmus = {inst: {"fmu": model, "path": str(folder / f"{model}.fmu"), "model_name": model}
            for inst, model in models.items()}
    (folder / "metrics.json").write_text(json.dumps({"status": "ok", "fmus": fmus}))
    return folder / "results.csv"


def _runs(tmp_path, plant="DCMotor", names=None):
    """Three controllers as the paper's comparison shows them: AFSMC with a -7e-3 rad start-up
    and 3e-5 rad after it, SMC chattering at +-5e-4 rad, PID at +-1.4e-4 rad."""
    names = names or {"afsmc": "AFSMC", "smc": "SMC", "pid": "PID"}
    rng = np.random.default_rng(0)
    sine = np.sin(2 * np.pi * T)
    errors = [-7e-3 * (T / 0.03) * np.exp(1 - T / 0.03) + 3e-5 * sine,      # -7e-3 rad at t = 0.03 s
              5e-4 * sine + 2e-5 * rng.standard_normal(T.size),
              1.4e-4 * np.sin(2 * np.pi * T + 1.0)]
    controls = [5 * sine, 5 * sine + 10 * (-1.0) ** np.arange(T.size), 5 * sine + 0.1]
    return {label: _run(tmp_path / label, e, u, {"plant": plant, "controller": model})
            for (label, model), e, u in zip(names.items(), errors, controls)}


def _data_lines(ax):
    return [line for line in ax.get_lines() if line.get_gid() != "cosim-marker"]


def test_controllers_are_overlaid_on_shared_axes_with_the_window_at_its_own_scale(tmp_path):
    """Stacked panels gave each controller a y-scale of its own (AFSMC +-7e-3 against PID
    +-8e-4): sizes could not be compared. Now one axes holds every controller, one colour and
    line style each, with a legend; the start-up hides the window, so a panel below shows
    t >= window_start at its own scale, every controller in it too."""
    system = load_builtin_system("paper")
    figures = dict(comparison_figures(_runs(tmp_path), system))
    assert set(figures) == {"compare_tracking_error.png", "compare_control_input.png"}
    fig = figures["compare_tracking_error.png"]
    main = fig.axes[0]
    zoom = [ax for ax in fig.axes if "measure window" in ax.get_title(loc="left")]
    detail = [ax for ax in fig.axes if ax.get_title(loc="right").startswith("detail")]
    assert len(zoom) == 1 and len(detail) == 1 and len(fig.axes) == 3   # SMC chatters: its detail panel
    lines = _data_lines(main)
    assert len(lines) == 3                                     # the three controllers, on one axes
    assert len({line.get_color() for line in lines}) == 3
    assert len({line.get_linestyle() for line in lines}) == 3
    labels = [t.get_text() for t in main.get_legend().get_texts()]
    assert [label.split(" ")[0] for label in labels] == ["afsmc", "smc", "pid"]
    assert "band" in labels[1]                                 # SMC: mean and translucent band
    [band] = main.collections
    assert band.get_alpha() < 0.5
    lo, hi = main.get_ylim()
    assert lo < -6e-3 and hi > 4e-4                             # one scale: the start-up and SMC's size
    zax = zoom[0]
    assert len(_data_lines(zax)) == 3 and zax.get_xlim()[0] == system.metrics.window_start
    zlo, zhi = zax.get_ylim()
    assert zhi - zlo < 0.2 * (hi - lo) and zhi > 4e-4           # the window at its own scale, shared by all


def test_the_subtitle_names_the_fmu_of_each_instance_as_run(tmp_path):
    """After --plant TwoInertiaDrive.fmu the subtitle named the paper's system and no FMU."""
    system = load_builtin_system("paper")
    figures = comparison_figures(_runs(tmp_path, plant="TwoInertiaDrive"), system)
    for _, fig in figures:
        sub = fig.axes[0].get_title(loc="left").replace("\n", " ")
        assert system.name in sub
        assert "plant = TwoInertiaDrive" in sub and "DCMotor" not in sub
        assert "controller = AFSMC, SMC, PID" in sub


def test_a_long_controller_name_fits_in_the_compare_figures(tmp_path):
    long = "LeadLagControllerWithAnUnusuallyLongModelNameForTheServo_v22"
    assert len(long) == 60
    runs = _runs(tmp_path, names={"mine": long, "smc": "SMC", "pid": "PID"})
    for _, fig in comparison_figures(runs, load_builtin_system("paper")):
        sub = fig.axes[0]._left_title
        assert long in sub.get_text()                           # whole, on a line of its own if need be
        assert outside_figure(fig, [fig._suptitle, sub]) == []


@pytest.mark.parametrize("file", ["compare_tracking_error.png", "compare_control_input.png"])
def test_compare_figures_have_no_offset_text_and_a_legend_clear_of_the_curves(tmp_path, file):
    fig = dict(comparison_figures(_runs(tmp_path), load_builtin_system("paper")))[file]
    assert offset_texts(fig) == []
    assert legend_hits(fig.axes[0], fig.canvas.get_renderer()) == 0
