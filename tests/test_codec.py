"""Tests of baselines.codec: the shared key, bit packing and the two codecs' error laws (DESIGN §5)."""

import functools
import math

import numpy as np
import pytest
import torch
from conftest import P01, P10, binomial_tolerance, flip_bits
from scipy import stats

from baselines.codec import (
    DitheredQuantizer,
    RotationCodec,
    bits_per_symbol,
    bits_to_symbols,
    inverse_permutation,
    saturate_symbols,
    symbols_to_bits,
)
from baselines.key import SharedKey

ALPHA = 1e-3




def p_correct(symbol: int, num_bits: int, p01: float = P01, p10: float = P10) -> float:
    """Exact probability that a symbol crosses the asymmetric bit-flip channel unchanged."""
    ones = bin(symbol).count("1")
    return (1 - p10) ** ones * (1 - p01) ** (num_bits - ones)


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    return np.remainder(angle + np.pi, 2 * np.pi) - np.pi


def eq2_cdf(x: np.ndarray, error_rate: float, delta: float) -> np.ndarray:
    """CDF of paper eq. 2: mass 1-Pe uniform on ±δ/2, mass Pe uniform on the rest of the circle [-π, π)."""
    rest = 2 * np.pi - delta
    inside = np.clip((x + delta / 2) / delta, 0, 1)
    outside = (np.clip(x, -np.pi, -delta / 2) + np.pi) / rest + (np.clip(x, delta / 2, np.pi) - delta / 2) / rest
    return (1 - error_rate) * inside + error_rate * outside


def unit_vectors(angle: torch.Tensor) -> torch.Tensor:
    return torch.stack((torch.cos(angle), torch.sin(angle)), dim=-1)


# --------------------------------------------------------------------------------------------------- bits


def test_bits_per_symbol_and_paper_message_size():
    assert [bits_per_symbol(m) for m in (2, 3, 4, 8, 10, 16, 17, 256)] == [1, 2, 2, 3, 4, 4, 5, 8]
    assert 10 * bits_per_symbol(16) == 40
    with pytest.raises(ValueError, match="levels"):
        bits_per_symbol(1)


def test_symbols_bits_round_trip_msb_first():
    assert symbols_to_bits(np.array([[1, 8, 15]]), 4).astype(int).tolist() == [[0, 0, 0, 1, 1, 0, 0, 0, 1, 1, 1, 1]]
    symbols = np.random.default_rng(0).integers(0, 16, size=(5, 3, 10))
    bits = symbols_to_bits(torch.from_numpy(symbols), 4)
    assert bits.shape == (5, 3, 40) and bits.dtype == np.bool_
    np.testing.assert_array_equal(bits_to_symbols(bits, 4, 10), symbols)


def test_bits_reject_bad_input():
    with pytest.raises(ValueError, match="symbols must be in"):
        symbols_to_bits(np.array([16]), 4)
    with pytest.raises(ValueError, match="symbols must be in"):
        symbols_to_bits(np.array([-1]), 4)
    with pytest.raises(TypeError, match="integers"):
        symbols_to_bits(np.array([0.5]), 4)
    with pytest.raises(ValueError, match="last axis"):
        bits_to_symbols(np.zeros(39, dtype=bool), 4, 10)
    with pytest.raises(ValueError, match="0 or 1"):
        bits_to_symbols(np.array([0, 2]), 1, 2)


# --------------------------------------------------------------------------------------------------- noise-free


def test_dithered_quantizer_rejects_bad_levels_and_inputs():
    with pytest.raises(ValueError, match="levels"):
        DitheredQuantizer(1)
    with pytest.raises(TypeError, match="levels"):
        DitheredQuantizer(4.0)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        DitheredQuantizer(16).encode(torch.tensor([1.2]), torch.zeros(1))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        DitheredQuantizer(16).encode(torch.tensor([float("nan")]), torch.zeros(1))


