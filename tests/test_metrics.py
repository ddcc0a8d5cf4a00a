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
