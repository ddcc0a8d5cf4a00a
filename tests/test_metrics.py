"""Metrics against hand-computed values."""

import math

import numpy as np
import pytest

from cosim.metrics import (compute_metrics, json_safe, max_abs, measures, nrmse, rms,
                           total_variation_per_s, window_mask)
from cosim.system import EstimateSpec, MetricsSpec


def test_basic_functions():
    assert rms([3.0, 4.0]) == pytest.approx(math.sqrt(12.5))
    assert max_abs([1.0, -5.0, 2.0]) == 5.0
    assert nrmse([1.0, 1.0], [2.0, 2.0]) == pytest.approx(0.5)
    assert math.isnan(nrmse([1.0], [0.0])) and math.isnan(rms([]))
    t = np.array([0.0, 1.0, 2.0, 3.0])
    assert window_mask(t, 1.0).tolist() == [False, True, True, True]
    # window t >= 1: u = 5, 2, 6 -> |diff| = 3 + 4 = 7 over length 3 - 1 = 2
    assert total_variation_per_s([9.0, 5.0, 2.0, 6.0], t, 1.0) == pytest.approx(3.5)


def test_measures_hand_values(tmp_path):
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    cols = {
        "time": t,
        "p.theta": np.array([9.0, 1.0, 2.0, 3.0, 5.0]),
        "c.ref": np.array([0.0, 1.0, 1.0, 4.0, 5.0]),
        "c.u": np.array([100.0, 1.0, -1.0, 1.0, 0.0]),
        "c.Tf_hat": np.array([7.0, 1.0, 1.0, 1.0, 1.0]),
        "p.Tf": np.array([0.0, 2.0, 2.0, 2.0, 2.0]),
        "c.Tl_hat": np.array([7.0, 0.0, 3.0, 0.0, 3.0]),
        "p.Tl": np.array([0.0, 1.0, 1.0, 1.0, 1.0]),
    }
    spec = MetricsSpec(window_start=0.5, tracking=("p.theta", "c.ref"), control="c.u",
                       estimates={"friction": EstimateSpec("c.Tf_hat", "p.Tf"),
                                  "load": EstimateSpec("c.Tl_hat", "p.Tl")})
    m = measures(spec, cols)
    # errors in window: 0, 1, -1, 0
    assert m["rms_tracking_error"] == pytest.approx(math.sqrt(0.5))
    assert m["max_tracking_error"] == 1.0
    # u in window: 1, -1, 1, 0 -> TV = 2 + 2 + 1 = 5 over 2.0 - 0.5
    assert m["control_tv_per_s"] == pytest.approx(5 / 1.5)
    assert m["friction_nrmse"] == pytest.approx(0.5)               # err -1 vs 2
    # load err: -1, 2, -1, 2 -> rms sqrt(2.5); truth rms 1
    assert m["load_nrmse"] == pytest.approx(math.sqrt(2.5))
    # lumped: est 1,4,1,4 vs truth 3 -> err -2,1,-2,1 -> rms sqrt(2.5) / 3
    assert m["lumped_nrmse"] == pytest.approx(math.sqrt(2.5) / 3)

    header = list(cols)
    data = np.column_stack([cols[h] for h in header])
    p = tmp_path / "results.csv"
    np.savetxt(p, data, delimiter=",", header=",".join(header), comments="", fmt="%.17g")
    assert compute_metrics(spec, p) == pytest.approx(m)


def test_partial_spec_and_json_safe():
    cols = {"time": np.array([0.0, 1.0]), "a.x": np.array([1.0, 1.0]), "b.y": np.array([0.0, 0.0])}
    m = measures(MetricsSpec(estimates={"e": EstimateSpec("a.x", "b.y")}), cols)
    assert set(m) == {"e_nrmse", "lumped_nrmse"} and math.isnan(m["e_nrmse"])
    assert json_safe(m) == {"e_nrmse": None, "lumped_nrmse": None}
    assert compute_metrics(None, "unused.csv") == {}


