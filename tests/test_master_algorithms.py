"""Gauss-Seidel and Jacobi give exactly the co-simulation sequences they imply."""

import time

import numpy as np
import pytest

from cosim.fmu_loader import ModelInfo
from cosim.loop import derive_order
from cosim.master import load_models, run_system
from cosim.recorder import read_header
from cosim.system import system_from_dict
from fixtures.build_test_fmus import build_fmus

H = 0.1


@pytest.fixture(scope="module")
def fmus():
    return build_fmus()


def read_csv(path):
    header = read_header(path)
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return header, {n: data[:, i] for i, n in enumerate(header)}


def chain_system(fmus, algorithm, c=1.0, k=3.0, stop=1.0):
    return system_from_dict({
        "stop_time": stop, "step": H, "algorithm": algorithm,
        "instances": {"i1": {"fmu": str(fmus["integrator"])},
                      "g": {"fmu": str(fmus["gain"]), "parameters": {"k": k}},
                      "i2": {"fmu": str(fmus["integrator"])}},
        "connections": [{"from": "i1.y", "to": "g.u"}, {"from": "g.y", "to": "i2.u"}],
        "sources": [{"kind": "constant", "value": c, "targets": {"i1.u": 0}}],
    })


def test_chain_gauss_seidel_closed_form(fmus, tmp_path):
    c, k = 1.5, 3.0
    run_system(chain_system(fmus, "gauss-seidel", c, k), tmp_path)
    header, d = read_csv(tmp_path / "results.csv")
    assert header == ["time", "i1.u", "i1.y", "g.u", "g.y", "i2.u", "i2.y"]
    n = np.arange(11)
    x1 = n * H * c                                   # x1(t_k)
    gu = np.minimum(n + 1, 10) * H * c               # GS: g sees i1's post-step value
    i2y = k * H * H * c * n * (n + 1) / 2            # sum_{j<k} k*x1_{j+1}*h
    np.testing.assert_allclose(d["i1.u"], c, atol=1e-12)
    np.testing.assert_allclose(d["i1.y"], x1, atol=1e-12)
    np.testing.assert_allclose(d["g.u"], gu, atol=1e-12)
    np.testing.assert_allclose(d["g.y"], k * gu, atol=1e-12)
    np.testing.assert_allclose(d["i2.u"], k * gu, atol=1e-12)
    np.testing.assert_allclose(d["i2.y"], i2y, atol=1e-12)


def test_chain_jacobi_closed_form(fmus, tmp_path):
    c, k = 1.5, 3.0
    run_system(chain_system(fmus, "jacobi", c, k), tmp_path)
    _, d = read_csv(tmp_path / "results.csv")
    n = np.arange(11)
    x1 = n * H * c
    i2u = k * np.maximum(n - 1, 0) * H * c           # g's output after step k-1
    i2y = k * H * H * c * np.maximum(n - 1, 0) * np.maximum(n - 2, 0) / 2 * (n >= 2)
    np.testing.assert_allclose(d["i1.y"], x1, atol=1e-12)
    np.testing.assert_allclose(d["g.u"], x1, atol=1e-12)       # one step behind GS
    # g feeds i2 through a feedthrough output: recorded as i2 got it, g's output after step k-1
    np.testing.assert_allclose(d["g.y"], i2u, atol=1e-12)
    np.testing.assert_allclose(d["i2.u"], i2u, atol=1e-12)
    np.testing.assert_allclose(d["i2.y"], i2y, atol=1e-12)


def feedback_system(fmus, algorithm, a=0.5, x0=1.0):
    return system_from_dict({
        "stop_time": 1.0, "step": H, "algorithm": algorithm,
        "instances": {"i": {"fmu": str(fmus["integrator"]), "parameters": {"x0": x0}},
                      "g": {"fmu": str(fmus["gain"]), "parameters": {"k": -a}}},
        "connections": [["i.y", "g.u"], ["g.y", "i.u"]],
    })


def test_feedback_gauss_seidel_is_explicit_euler(fmus, tmp_path):
    a, x0 = 0.5, 2.0
    s = feedback_system(fmus, "gauss-seidel", a, x0)
    assert derive_order(s, load_models(s)) == ["g", "i"]   # i.y has no feedthrough
    run_system(s, tmp_path)
    _, d = read_csv(tmp_path / "results.csv")
    x = x0 * (1 - a * H) ** np.arange(11)
    np.testing.assert_allclose(d["i.y"], x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d["g.u"], x, atol=1e-12)
    np.testing.assert_allclose(d["i.u"], -a * x, atol=1e-12)


