"""The Sensor FMU's measurement model (fmu_sources/servo/sensor_model.py), in-process.

Expectations come from the published SplitMix64 sequence, an independent transcription of
the generator (a stateful generator, as in Vigna's reference code), Box-Muller written out,
and hand-computed encoder readings; the Sensor FMU tests check the same model end to end.
"""
from __future__ import annotations

import math
import statistics

import pytest

from fmu_sources.servo import sensor_model as sm

MASK = 2 ** 64 - 1
GOLDEN = 0x9E3779B97F4A7C15


def splitmix_sequence(seed: int, count: int) -> list:
    """Vigna's splitmix64 ``next()`` called ``count`` times from state ``seed``."""
    out, state = [], seed
    for _ in range(count):
        state = (state + GOLDEN) % 2 ** 64
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) % 2 ** 64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) % 2 ** 64
        out.append(z ^ (z >> 31))
    return out


def test_splitmix64_is_the_published_sequence():
    # the first outputs of splitmix64 seeded with 0 (reference values of the algorithm)
    assert splitmix_sequence(0, 3) == [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F]
    # sm._splitmix64(x) is one call of next() from state x
    assert [sm._splitmix64(0), sm._splitmix64(GOLDEN), sm._splitmix64(2 * GOLDEN % 2 ** 64)] == \
        [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F]
    for x in (1, 12345, MASK, MASK - GOLDEN + 1, 2 ** 63, 0xDEADBEEF << 20):
        assert sm._splitmix64(x) == splitmix_sequence(x, 1)[0]
        assert 0 <= sm._splitmix64(x) <= MASK


def independent_uniform(seed: int, n: int, stream: int) -> float:
    key = splitmix_sequence(seed % 2 ** 64, 1)[0]
    h = splitmix_sequence((key ^ (2 * n + stream)) % 2 ** 64, 1)[0]
    return (h // 2 ** 11 + 0.5) * 2.0 ** -53


@pytest.mark.parametrize("seed, n", [(0, 0), (0, 1), (1, 0), (7, 12), (2 ** 40 + 3, 999), (-5, 3), (2 ** 64 + 9, 4)])
def test_uniform_and_gaussian_by_hand(seed, n):
    u0, u1 = independent_uniform(seed, n, 0), independent_uniform(seed, n, 1)
    assert sm.uniform(seed, n) == u0 and sm.uniform(seed, n, 0) == u0 and sm.uniform(seed, n, 1) == u1
    assert 0.0 < u0 < 1.0 and 0.0 < u1 < 1.0 and u0 != u1
    assert sm.gaussian(seed, n) == pytest.approx(math.sqrt(-2.0 * math.log(u0)) * math.cos(2 * math.pi * u1),
                                                 rel=1e-14, abs=1e-15)


def test_uniform_streams_interleave_and_seeds_wrap():
    # sample n of stream 2 is sample n + 1 of stream 0 (the key is 2 n + stream)
    assert sm.uniform(3, 4, 2) == sm.uniform(3, 5, 0)
    assert sm.uniform(3, 4, 3) == sm.uniform(3, 5, 1)
    # the seed is taken modulo 2^64, floats are truncated to integers
    assert sm.uniform(-1, 2) == sm.uniform(MASK, 2)
    assert sm.uniform(5.7, 2.2) == sm.uniform(5, 2)


def test_gaussian_stream_is_standard_normal():
    x = [sm.gaussian(11, n) for n in range(20000)]
    assert abs(statistics.fmean(x)) < 4 / math.sqrt(len(x))
    assert statistics.pstdev(x) == pytest.approx(1.0, abs=0.03)
    assert len(set(x)) == len(x)
    # a different seed is a different stream
    assert [sm.gaussian(12, n) for n in range(5)] != x[:5]


def test_quantize_by_hand():
    q = math.pi / 2                      # 4 counts per revolution
    assert sm.quantize(0.7, 4) == 0.0
    assert sm.quantize(0.8, 4) == q
    assert sm.quantize(-0.8, 4) == -q
    assert sm.quantize(2.0, 4.0) == q
    assert sm.quantize(2.4, 4.0) == 2 * q
    assert sm.quantize(1.0, 2 * math.pi / 0.25) == pytest.approx(1.0, abs=1e-15)   # 0.25 rad steps: 4 * 0.25
    assert sm.quantize(1.13, 2 * math.pi / 0.25) == pytest.approx(1.25, abs=1e-15)
    assert sm.quantize(1.12, 2 * math.pi / 0.25) == pytest.approx(1.0, abs=1e-15)
    # one count per revolution (or half a count): steps of 2 pi (4 pi)
    assert sm.quantize(4.0, 1.0) == 2 * math.pi and sm.quantize(3.0, 1.0) == 0.0
    assert sm.quantize(7.0, 0.5) == 4 * math.pi
    # 0 (or less) counts: exact, as a float
    for counts in (0.0, -1.0):
        r = sm.quantize(1, counts)
        assert r == 1.0 and type(r) is float
    assert sm.quantize(0.123456789, 0.0) == 0.123456789


def test_measure_by_hand():
    assert sm.measure(0.8, 0.3, 5, 4.0, 0.0, 1) == (math.pi / 2, 0.3)
    r = sm.measure(0.8, 2, 5, 0.0, 0.0, 1)
    assert r == (0.8, 2.0) and type(r[1]) is float
    theta, om = sm.measure(0.8, 0.3, 5, 0.0, 0.25, 9)
    assert theta == 0.8
    assert om == 0.3 + 0.25 * sm.gaussian(9, 5)
    assert om != 0.3 and om != sm.measure(0.8, 0.3, 6, 0.0, 0.25, 9)[1]
    assert sm.measure(0.8, 0.3, 5, 0.0, 0.25, 10)[1] == 0.3 + 0.25 * sm.gaussian(10, 5)


def test_initial_state_output_and_advance():
    assert sm.initial_state() == {"n": 0, "prev": [0.0, 0.0], "has_prev": 0}
    args = (4.0, 0.5, 3)                 # counts, noise_std, seed
    s0 = sm.initial_state()
    now0 = sm.measure(0.8, 1.0, 0, *args)
    # delay 0: the measurement now; delay 1 at the first sample: also the current one
    assert sm.output(s0, 0.8, 1.0, *args, 0) == now0
    assert sm.output(s0, 0.8, 1.0, *args, 1) == now0
    s1 = sm.advance(s0, 0.8, 1.0, *args)
    assert s1 == {"n": 1, "prev": [now0[0], now0[1]], "has_prev": 1}
    assert s0 == sm.initial_state()      # not modified
    now1 = sm.measure(2.4, -1.0, 1, *args)
    assert now1 != now0
    assert sm.output(s1, 2.4, -1.0, *args, 0) == now1
    assert sm.output(s1, 2.4, -1.0, *args, 1) == now0      # the previous sample's measurement
    assert sm.output(s1, 2.4, -1.0, *args, 2) == now0
    s2 = sm.advance(s1, 2.4, -1.0, *args)
    assert s2 == {"n": 2, "prev": [now1[0], now1[1]], "has_prev": 1}
    # a restored state (JSON: n may come back as a float) counts on as an int
    s3 = sm.advance({"n": 2.0, "prev": [0.0, 0.0], "has_prev": 1}, 0.0, 0.0, *args)
    assert s3["n"] == 3 and type(s3["n"]) is int