def dithered_round_trip(z: torch.Tensor, levels: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Encode then decode z (N, L) over a noise-free channel; return (symbols, ẑ − z)."""
    quantizer = DitheredQuantizer(levels)
    num_worlds, num_elements = z.shape
    eps = SharedKey(seed).dither(np.arange(num_worlds), np.zeros(num_worlds, int), 1, num_elements, quantizer.delta)
    symbols = quantizer.encode(z, eps[:, 0])
    return symbols, quantizer.decode(symbols, eps[:, 0]) - z


def test_noise_free_error_is_uniform_and_uncorrelated_with_z():
    levels = 16
    delta = 1 / (levels - 1)
    z = torch.from_numpy(np.random.default_rng(1).random((5000, 10))).float()
    symbols, error = dithered_round_trip(z, levels, seed=21)
    assert int(symbols.min()) >= 0 and int(symbols.max()) <= levels - 1
    error, z = error.numpy().astype(np.float64).ravel(), z.numpy().astype(np.float64).ravel()
    assert np.abs(error).max() <= delta / 2 + 1e-6
    assert stats.kstest(error, stats.uniform(loc=-delta / 2, scale=delta).cdf).pvalue > ALPHA
    assert abs(np.corrcoef(error, z)[0, 1]) < 5 / math.sqrt(error.size)


@pytest.mark.parametrize("value", [0.0, 0.2, 0.37, 1.0])
def test_noise_free_error_law_is_the_same_at_every_z(value):
    levels = 16
    delta = 1 / (levels - 1)
    _, error = dithered_round_trip(torch.full((4000, 5), value), levels, seed=22)
    error = error.numpy().astype(np.float64).ravel()
    assert stats.kstest(error, stats.uniform(loc=-delta / 2, scale=delta).cdf).pvalue > ALPHA


def test_dithered_quantizer_saturates_unused_codes_explicitly():
    quantizer = DitheredQuantizer(10)
    decoded = quantizer.decode(torch.tensor([9, 10, 15]), torch.zeros(3))
    assert decoded.tolist() == [1.0, 1.0, 1.0]
    assert saturate_symbols(torch.tensor([0, 9, 10, 15]), 10).tolist() == [0, 9, 9, 9]
    with pytest.raises(ValueError, match="received codes"):
        quantizer.decode(torch.tensor([16]), torch.zeros(1))
    with pytest.raises(ValueError, match="received codes"):
        quantizer.decode(torch.tensor([-1]), torch.zeros(1))


def test_noise_free_codec_errors_depend_on_z_over_a_noisy_channel():
    quantizer = DitheredQuantizer(16)
    rng = np.random.default_rng(2)
    means = {}
    for value in (0.0, 1.0):
        z = torch.full((4000, 5), value)
        eps = SharedKey(23).dither(np.arange(4000), np.zeros(4000, int), 1, 5, quantizer.delta)[:, 0]
        bits = flip_bits(symbols_to_bits(quantizer.encode(z, eps), 4), rng)
        error = (quantizer.decode(torch.from_numpy(bits_to_symbols(bits, 4, 5)), eps) - z).numpy().ravel()
        means[value] = (error.mean(), error.std() / math.sqrt(error.size))
    assert means[0.0][0] > 5 * means[0.0][1]
    assert means[1.0][0] < -5 * means[1.0][1]


# --------------------------------------------------------------------------------------------------- rotation codec


def test_rotation_codec_rejects_bad_levels_and_arguments():
    for levels in (1, 3, 6, 12):
        with pytest.raises(ValueError, match="levels"):
            RotationCodec(levels)
    assert [RotationCodec(m).bits_per_symbol for m in (2, 4, 16)] == [1, 2, 4]
    z, eps = torch.tensor([[1.0, 0.0]]), torch.zeros(1)
    with pytest.raises(ValueError, match="perm"):
        RotationCodec(4).encode(z, eps)
    with pytest.raises(ValueError, match="perm"):
        RotationCodec(4, encrypt=False).encode(z, eps, torch.tensor([[0, 1, 2, 3]]))
    with pytest.raises(ValueError, match="received symbols"):
        RotationCodec(4, encrypt=False).decode(torch.tensor([4]), eps)
    with pytest.raises(ValueError, match=r"\(\.\.\., L, 2\)"):
        RotationCodec(4).quantize(torch.zeros(3), eps)


def test_rotation_noise_free_error_is_uniform_and_independent_of_angle():
    levels, num_worlds, num_elements = 16, 4000, 5
    key = SharedKey(31)
    codec = RotationCodec(levels)
    angle = torch.from_numpy(np.random.default_rng(3).uniform(-np.pi, np.pi, (num_worlds, 1, num_elements)))
    z = unit_vectors(angle).float()
    episodes, steps = np.arange(num_worlds), np.zeros(num_worlds, int)
    eps = key.dither(episodes, steps, 1, num_elements, codec.delta)
    perm = key.permutation(episodes, steps, 1, num_elements, levels)
    decoded = codec.decode(codec.encode(z, eps, perm), eps, perm)
    torch.testing.assert_close(decoded.norm(dim=-1), torch.ones(num_worlds, 1, num_elements))
    error = wrap_angle(np.arctan2(decoded[..., 1], decoded[..., 0]).numpy() - angle.numpy()).ravel()
    assert stats.kstest(error, stats.uniform(loc=-codec.delta / 2, scale=codec.delta).cdf).pvalue > ALPHA
    assert abs(np.corrcoef(error, angle.numpy().ravel())[0, 1]) < 5 / math.sqrt(error.size)


@pytest.fixture(scope="module")
def bit_flip_runs():
    """Send 200 000 random angles (16 levels, 4 bits) through BitFlip(0.1, 0.05), with and without encryption."""
    levels, num_worlds, num_elements = 16, 20000, 10
    key = SharedKey(2024)
    episodes, steps = np.arange(num_worlds), np.full(num_worlds, 9)
    eps = key.dither(episodes, steps, 1, num_elements, 2 * np.pi / levels)
    perm = key.permutation(episodes, steps, 1, num_elements, levels)
    rng = np.random.default_rng(4)
    angle = torch.from_numpy(rng.uniform(-np.pi, np.pi, (num_worlds, 1, num_elements)))
    z = unit_vectors(angle).float()
    runs = {}
    for encrypt in (True, False):
        codec = RotationCodec(levels, encrypt=encrypt)
        used_perm = perm if encrypt else None
        bits = flip_bits(symbols_to_bits(codec.encode(z, eps, used_perm), 4), rng)
        received = torch.from_numpy(bits_to_symbols(bits, 4, num_elements))
        decrypted = torch.gather(inverse_permutation(perm), -1, received[..., None])[..., 0] if encrypt else received
        decoded = codec.decode(received, eps, used_perm)
        error = wrap_angle(np.arctan2(decoded[..., 1], decoded[..., 0]).numpy() - angle.numpy())
        runs[encrypt] = {
            "sent": codec.quantize(z, eps).numpy().ravel(),
            "decrypted": decrypted.numpy().ravel(),
            "error": error.ravel(),
            "delta": codec.delta,
        }
    return runs


def test_encrypted_symbol_error_rate_is_the_same_for_every_symbol(bit_flip_runs):
    run = bit_flip_runs[True]
    expected = 1 - np.mean([p_correct(s, 4) for s in range(16)])
    assert expected == pytest.approx(1 - 0.925**4) and expected == pytest.approx(0.268, abs=5e-4)
    for symbol in range(16):
        wrong = run["decrypted"][run["sent"] == symbol] != symbol
        assert abs(wrong.mean() - expected) < binomial_tolerance(expected, wrong.size), symbol


def test_unencrypted_symbol_error_rate_depends_on_the_symbol(bit_flip_runs):
    run = bit_flip_runs[False]
    expected = np.array([1 - p_correct(s, 4) for s in range(16)])
    assert expected.min() == pytest.approx(0.1855, abs=1e-4) and expected.max() == pytest.approx(0.3439, abs=1e-4)
    for symbol in range(16):
        wrong = run["decrypted"][run["sent"] == symbol] != symbol
        assert abs(wrong.mean() - expected[symbol]) < binomial_tolerance(expected[symbol], wrong.size), symbol


def test_encrypted_error_angle_follows_eq2_for_every_symbol(bit_flip_runs):
    run = bit_flip_runs[True]
    error_rate = 1 - 0.925**4
    law = functools.partial(eq2_cdf, error_rate=error_rate, delta=run["delta"])
    assert stats.kstest(run["error"], law).pvalue > ALPHA
    for symbol in (0, 15):
        assert stats.kstest(run["error"][run["sent"] == symbol], law).pvalue > ALPHA
    wrong = run["decrypted"] != run["sent"]
    offsets = np.remainder(run["decrypted"][wrong] - run["sent"][wrong], 16)
    assert stats.chisquare(np.bincount(offsets, minlength=16)[1:]).pvalue > ALPHA


def test_unencrypted_error_angle_violates_eq2(bit_flip_runs):
    run = bit_flip_runs[False]
    errors_of_zero = run["error"][run["sent"] == 0]
    law = functools.partial(eq2_cdf, error_rate=1 - p_correct(0, 4), delta=run["delta"])
    assert stats.kstest(errors_of_zero, law).pvalue < ALPHA
