"""Fuzzy basis functions (paper eq. 1-4): normalisation, smoothness, a worked example."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fmu_sources.servo.fuzzy import (GaussianGrid, fuzzy_output, gaussian, is_symmetric, normalised_memberships,
                                     uniform_partition)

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


def _hand_basis(centres, widths, x):
    """Eq. 4 written out: products of exp(-(x - c)^2 / (2 w^2)) over every rule, normalised."""
    import itertools
    products = []
    for rule in itertools.product(*[range(len(c)) for c in centres]):
        m = 1.0
        for i, k in enumerate(rule):
            m *= math.exp(-((x[i] - centres[i][k]) ** 2) / (2.0 * widths[i] ** 2))
        products.append(m)
    total = sum(products)
    if not all(v > 1e-250 for v in products):
        return None  # the plain formula underflows (the product computes it in the log domain)
    return [v / total for v in products]


def test_fast_basis_worked_example_by_hand():
    """basis() (the controller's fast path) on the 2 x 2 worked example: the same numbers as eq. 4."""
    g = GaussianGrid((np.array([-1.0, 1.0]), np.array([-1.0, 1.0])), (1.0, 1.0))
    mu1 = [math.exp(-0.5 * 1.5 ** 2), math.exp(-0.5 * 0.5 ** 2)]
    mu2 = [1.0, math.exp(-0.5 * 2.0 ** 2)]
    products = [mu1[0] * mu2[0], mu1[0] * mu2[1], mu1[1] * mu2[0], mu1[1] * mu2[1]]
    np.testing.assert_allclose(g.basis((0.5, -1.0)), np.array(products) / sum(products), rtol=1e-13)
    # one input, width 0.5, centres 0 and 1 at x = 0.25: weights e^{-1/8} / (e^{-1/8} + e^{-9/8})
    g1 = GaussianGrid((np.array([0.0, 1.0]),), (0.5,))
    w0 = 1.0 / (1.0 + math.exp(-1.0))
    assert g1.basis((0.25,)) == pytest.approx([w0, 1.0 - w0], rel=1e-14)
    assert g1((0.25,)) == pytest.approx([w0, 1.0 - w0], rel=1e-14)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(1, 5), min_size=1, max_size=3), st.floats(0.05, 3.0),
       st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3), st.floats(0.2, 2.0))
def test_fast_basis_equals_call_and_hand_formula(counts, span, x, overlap):
    """basis() == __call__() to a few ulp, and both == the hand-written eq. 4, on random grids."""
    spans = [(-span * (i + 1), span * (0.5 + i)) for i in range(len(counts))]
    g = GaussianGrid.uniform(spans, counts, overlap)
    x = x[:len(counts)]
    fast = g.basis(x)
    assert isinstance(fast, list) and len(fast) == g.size
    np.testing.assert_allclose(fast, g(x), rtol=1e-12, atol=1e-300)
    hand = _hand_basis(g.centres, g.widths, x)
    if hand is not None:
        np.testing.assert_allclose(fast, hand, rtol=1e-9)


def test_fast_basis_far_outside_and_wrong_length():
    xi = GRID.basis((1e3, -1e3))
    assert xi[6 * 5 + 0] == pytest.approx(1.0) and sum(xi) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="expected 2 inputs, got 1"):
        GRID.basis((0.1,))
    with pytest.raises(ValueError, match="expected 2 inputs, got 3"):
        GRID((0.1, 0.2, 0.3))


def test_normalised_memberships_by_hand():
    c = np.array([-1.0, 0.0, 2.0])
    mu = [math.exp(-((0.5 - ci) ** 2) / (2 * 0.7 ** 2)) for ci in c]
    np.testing.assert_allclose(normalised_memberships(0.5, c, 0.7), np.array(mu) / sum(mu), rtol=1e-14)


def test_odd_list_equals_odd_part_and_mirror():
    x = (0.21, 0.66)
    xi = GRID(x)
    np.testing.assert_allclose(GRID.odd_list(GRID.basis(x)), GRID.odd_part(xi), rtol=1e-12, atol=1e-17)
    np.testing.assert_array_equal(GRID.mirror_index(), np.arange(35)[::-1])
    # rule l at centre (c_w, c_z) mirrors to the rule at (-c_w, -c_z): check one by hand
    # rule (k_w=1, k_z=4) -> index 1*5+4 = 9; mirrored (5, 0) -> 25
    assert GRID.mirror_index()[9] == 25
    odd = GRID.odd_list([float(i) for i in range(4)])
    assert odd == [-1.5, -0.5, 0.5, 1.5]


def test_shape_size_and_symmetry_check():
    assert GRID.shape == (7, 5) and GRID.size == 35
    assert not is_symmetric(GaussianGrid.uniform([(-0.4, 0.5)], [3], 0.8))
    with pytest.raises(ValueError):
        uniform_partition(1.0, 1.0, 3, 0.5)
    with pytest.raises(ValueError):
        uniform_partition(0.0, 1.0, 3, 0.0)
    c, w = uniform_partition(0.0, 1.0, 5, 0.5)
    assert c.tolist() == [0.0, 0.25, 0.5, 0.75, 1.0] and w == 0.125


def test_partition_edge_cases_and_messages():
    c, w = uniform_partition(0.0, 2.0, 1, 0.8)
    assert c.tolist() == [1.0] and w == 2.0          # one membership: the middle, width = length
    with pytest.raises(ValueError, match="at least one membership, got 0"):
        uniform_partition(0.0, 1.0, 0, 0.5)
    with pytest.raises(ValueError, match=r"empty interval \[1.0, 1.0\]"):
        uniform_partition(1.0, 1.0, 3, 0.5)
    with pytest.raises(ValueError, match="overlap must be > 0, got -0.1"):
        uniform_partition(0.0, 1.0, 3, -0.1)
    # symmetry to an absolute 1e-12 by default: centres 5e-9 off near 0 are not symmetric
    tiny = GaussianGrid((np.array([-1e-9, 6e-9]),), (1.0,))
    assert not is_symmetric(tiny) and is_symmetric(tiny, tol=1e-8)