def test_streaming_measures_equal_whole_columns(tmp_path):
    """compute_metrics reads the file block by block; the result equals measures() on
    the whole columns, whatever the block boundaries (window start inside a block)."""
    from cosim.metrics import StreamingMeasures
    from cosim.recorder import iter_column_blocks
    rng = np.random.default_rng(3)
    n = 1001
    t = np.linspace(0.0, 10.0, n)
    cols = {"time": t, "p.theta": rng.normal(size=n), "c.ref": rng.normal(size=n),
            "c.u": rng.normal(size=n), "c.Tf_hat": rng.normal(size=n), "p.Tf": rng.normal(size=n),
            "c.Tl_hat": rng.normal(size=n), "p.Tl": rng.normal(size=n)}
    spec = MetricsSpec(window_start=2.0, tracking=("p.theta", "c.ref"), control="c.u",
                       estimates={"friction": EstimateSpec("c.Tf_hat", "p.Tf"),
                                  "load": EstimateSpec("c.Tl_hat", "p.Tl")})
    whole = measures(spec, cols)
    header = list(cols)
    p = tmp_path / "results.csv"
    np.savetxt(p, np.column_stack([cols[h] for h in header]), delimiter=",",
               header=",".join(header), comments="", fmt="%.17g")
    for rows in (1, 7, 199, 1000, 5000):
        acc = StreamingMeasures(spec)
        for block in iter_column_blocks(p, ["time"] + spec.columns(), rows):
            acc.add(block)
        assert acc.result() == pytest.approx(whole, rel=1e-12)
    assert compute_metrics(spec, p) == pytest.approx(whole, rel=1e-12)


def test_plot_envelope_keeps_extremes_in_time_order():
    from cosim.plots import envelope
    t = np.arange(10.0)
    y = np.array([0.0, 5.0, -1.0, 2.0, 2.0, -7.0, 1.0, 3.0, 0.0, 9.0])
    te, ye = envelope(t, y, 4)
    # buckets [0..3]: min -1 at 2, max 5 at 1; [4..7]: min -7 at 5, max 3 at 7; [8, 9]: 0 at 8, 9 at 9
    assert te.tolist() == [1.0, 2.0, 5.0, 7.0, 8.0, 9.0]
    assert ye.tolist() == [5.0, -1.0, -7.0, 3.0, 0.0, 9.0]
    assert envelope(t, y, 1)[1] is y


def test_window_end_bounds_every_measure_and_streaming_agrees(tmp_path):
    from cosim.metrics import compute_metrics_windows
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    # window [1, 3]: rows 1..3; errors 1, -2, 2; u = 5, 2, 6 -> TV (3 + 4) / (3 - 1)
    assert window_mask(t, 1.0, 3.0).tolist() == [False, True, True, True, False]
    assert total_variation_per_s([9.0, 5.0, 2.0, 6.0, 100.0], t, 1.0, 3.0) == pytest.approx(3.5)
    cols = {"time": t, "p.y": np.array([0.0, 2.0, 0.0, 5.0, 50.0]), "c.r": np.array([0.0, 1.0, 2.0, 3.0, 4.0]),
            "c.u": np.array([9.0, 5.0, 2.0, 6.0, 100.0]),
            "c.e": np.array([0.0, 1.0, 1.0, 1.0, 9.0]), "p.e": np.array([0.0, 2.0, 2.0, 2.0, 0.0])}
    spec = MetricsSpec(window_start=1.0, window_end=3.0, tracking=("p.y", "c.r"), control="c.u",
                       estimates={"load": EstimateSpec("c.e", "p.e")})
    m = measures(spec, cols)
    assert m["rms_tracking_error"] == pytest.approx(math.sqrt((1 + 4 + 4) / 3))
    assert m["max_tracking_error"] == pytest.approx(2.0)
    assert m["control_tv_per_s"] == pytest.approx(3.5)
    assert m["load_nrmse"] == pytest.approx(0.5)
    path = tmp_path / "results.csv"
    names = list(cols)
    path.write_text(",".join(names) + "\n" + "".join(",".join(repr(float(cols[n][i])) for n in names) + "\n"
                                                      for i in range(len(t))))
    w = compute_metrics_windows(spec, path, {"mid": (1.0, 3.0), "tail": (3.0, None), "all": (0.0, None)})
    for k in m:
        assert w["mid"][k] == pytest.approx(m[k])
    import dataclasses
    for name, (a, b) in (("tail", (3.0, None)), ("all", (0.0, None))):
        ref = measures(dataclasses.replace(spec, window_start=a, window_end=b), cols)
        assert w[name] == pytest.approx(ref, nan_ok=True)
    assert w["tail"]["max_tracking_error"] == pytest.approx(46.0)


