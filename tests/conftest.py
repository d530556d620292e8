"""Helpers shared by the test files: statistical tolerances and a reference bit-flip channel written independently.

Test files import them as ``from conftest import ...`` (pytest puts this folder on ``sys.path``).
"""

from __future__ import annotations

import math

import numpy as np

from commgrid import GridVectorEnv, HiddenGoal

P01, P10 = 0.1, 0.05  # the paper's path-finding flip probabilities, 0 -> 1 and 1 -> 0


def binomial_tolerance(p: float, n: int, z: float = 5.0) -> float:
    """``z`` standard errors of a frequency of probability ``p`` over ``n`` independent trials.

    Five standard errors put a false alarm near 6e-7 for a normal approximation, so fixed-seed tests stay meaningful
    when the sample size changes.
    """
    return z * math.sqrt(p * (1 - p) / n)


def assert_frequency(count: float, n: int, p: float, z: float = 5.0) -> None:
    """Assert that ``count`` successes in ``n`` trials are within ``z`` standard errors of probability ``p``."""
    frequency = count / n
    tolerance = binomial_tolerance(p, n, z)
    assert abs(frequency - p) <= tolerance + 1e-12, f"frequency {frequency:.5f} vs {p} ± {tolerance:.5f} (n = {n})"


def flip_bits(bits: np.ndarray, rng: np.random.Generator, p01: float = P01, p10: float = P10) -> np.ndarray:
    """Asymmetric bit-flip channel, independent of the library: 0 -> 1 with probability p01, 1 -> 0 with p10."""
    draws = rng.random(bits.shape)
    return bits ^ np.where(bits, draws < p10, draws < p01)


def stepped_through_a_synchronized_truncation(**kwargs) -> GridVectorEnv:
    """A 64-world env whose final-array buffers hold all 64 worlds (every world truncates at step 3)."""
    venv = GridVectorEnv(HiddenGoal, num_envs=64, size=12, max_cycles=3, **kwargs)
    venv.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(3):
        *_, info = venv.step(rng.integers(0, 5, (64, 2)))
    assert len(info["final_index"]) == 64
    return venv


def assert_step_alike(envs: list[GridVectorEnv], steps: int = 7) -> None:
    """Step ``envs`` with the same actions (through the next synchronized truncation) and compare what they return."""
    rng = np.random.default_rng(2)
    for _ in range(steps):
        actions = rng.integers(0, 5, (64, 2))
        results = [env.step(actions) for env in envs]
        for other in results[1:]:
            np.testing.assert_array_equal(other[0], results[0][0])
            assert other[4].keys() == results[0][4].keys()
            for key in ("final_index", "final_obs", "final_state"):
                np.testing.assert_array_equal(other[4].get(key, []), results[0][4].get(key, []))
