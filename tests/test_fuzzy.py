"""Fuzzy basis functions (paper eq. 1-4): normalisation, smoothness, a worked example."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fmu_sources.servo.fuzzy import GaussianGrid, fuzzy_output, gaussian, is_symmetric, uniform_partition

GRID = GaussianGrid.uniform([(-0.4, 0.4), (-1.0, 1.0)], [7, 5], 0.8)


def test_worked_example_matches_eq4():
    """Two inputs, 2 x 2 rules, centres +-1, width 1, at x = (0.5, -1): by hand."""
    g = GaussianGrid((np.array([-1.0, 1.0]), np.array([-1.0, 1.0])), (1.0, 1.0))
    mu1 = [math.exp(-0.5 * 1.5 ** 2), math.exp(-0.5 * 0.5 ** 2)]   # memberships of x1 = 0.5
    mu2 = [1.0, math.exp(-0.5 * 2.0 ** 2)]                         # memberships of x2 = -1
    products = [mu1[0] * mu2[0], mu1[0] * mu2[1], mu1[1] * mu2[0], mu1[1] * mu2[1]]
    expected = np.array(products) / sum(products)                  # eq. 4, rules in C order
    np.testing.assert_allclose(g((0.5, -1.0)), expected, rtol=1e-13)
    assert fuzzy_output([1.0, 2.0, 3.0, 4.0], g((0.5, -1.0))) == pytest.approx(float(np.dot([1, 2, 3, 4], expected)))


@settings(max_examples=200, deadline=None)
@given(st.floats(-5, 5), st.floats(-50, 50))
def test_basis_positive_and_sums_to_one(x1, x2):
    xi = GRID((x1, x2))
    assert xi.shape == (35,)
    assert np.all(xi >= 0.0)
    assert xi.sum() == pytest.approx(1.0, abs=1e-12)


def test_far_outside_is_the_edge_rule():
    xi = GRID((1e3, -1e3))
    assert xi.sum() == pytest.approx(1.0)
    # last omega membership, first zeta membership
    assert xi[6 * 5 + 0] == pytest.approx(1.0)


def test_smooth_and_bounded_derivative():
    """xi is smooth: second differences along a fine line are O(dx^2), no jumps."""
    xs = np.linspace(-0.6, 0.6, 2001)
    values = np.array([GRID((x, 0.3)) for x in xs])
    d1 = np.diff(values, axis=0)
    d2 = np.diff(values, n=2, axis=0)
    dx = xs[1] - xs[0]
    assert np.max(np.abs(d1)) < 30.0 * dx      # |dxi/dx| bounded (~ 1/width)
    assert np.max(np.abs(d2)) < 2e3 * dx ** 2  # second derivative bounded


def test_partition_and_symmetry():
    c, w = uniform_partition(-0.06, 0.06, 9, 0.8)
    np.testing.assert_allclose(c, np.linspace(-0.06, 0.06, 9))
    assert w == pytest.approx(0.8 * 0.015)
    c1, w1 = uniform_partition(-1, 1, 1, 0.8)
    assert c1.tolist() == [0.0] and w1 == 2.0
    assert is_symmetric(GRID)
    x = (0.13, -0.4)
    np.testing.assert_allclose(GRID((-x[0], -x[1])), GRID(x)[GRID.mirror_index()], rtol=1e-12)
    odd = GRID.odd_part(GRID(x))
    np.testing.assert_allclose(odd, -GRID.odd_part(GRID((-x[0], -x[1]))), atol=1e-15)
    with pytest.raises(ValueError):
        uniform_partition(0, 1, 0, 0.5)


def test_gaussian():
    assert gaussian(0.3, 0.3, 0.1) == 1.0
    assert gaussian(0.4, 0.3, 0.1) == pytest.approx(math.exp(-0.5))