def test_window_end_in_the_system_file():
    from cosim.errors import ConfigError
    from cosim.system import system_from_dict
    from cosim.system_files import load_builtin_system
    d = load_builtin_system("paper").to_dict()
    d["metrics"]["window_end"] = 8.0
    s = system_from_dict(d)
    assert s.metrics.window_end == 8.0 and system_from_dict(s.to_dict()).metrics.window_end == 8.0
    d["metrics"]["window_end"] = 1.0
    with pytest.raises(ConfigError, match="window_end must be finite and > window_start"):
        system_from_dict(d)


def test_window_edges_and_degenerate_windows():
    """The window tolerance is 1e-9 relative to the window start (absolute below 1 s); one row in
    the window, a window of zero length or no rows give NaN (the TV needs a difference)."""
    assert window_mask([0.5 - 0.9e-9, 0.5 - 1.5e-9], 0.5).tolist() == [True, False]
    assert window_mask([1.0 - 1e-9], 1.0).tolist() == [True]   # "within 1e-9" includes 1e-9
    assert window_mask([1000.0 - 0.9e-6, 1000.0 - 1.1e-6], 1000.0).tolist() == [True, False]
    assert math.isnan(total_variation_per_s([5.0], [3.0], 2.0))
    assert total_variation_per_s([1.0, 4.0], [1.0, 1.5], 1.0) == pytest.approx(6.0)   # 3 over 0.5 s
    assert math.isnan(total_variation_per_s([1.0, 2.0], [1.0, 2.0], 2.0))           # zero length
    assert math.isnan(total_variation_per_s([1.0, 2.0], [1.0, 2.0], 3.0))           # no rows
    assert math.isnan(max_abs([])) and math.isnan(nrmse([], []))


def test_streaming_degenerate_blocks():
    """Blocks before the window, a zero-truth estimate, one-row windows: the same NaN / values as
    the whole-column measures."""
    from cosim.metrics import StreamingMeasures
    spec = MetricsSpec(window_start=1.0, tracking=("a", "b"), control="u",
                       estimates={"e": EstimateSpec("x", "y"), "f": EstimateSpec("x", "z"),
                                  "g": EstimateSpec("x", "w")})
    acc = StreamingMeasures(spec)
    r = acc.result()   # nothing yet
    assert all(math.isnan(v) for v in r.values()) and set(r) == {
        "rms_tracking_error", "max_tracking_error", "control_tv_per_s", "e_nrmse", "f_nrmse", "g_nrmse",
        "lumped_nrmse"}
    block = {"time": np.array([0.0, 0.5]), "a": np.ones(2), "b": np.zeros(2), "u": np.ones(2),
             "x": np.ones(2), "y": np.zeros(2), "z": np.ones(2), "w": np.ones(2)}
    acc.add(block)      # entirely before the window
    assert math.isnan(acc.result()["rms_tracking_error"])
    block = {"time": np.array([1.0, 1.5]), "a": np.array([1.0, 3.0]), "b": np.zeros(2),
             "u": np.array([2.0, -1.0]), "x": np.array([1.0, 1.0]), "y": np.zeros(2), "z": np.array([2.0, 2.0]),
             "w": np.array([0.5, 0.5])}
    acc.add(block)
    r = acc.result()
    assert r["rms_tracking_error"] == pytest.approx(math.sqrt(5.0)) and r["max_tracking_error"] == 3.0
    assert r["control_tv_per_s"] == pytest.approx(3.0 / 0.5)
    assert math.isnan(r["e_nrmse"])                       # truth 0: undefined
    assert r["f_nrmse"] == pytest.approx(0.5)
    assert r["g_nrmse"] == pytest.approx(1.0)              # err 0.5 over truth 0.5 (sum of squares < 1)
    assert r["lumped_nrmse"] == pytest.approx(nrmse([3.0, 3.0], [2.5, 2.5]))  # 3 x vs 0 + 2 + 0.5
    whole = measures(spec, {k: np.concatenate([np.array([0.0, 0.5]) if k == "time" else np.ones(2), v])
                            for k, v in block.items()})
    for key in ("rms_tracking_error", "max_tracking_error", "control_tv_per_s", "f_nrmse", "g_nrmse"):
        assert r[key] == pytest.approx(whole[key]), key
    # one row exactly at the window start: tracking defined, TV over a zero length undefined
    one = StreamingMeasures(MetricsSpec(window_start=1.0, tracking=("a", "b"), control="u"))
    one.add({"time": np.array([0.5, 1.0]), "a": np.array([0.0, 2.0]), "b": np.zeros(2), "u": np.ones(2)})
    r = one.result()
    assert r["rms_tracking_error"] == 2.0 and math.isnan(r["control_tv_per_s"])