def test_feedback_jacobi_recurrence(fmus, tmp_path):
    a, x0 = 0.5, 2.0
    run_system(feedback_system(fmus, "jacobi", a, x0), tmp_path)
    _, d = read_csv(tmp_path / "results.csv")
    # i.u_k = g.y after step k-1 = -a x_{k-1}; after initialisation g.y = -a x0
    x = [x0]
    u = []
    for k in range(11):
        u.append(-a * (x[k - 1] if k >= 1 else x0))
        x.append(x[k] + H * u[k])
    np.testing.assert_allclose(d["i.y"], x[:11], atol=1e-12)
    np.testing.assert_allclose(d["i.u"], u, atol=1e-12)
    assert not np.allclose(d["i.y"], x0 * (1 - a * H) ** np.arange(11))   # differs from GS


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_delay_row_semantics(fmus, tmp_path, algorithm):
    """Row k holds non-feedthrough outputs at t_k: the delay's y_k = u_{k-1}."""
    s = system_from_dict({
        "stop_time": 1.0, "step": H, "algorithm": algorithm,
        "instances": {"g": {"fmu": str(fmus["gain"]), "parameters": {"k": 2.0}},
                      "d": {"fmu": str(fmus["delay"]), "parameters": {"y0": 7.0}}},
        "connections": [["d.y", "g.u"]],
        "sources": [{"kind": "sine", "amplitude": 1.0, "frequency": 0.5, "targets": {"d.u": 0}}],
    })
    run_system(s, tmp_path)
    header, d = read_csv(tmp_path / "results.csv")
    assert header == ["time", "g.u", "g.y", "d.u", "d.y"]        # declaration order
    t = np.arange(11) * H
    src = np.sin(np.pi * t)
    np.testing.assert_allclose(d["d.u"], src, atol=1e-12)
    expected_y = np.concatenate([[7.0], src[:-1]])
    np.testing.assert_allclose(d["d.y"], expected_y, atol=1e-12)
    np.testing.assert_allclose(d["g.u"], expected_y, atol=1e-12)
    np.testing.assert_allclose(d["g.y"], 2 * expected_y, atol=1e-12)


def test_time_grid_from_integer_steps(fmus, tmp_path):
    run_system(chain_system(fmus, "gauss-seidel"), tmp_path)
    lines = (tmp_path / "results.csv").read_text().splitlines()
    assert len(lines) == 1 + 11
    times = np.array([float(l.split(",")[0]) for l in lines[1:]])
    assert np.array_equal(times, 0.0 + np.arange(11) * 0.1)    # bitwise: k*h, not summed
    acc = [0.0]
    for _ in range(10):
        acc.append(acc[-1] + 0.1)
    assert not np.array_equal(times, acc)                       # accumulation would differ


def test_nonzero_start_time(fmus, tmp_path):
    s = chain_system(fmus, "jacobi")
    s.start_time, s.stop_time = 0.3, 1.0
    r = run_system(s.validate(), tmp_path)
    assert r.steps == 7
    _, d = read_csv(tmp_path / "results.csv")
    assert np.array_equal(d["time"], 0.3 + np.arange(8) * 0.1)


def test_csv_is_repr_exact(fmus, tmp_path):
    run_system(chain_system(fmus, "gauss-seidel", c=1 / 3), tmp_path)
    rows = (tmp_path / "results.csv").read_text().splitlines()[1:]
    i1y = [float(r.split(",")[2]) for r in rows]
    # the integrator adds u*h exactly as Python does
    x = 0.0
    for k in range(11):
        assert i1y[k] == x
        x = x + (1 / 3) * 0.1


def test_explicit_order_is_honoured(fmus, tmp_path):
    s = chain_system(fmus, "gauss-seidel")
    s.order = ["i2", "g", "i1"]
    run_system(s.validate(), tmp_path)
    _, d = read_csv(tmp_path / "results.csv")
    # reverse order: everyone sees the previous step's values, like Jacobi
    n = np.arange(11)
    np.testing.assert_allclose(d["g.u"], n * H, atol=1e-12)


def test_order_cycle_falls_back_to_declaration(fmus):
    s = system_from_dict({
        "stop_time": 1.0, "step": H,
        "instances": {"b": {"fmu": str(fmus["gain"])}, "a": {"fmu": str(fmus["gain"])}},
        "connections": [["a.y", "b.u"], ["b.y", "a.u"]],
    })
    assert derive_order(s, load_models(s)) == ["b", "a"]


def test_feedthrough_read_from_model_structure(fmus):
    assert ModelInfo.read(fmus["gain"]).feedthrough == {"y": True}
    assert ModelInfo.read(fmus["integrator"]).feedthrough == {"y": False}


def test_progress_and_result(fmus, tmp_path):
    calls = []
    t0 = time.perf_counter()
    r = run_system(chain_system(fmus, "gauss-seidel"), tmp_path, progress=lambda k, n, t: calls.append((k, n)))
    elapsed = time.perf_counter() - t0
    assert r.status == "ok" and r.steps == 10
    # the loop alone: measured, and less than the whole run (which also loads the FMUs and writes files)
    assert 0.0 < r.wall_time_s < elapsed and r.metrics["wall_time_s"] == r.wall_time_s
    assert calls[-1] == (10, 10) and calls[0] == (0, 10)
    assert {"status", "wall_time_s", "steps", "step", "stop_time", "algorithm", "fmus"} <= set(r.metrics)
    assert (tmp_path / "system.json").exists() and (tmp_path / "metrics.json").exists()
