"""Tests of baselines.key: the shared counter-based key (dither, permutations, Gumbel noise), stateless and seeded."""

import math

import numpy as np
import pytest
import torch
from conftest import binomial_tolerance
from scipy import stats

from baselines.codec import inverse_permutation
from baselines.key import SharedKey

ALPHA = 1e-3


# --------------------------------------------------------------------------------------------------- SharedKey


def test_shared_key_same_inputs_same_numbers_whatever_the_batch_shape():
    episodes, elements = np.arange(50), np.arange(7)
    batched = SharedKey(11).uniform(episodes[:, None], 3, 2, elements[None, :], stream=5)
    fresh_key = SharedKey(11)
    one_by_one = np.array([[fresh_key.uniform(e, 3, 2, element, stream=5) for element in elements] for e in episodes])
    np.testing.assert_array_equal(batched, one_by_one)


def test_shared_key_golden_values_pin_cross_process_determinism():
    key = SharedKey(12345)
    assert [int(v) for v in key.hash([0, 1, 2], 3, 1, [4, 5, 6])] == [
        0x2D32FF296CCFE07A,
        0x26C00C277FDE587A,
        0x2EE65B05A7D21817,
    ]
    assert SharedKey(0).permutation(np.array([7]), np.array([2]), 1, 1, 8).tolist() == [[[[1, 2, 6, 5, 0, 7, 3, 4]]]]


@pytest.mark.parametrize("field", ["episode", "step", "sender", "element", "stream", "index"])
def test_shared_key_every_counter_changes_the_numbers(field):
    base = {"episode": np.arange(1000), "step": 4, "sender": 1, "element": 3, "stream": 0, "index": 0}
    changed = dict(base, **{field: base[field] + 1})
    key = SharedKey(5)
    assert np.all(key.uniform(**base) != key.uniform(**changed))
    assert np.all(key.uniform(**base) != SharedKey(6).uniform(**base))


def test_shared_key_uniforms_are_uniform_and_uncorrelated_across_counters():
    key = SharedKey(99)
    grid = key.uniform(np.arange(400)[:, None, None], np.arange(5)[None, :, None], 0, np.arange(25)[None, None, :])
    samples = grid.ravel()
    assert ((samples >= 0) & (samples < 1)).all()
    assert stats.kstest(samples, "uniform").pvalue > ALPHA
    for axis in range(3):
        head = np.take(grid, np.arange(grid.shape[axis] - 1), axis=axis).ravel()
        tail = np.take(grid, np.arange(1, grid.shape[axis]), axis=axis).ravel()
        assert abs(np.corrcoef(head, tail)[0, 1]) < 5 / math.sqrt(head.size)


def test_shared_key_rejects_bad_seeds_and_counters():
    with pytest.raises(ValueError, match="seed"):
        SharedKey(-1)
    with pytest.raises(ValueError, match="seed"):
        SharedKey(1 << 64)
    with pytest.raises(TypeError, match="seed"):
        SharedKey(1.5)
    with pytest.raises(TypeError, match="episode"):
        SharedKey(0).uniform(np.array([0.5]), 0, 0, 0)
    with pytest.raises(ValueError, match="step"):
        SharedKey(0).uniform(0, -1, 0, 0)
    with pytest.raises(ValueError, match="same length"):
        SharedKey(0).dither(np.arange(3), np.arange(2), 1, 1, 0.1)
    with pytest.raises(ValueError, match="width"):
        SharedKey(0).dither(np.arange(3), np.arange(3), 1, 1, 0.0)


def test_dither_shape_range_and_uniformity():
    width = 1 / 15
    eps = SharedKey(3).dither(np.arange(2000), np.full(2000, 7), 3, 10, width)
    assert eps.shape == (2000, 3, 10) and eps.dtype == torch.float32
    values = eps.numpy().astype(np.float64).ravel()
    assert values.min() >= -width / 2 - 1e-9 and values.max() < np.float32(width / 2)
    assert stats.kstest(values, stats.uniform(loc=-width / 2, scale=width).cdf).pvalue > ALPHA


def test_permutations_are_uniform_and_inverse_undoes_them():
    num_worlds, num_senders, num_elements, levels = 2500, 2, 8, 16
    perm = SharedKey(8).permutation(np.arange(num_worlds), np.full(num_worlds, 3), num_senders, num_elements, levels)
    assert perm.shape == (num_worlds, num_senders, num_elements, levels) and perm.dtype == torch.int64
    identity = torch.arange(levels).expand_as(perm)
    assert torch.equal(perm.sort(dim=-1).values, identity)
    counts = torch.nn.functional.one_hot(perm, levels).reshape(-1, levels, levels).sum(0).numpy()
    trials = num_worlds * num_senders * num_elements
    frequency = counts / trials
    assert np.all(np.abs(frequency - 1 / levels) < binomial_tolerance(1 / levels, trials))
    inverse = inverse_permutation(perm)
    assert torch.equal(torch.gather(perm, -1, inverse), identity)
    assert torch.equal(torch.gather(inverse, -1, perm), identity)
    next_step = SharedKey(8).permutation(
        np.arange(num_worlds), np.full(num_worlds, 4), num_senders, num_elements, levels
    )
    assert (next_step == perm).all(dim=-1).float().mean() < 1e-3


def test_inverse_permutation_rejects_non_permutations():
    with pytest.raises(ValueError, match="permutations"):
        inverse_permutation(torch.tensor([0, 0, 1]))
    with pytest.raises(TypeError, match="integer"):
        inverse_permutation(torch.tensor([0.0, 1.0]))