def test_json_safe_recurses():
    obj = {"a": 1.5, "b": [2.0, math.inf, (3.0, math.nan)], "c": "x", "d": 3, "e": {"f": -math.inf, "g": 0.0}}
    assert json_safe(obj) == {"a": 1.5, "b": [2.0, None, [3.0, None]], "c": "x", "d": 3,
                              "e": {"f": None, "g": 0.0}}


def test_window_end_tolerance_is_relative_above_one():
    # window_end 1.5: tolerance 1e-9 * 1.5; window_end 5: 5e-9
    t = np.array([1.5, 1.5 + 1.2e-9, 1.5 + 1.8e-9])
    assert window_mask(t, 0.0, 1.5).tolist() == [True, True, False]
    t = np.array([5.0, 5.0 + 4e-9, 5.0 + 6e-9])
    assert window_mask(t, 0.0, 5.0).tolist() == [True, True, False]
    t = np.array([0.5, 0.5 + 0.9e-9, 0.5 + 1.1e-9])
    assert window_mask(t, 0.0, 0.5).tolist() == [True, True, False]
    # exactly at the end plus its tolerance: inside (both ends are inclusive)
    assert window_mask(np.array([2.0 + 1e-9 * 2.0, 0.0 - 1e-9]), 0.0, 2.0).tolist() == [True, True]


def test_measures_note_word_for_word():
    from cosim.metrics import measures_note
    assert measures_note(None, 1.0, {"rms_e": math.nan}) is None
    spec = MetricsSpec(window_start=2.0)
    assert measures_note(spec, 1.0, {}) == (
        "no measures: the run ends at t = 1 s, before the start of the measure window t >= 2 s (the system's "
        "[metrics] window_start); run past 2 s")
    # the start's tolerance: 1e-9 below 1 s, relative above; at exactly start - tolerance: not before
    half = MetricsSpec(window_start=0.5)
    assert measures_note(half, 0.5 - 1e-9 * max(1.0, 0.5), {}) is None
    assert measures_note(half, 0.5 - 1.5e-9, {}).startswith("no measures: the run ends at t = 0.5 s")
    assert measures_note(MetricsSpec(window_start=4.0), 4.0 - 3e-9, {}) is None
    assert measures_note(MetricsSpec(window_start=4.0), 4.0 - 5e-9, {}).startswith("no measures")
    assert measures_note(MetricsSpec(window_start=-4.0), -4.0 - 3e-9, {}) is None
    # undefined measures (NaN floats) are named; other values are not
    values = {"rms_e": 0.1, "nrmse_f": math.nan, "count": 3, "tv_u": math.nan, "max_e": 0.0}
    assert measures_note(MetricsSpec(window_start=1.0), 5.0, values) == (
        "undefined over the window t >= 1 s: nrmse_f, tv_u (an nrmse needs a true signal that is not zero over "
        "the window to round-off, rms(truth) > 1e-09 max |truth|; the total variation needs 2 rows or more in the "
        "window)")
    assert measures_note(MetricsSpec(window_start=1.0, window_end=3.5), 5.0, {"tv_u": math.nan}) == (
        "undefined over the window 1 s <= t <= 3.5 s: tv_u (an nrmse needs a true signal that is not zero over "
        "the window to round-off, rms(truth) > 1e-09 max |truth|; the total variation needs 2 rows or more in the "
        "window)")
    assert measures_note(MetricsSpec(window_start=1.0), 5.0, {"rms_e": 0.1, "count": 3}) is None


