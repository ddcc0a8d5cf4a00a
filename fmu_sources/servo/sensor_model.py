"""Measurement model of the Sensor FMU: encoder quantisation, white noise, sample delay.

Plain functions, no FMI. The noise is counter-based: the sample of index ``n`` of a
stream with seed ``seed`` is a pure function of ``(seed, n)`` (SplitMix64 hash of the
pair, two uniforms, Box-Muller), so the generator's whole state is the integer ``n``
(JSON-able, saved and restored with the FMU state) and re-reading an output any number
of times within one sample gives the same value.
"""
from __future__ import annotations

import math

_MASK = (1 << 64) - 1
TWO_PI = 2.0 * math.pi


def _splitmix64(x: int) -> int:
    x = (x + 0x9E3779B97F4A7C15) & _MASK
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK
    return x ^ (x >> 31)


def uniform(seed: int, n: int, stream: int = 0) -> float:
    """A uniform number in (0, 1) for sample ``n`` of ``stream`` with ``seed``."""
    h = _splitmix64((_splitmix64(int(seed) & _MASK) ^ (int(n) * 2 + stream)) & _MASK)
    return ((h >> 11) + 0.5) / float(1 << 53)


def gaussian(seed: int, n: int) -> float:
    """Standard normal sample ``n`` of the stream ``seed`` (Box-Muller of two uniforms)."""
    u1, u2 = uniform(seed, n, 0), uniform(seed, n, 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(TWO_PI * u2)


def quantize(theta: float, counts_per_rev: float) -> float:
    """Encoder reading of ``theta`` [rad]: nearest multiple of 2 pi / counts_per_rev (0 = exact)."""
    if counts_per_rev <= 0.0:
        return float(theta)
    q = TWO_PI / counts_per_rev
    return round(theta / q) * q


def measure(theta: float, omega: float, n: int, counts_per_rev: float, noise_std: float,
            seed: int) -> tuple:
    """(theta_measured, omega_measured) of sample ``n``: quantised angle, velocity plus
    white Gaussian noise of standard deviation ``noise_std`` [rad/s] (0 = none)."""
    om = float(omega)
    if noise_std > 0.0:
        om += noise_std * gaussian(seed, n)
    return quantize(theta, counts_per_rev), om


def initial_state() -> dict:
    """Sample counter 0, no previous measurement."""
    return {"n": 0, "prev": [0.0, 0.0], "has_prev": 0}


def output(state: dict, theta: float, omega: float, counts_per_rev: float, noise_std: float,
           seed: int, delay_samples: int) -> tuple:
    """Sensor outputs at the current sample: the measurement now (delay 0), or the
    measurement of the previous sample (delay 1; the current one at the first sample)."""
    m = measure(theta, omega, state["n"], counts_per_rev, noise_std, seed)
    if delay_samples >= 1 and state["has_prev"]:
        return tuple(state["prev"])
    return m


def advance(state: dict, theta: float, omega: float, counts_per_rev: float, noise_std: float,
            seed: int) -> dict:
    """State after the sample taken from the inputs held over the step."""
    m = measure(theta, omega, state["n"], counts_per_rev, noise_std, seed)
    return {"n": int(state["n"]) + 1, "prev": [m[0], m[1]], "has_prev": 1}