def test_a_window_of_one_row_at_a_zero_crossing_gives_no_absurd_number(tmp_path):
    """``cosim run --stop-time 2`` on the paper scenario: the window t >= 2 s holds one row,
    where the sine load 10 sin(2 pi t) is -4.9e-15 N.m (round-off zero). The load nrmse was
    3.669e+14; it is undefined, and so is the total variation (one row, no difference). The
    tracking measures of that one row stay defined. Whole columns and streaming agree."""
    from cosim.metrics import StreamingMeasures, measures_note
    t = np.arange(0, 2001) * 1e-3
    load = 10 * np.sin(2 * np.pi * t)
    assert 0 < abs(load[-1]) < 1e-13
    cols = {"time": t, "p.theta": 0.05 * np.sin(2 * np.pi * t) + 1e-4, "c.ref": 0.05 * np.sin(2 * np.pi * t),
            "c.u": np.cos(t), "c.Tl_hat": load + 0.5, "p.Tl": load,
            "c.Tf_hat": np.full_like(t, 2.0), "p.Tf": np.full_like(t, 2.5)}
    spec = MetricsSpec(window_start=2.0, tracking=("p.theta", "c.ref"), control="c.u",
                       estimates={"load": EstimateSpec("c.Tl_hat", "p.Tl"),
                                  "friction": EstimateSpec("c.Tf_hat", "p.Tf")})
    acc = StreamingMeasures(spec)
    for a in range(0, len(t), 300):
        acc.add({k: v[a:a + 300] for k, v in cols.items()})
    for m in (measures(spec, cols), acc.result()):
        assert math.isnan(m["load_nrmse"]) and math.isnan(m["control_tv_per_s"])
        assert m["rms_tracking_error"] == pytest.approx(1e-4) and m["max_tracking_error"] == pytest.approx(1e-4)
        assert m["friction_nrmse"] == pytest.approx(0.2)          # |2 - 2.5| / 2.5 at the one row
        assert m["lumped_nrmse"] == 0.0       # (load + 0.5 + 2) - (load + 2.5): the errors cancel
        assert "t >= 2 s: control_tv_per_s, load_nrmse (" in measures_note(spec, 2.0, m)
    # one row more: the load is 0.063 N.m there, far above round-off, and the TV has a difference
    spec2 = MetricsSpec(window_start=1.999, control="c.u", estimates={"load": EstimateSpec("c.Tl_hat", "p.Tl")})
    m2 = measures(spec2, cols)
    assert math.isfinite(m2["load_nrmse"]) and m2["load_nrmse"] < 20
    assert m2["control_tv_per_s"] == pytest.approx(abs(np.cos(2.0) - np.cos(1.999)) / 1e-3)


def test_nrmse_round_off_zero_is_relative_to_the_run_scale():
    assert math.isnan(nrmse([1.0], [1e-15], scale=10.0))           # 1e-16 of the scale
    assert nrmse([1.0], [1e-6], scale=10.0) == pytest.approx((1.0 - 1e-6) / 1e-6)   # small, not zero
    assert nrmse([2.0, 2.0], [1.0, -1.0]) == pytest.approx(math.sqrt(5))      # default scale: the truth's own
    # a window of one row between two rows (window_start between samples): no total variation
    t = np.array([0.0, 1.0, 2.0])
    assert math.isnan(total_variation_per_s([1.0, 2.0, 4.0], t, 1.5))
