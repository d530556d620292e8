"""Noise models: rates against their parameters and closed forms (5 standard errors, fixed seeds), independence,
determinism, composition, reprs and input validation."""

import itertools

import numpy as np
import pytest

from wrappers.noise import (
    RECEIVED_OF_CODE,
    BitFlip,
    ChannelNoise,
    Compose,
    DistanceBitFlip,
    DrawnAhead,
    GilbertElliott,
    MessageDrop,
)

Z = 5.0


def assert_rate(observed_count, trials, p):
    """|observed rate - p| within Z binomial standard errors."""
    rate = observed_count / trials
    stderr = np.sqrt(p * (1 - p) / trials)
    assert abs(rate - p) <= Z * stderr, f"rate {rate:.5f} vs {p} (n={trials}, se={stderr:.2e})"


def assert_uncorrelated(a, b):
    """Pearson correlation of two indicator samples within Z / sqrt(n) of 0."""
    a, b = np.ravel(a).astype(float), np.ravel(b).astype(float)
    correlation = np.corrcoef(a, b)[0, 1]
    assert abs(correlation) <= Z / np.sqrt(a.size), f"correlation {correlation:.4f} (n={a.size})"


def random_bits(shape, seed=0):
    return np.random.default_rng(seed).random(shape) < 0.5


@pytest.mark.parametrize("p01, p10", [(0.1, 0.05), (0.02, 0.01), (0.3, 0.3)])
def test_bitflip_rates_by_direction(p01, p10):
    bits = random_bits((20000, 2, 1, 40))
    received = BitFlip(p01, p10)(bits, np.random.default_rng(1))
    flipped = received != bits
    assert_rate(np.count_nonzero(flipped & ~bits), np.count_nonzero(~bits), p01)
    assert_rate(np.count_nonzero(flipped & bits), np.count_nonzero(bits), p10)


def test_bitflip_symmetric_default_and_extremes():
    bits = random_bits((1000, 3, 2, 8))
    rng = np.random.default_rng(2)
    assert BitFlip(0.2).p10 == 0.2
    np.testing.assert_array_equal(BitFlip(0.0)(bits, rng), bits)
    np.testing.assert_array_equal(BitFlip(1.0)(bits, rng), ~bits)
    np.testing.assert_array_equal(BitFlip(1.0, 0.0)(bits, rng), np.ones_like(bits))
    np.testing.assert_array_equal(BitFlip(0.0, 1.0)(bits, rng), np.zeros_like(bits))


@pytest.mark.parametrize(
    "noise",
    [BitFlip(0.1, 0.05), MessageDrop(0.3), GilbertElliott(0.2, 0.3, 0.05, 0.5), DistanceBitFlip(0.1, 0.4, 1)],
    ids=repr,
)
def test_links_and_bits_are_corrupted_independently(noise):
    worlds, bits_per_message = 40000, 8
    bits = np.ones((worlds, 2, 1, bits_per_message), dtype=bool)
    rng = np.random.default_rng(3)
    noise.reset(rng, bits.shape[:-1])
    distance = np.tile([[[1], [3]]], (worlds, 1, 1))
    errors = noise(bits, rng, distance) != bits
    assert_uncorrelated(errors[:, 0, 0].sum(axis=-1), errors[:, 1, 0].sum(axis=-1))
    assert_uncorrelated(errors[:-1, 0, 0].sum(axis=-1), errors[1:, 0, 0].sum(axis=-1))
    if isinstance(noise, BitFlip):
        assert_uncorrelated(errors[:, 0, 0, 0], errors[:, 0, 0, 1])


def test_message_drop_loses_whole_messages_at_rate_p():
    bits = np.ones((50000, 2, 1, 12), dtype=bool)
    received = MessageDrop(0.3)(bits, np.random.default_rng(4))
    per_message = received.sum(axis=-1)
    assert set(np.unique(per_message)) == {0, 12}
    assert_rate(np.count_nonzero(per_message == 0), per_message.size, 0.3)
    zeros = np.zeros_like(bits)
    np.testing.assert_array_equal(MessageDrop(0.9)(zeros, np.random.default_rng(5)), zeros)


def run_chain(noise, links, steps, bits_per_message, seed):
    """Send all-ones messages for `steps` steps; return the error indicators (steps, *links, bits)."""
    rng = np.random.default_rng(seed)
    noise.reset(rng, links)
    ones = np.ones((*links, bits_per_message), dtype=bool)
    return np.stack([~noise(ones, rng) for _ in range(steps)])


def test_gilbert_elliott_bursts_match_closed_forms():
    channel = GilbertElliott(p_good_to_bad=0.05, p_bad_to_good=0.25, flip_good=0.0, flip_bad=1.0)
    assert channel.mean_burst_length == 4.0
    assert channel.stationary_bad == pytest.approx(1 / 6)
    errors = run_chain(channel, (500, 2, 1), steps=400, bits_per_message=6, seed=6)
    bad = errors.all(axis=-1)
    np.testing.assert_array_equal(bad, errors.any(axis=-1))
    assert_rate(np.count_nonzero(bad[0]), bad[0].size, channel.stationary_bad)
    leave_trials = np.count_nonzero(bad[:-1])
    leaves = np.count_nonzero(bad[:-1] & ~bad[1:])
    enter_trials = np.count_nonzero(~bad[:-1])
    assert_rate(leaves, leave_trials, channel.p_bad_to_good)
    assert_rate(np.count_nonzero(~bad[:-1] & bad[1:]), enter_trials, channel.p_good_to_bad)
    p_leave = channel.p_bad_to_good
    burst_stderr = np.sqrt(p_leave * (1 - p_leave) / leave_trials) / p_leave**2
    assert abs(leave_trials / leaves - channel.mean_burst_length) <= Z * burst_stderr


def test_gilbert_elliott_stationary_error_rate():
    channel = GilbertElliott(0.05, 0.25, flip_good=0.01, flip_bad=0.5)
    assert channel.stationary_error_rate == pytest.approx(5 / 6 * 0.01 + 1 / 6 * 0.5)
    errors = run_chain(channel, (1000, 2, 1), steps=200, bits_per_message=20, seed=7)
    per_link = errors.mean(axis=(0, -1)).ravel()
    stderr = per_link.std(ddof=1) / np.sqrt(per_link.size)
    assert abs(per_link.mean() - channel.stationary_error_rate) <= Z * stderr


def test_gilbert_elliott_masked_reset_redraws_only_masked_worlds():
    channel = GilbertElliott(0.5, 0.5)
    rng = np.random.default_rng(8)
    channel.reset(rng, (4000, 2, 1))
    before = channel.bad
    mask = np.arange(4000) % 2 == 0
    channel.reset(rng, (4000, 2, 1), mask=mask)
    after = channel.bad
    np.testing.assert_array_equal(after[~mask], before[~mask])
    assert_rate(np.count_nonzero(after[mask] == before[mask]), after[mask].size, 0.5)


def test_gilbert_elliott_state_errors():
    channel = GilbertElliott(0.1, 0.2)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="call reset"):
        channel(np.zeros((3, 2, 1, 4), dtype=bool), rng)
    with pytest.raises(ValueError, match="previous full reset"):
        channel.reset(rng, (3, 2, 1), mask=np.ones(3, dtype=bool))
    channel.reset(rng, (3, 2, 1))
    with pytest.raises(ValueError, match=r"\(4,\)"):
        channel.reset(rng, (3, 2, 1), mask=np.ones(4, dtype=bool))
    with pytest.raises(ValueError, match=r"\(5, 2, 1, 4\)"):
        channel(np.zeros((5, 2, 1, 4), dtype=bool), rng)
    with pytest.raises(ValueError, match="link_shape"):
        channel.reset(rng, (3, -1))


def test_distance_bitflip_rate_by_distance():
    noise = DistanceBitFlip(p_near=0.05, p_far=0.3, radius=2)
    rng = np.random.default_rng(9)
    distance = rng.integers(0, 5, size=(20000, 3, 2))
    bits = random_bits((20000, 3, 2, 10), seed=10)
    flipped = noise(bits, rng, distance) != bits
    near = np.broadcast_to((distance <= 2)[..., None], flipped.shape)
    assert_rate(np.count_nonzero(flipped & near), np.count_nonzero(near), 0.05)
    assert_rate(np.count_nonzero(flipped & ~near), np.count_nonzero(~near), 0.3)
    exact = DistanceBitFlip(p_near=0.0, p_far=1.0, radius=2)(np.zeros((3, 4), bool), rng, np.array([1, 2, 3]))
    assert exact.sum(axis=-1).tolist() == [0, 0, 4]


def test_distance_bitflip_needs_matching_distances():
    noise = DistanceBitFlip(0.1, 0.2, 1.5)
    assert noise.requires_distance and not BitFlip(0.1).requires_distance
    bits = np.zeros((2, 3, 4), dtype=bool)
    with pytest.raises(ValueError, match="distance=None"):
        noise(bits, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"\(2, 2\)"):
        noise(bits, np.random.default_rng(0), np.zeros((2, 2)))


def test_compose_applies_models_in_order():
    bits = np.ones((30000, 2, 1, 10), dtype=bool)
    drop_then_flip = MessageDrop(0.3) | BitFlip(0.1, 0.05)
    flip_then_drop = BitFlip(0.1, 0.05) | MessageDrop(0.3)
    for noise, p_one in ((drop_then_flip, 0.7 * 0.95 + 0.3 * 0.1), (flip_then_drop, 0.7 * 0.95)):
        per_message = noise(bits, np.random.default_rng(11)).mean(axis=-1).ravel()
        stderr = per_message.std(ddof=1) / np.sqrt(per_message.size)
        assert abs(per_message.mean() - p_one) <= Z * stderr, (noise, per_message.mean(), p_one)


def test_compose_flattens_resets_members_and_reports_distance_need():
    burst = GilbertElliott(0.1, 0.5)
    composed = (MessageDrop(0.1) | burst) | DistanceBitFlip(0.0, 0.1, 2)
    assert isinstance(composed, Compose)
    assert len(composed.models) == 3
    assert composed.requires_distance
    assert not Compose(BitFlip(0.1), MessageDrop(0.1)).requires_distance
    composed.reset(np.random.default_rng(0), (6, 2, 1))
    assert burst.bad.shape == (6, 2, 1)


@pytest.mark.parametrize(
    "noise",
    [
        BitFlip(0.1, 0.05),
        MessageDrop(0.2),
        GilbertElliott(0.1, 0.3, 0.01, 0.5),
        DistanceBitFlip(0.05, 0.2, 1),
        MessageDrop(0.1) | GilbertElliott(0.2, 0.2),
    ],
    ids=repr,
)
def test_same_seed_same_corruption_different_seed_differs(noise):
    bits = random_bits((64, 3, 2, 16), seed=12)
    distance = np.random.default_rng(13).integers(0, 4, size=(64, 3, 2))

    def run(seed):
        rng = np.random.default_rng(seed)
        noise.reset(rng, bits.shape[:-1])
        return np.stack([noise(bits, rng, distance) for _ in range(50)])

    first = run(14)
    np.testing.assert_array_equal(first, run(14))
    assert not np.array_equal(first, run(15))
    np.testing.assert_array_equal(bits, random_bits((64, 3, 2, 16), seed=12))


def test_output_is_a_new_array_of_the_same_shape():
    for shape in [(8,), (3, 8), (2, 3, 2, 1, 8)]:
        bits = random_bits(shape)
        received = BitFlip(0.0)(bits, np.random.default_rng(0))
        assert received.shape == shape and received.dtype == np.bool_
        assert received is not bits and not np.shares_memory(received, bits)


@pytest.mark.parametrize(
    "noise, text",
    [
        (BitFlip(0.1, 0.05), "BitFlip(p01=0.1, p10=0.05)"),
        (BitFlip(0.02), "BitFlip(p01=0.02, p10=0.02)"),
        (MessageDrop(0.25), "MessageDrop(p=0.25)"),
        (
            GilbertElliott(0.05, 0.25),
            "GilbertElliott(p_good_to_bad=0.05, p_bad_to_good=0.25, flip_good=0.0, flip_bad=0.5)",
        ),
        (DistanceBitFlip(0.0, 0.1, 3), "DistanceBitFlip(p_near=0.0, p_far=0.1, radius=3)"),
        (MessageDrop(0.1) | BitFlip(0.2), "Compose(MessageDrop(p=0.1), BitFlip(p01=0.2, p10=0.2))"),
    ],
)
def test_repr_names_the_parameters_and_round_trips(noise, text):
    assert repr(noise) == text
    namespace = {cls.__name__: cls for cls in (BitFlip, MessageDrop, GilbertElliott, DistanceBitFlip, Compose)}
    assert repr(eval(text, namespace)) == text


@pytest.mark.parametrize(
    "build, error, match",
    [
        (lambda: BitFlip(1.5), ValueError, r"p01 must be in \[0, 1\], got 1.5"),
        (lambda: BitFlip(0.1, -0.2), ValueError, "p10 .* got -0.2"),
        (lambda: BitFlip(float("nan")), ValueError, "got nan"),
        (lambda: BitFlip("0.1"), TypeError, "got '0.1'"),
        (lambda: BitFlip(True), TypeError, "got True"),
        (lambda: MessageDrop(2), ValueError, "p must be in .* got 2"),
        (lambda: GilbertElliott(0.1, 0.0), ValueError, "p_bad_to_good must be positive.*got 0.0"),
        (lambda: GilbertElliott(1.1, 0.5), ValueError, "p_good_to_bad .* got 1.1"),
        (lambda: GilbertElliott(0.1, 0.5, flip_good=-1), ValueError, "flip_good .* got -1"),
        (lambda: GilbertElliott(0.1, 0.5, flip_bad=3), ValueError, "flip_bad .* got 3"),
        (lambda: DistanceBitFlip(0.1, 1.2, 2), ValueError, "p_far .* got 1.2"),
        (lambda: DistanceBitFlip(0.1, 0.2, -1), ValueError, "radius .* got -1"),
        (lambda: DistanceBitFlip(0.1, 0.2, float("inf")), ValueError, "radius .* got inf"),
        (lambda: DistanceBitFlip(0.1, 0.2, "2"), TypeError, "radius .* got '2'"),
        (lambda: Compose(), ValueError, "at least one"),
        (lambda: Compose(BitFlip(0.1), "flip"), TypeError, "got 'flip'"),
    ],
    ids=["bitflip-p01-high", "bitflip-p10-negative", "bitflip-nan", "bitflip-str", "bitflip-bool", "drop-high",
         "gilbert-zero-exit", "gilbert-high", "gilbert-flip-good", "gilbert-flip-bad", "distance-p-far",
         "distance-radius-negative", "distance-radius-inf", "distance-radius-str", "compose-empty", "compose-str"],
)
def test_bad_parameters_are_refused_with_the_value(build, error, match):
    with pytest.raises(error, match=match):
        build()


@pytest.mark.parametrize("noise", [BitFlip(0.1), MessageDrop(0.1), DistanceBitFlip(0.1, 0.2, 1)], ids=repr)
def test_non_bool_bits_are_refused(noise):
    with pytest.raises(TypeError, match="int8"):
        noise(np.zeros((2, 3), dtype=np.int8), np.random.default_rng(0), np.zeros(2))
    with pytest.raises(TypeError, match="list"):
        noise([True, False], np.random.default_rng(0))


def test_or_with_a_non_model_is_unsupported():
    assert isinstance(BitFlip(0.1), ChannelNoise)
    with pytest.raises(TypeError):
        BitFlip(0.1) | 3


@pytest.mark.parametrize("p", [0.0, 1 / 65536, 0.05, 0.1, 0.5, 65535.5 / 65536, 1.0])
def test_draw_threshold_is_an_exact_bernoulli(p):
    from wrappers.noise import DrawThreshold, uniform_draws

    threshold = DrawThreshold(p)
    assert 0 <= threshold.coarse <= 65535 and 0.0 <= threshold.fine <= 1.0
    assert (threshold.coarse + threshold.fine) / 65536 == pytest.approx(p, abs=1e-15)
    rng = np.random.default_rng(5)
    draws = uniform_draws((2_000_000,), rng)
    rate = threshold.events(draws, rng).mean()
    assert abs(rate - p) <= 5 * np.sqrt(p * (1 - p) / draws.size) + 1e-12


# ---------------------------------------------------------------------------------------------------------------
# memoryless models: flip masks, their composition, and masks drawn ahead for many calls
# ---------------------------------------------------------------------------------------------------------------
def test_memoryless_models_are_marked():
    assert BitFlip(0.1).memoryless and MessageDrop(0.1).memoryless
    assert not GilbertElliott(0.1, 0.2).memoryless and not DistanceBitFlip(0.1, 0.2, 1).memoryless
    assert (MessageDrop(0.1) | BitFlip(0.2)).memoryless
    assert not (MessageDrop(0.1) | GilbertElliott(0.1, 0.2)).memoryless
    with pytest.raises(NotImplementedError, match="not memoryless"):
        GilbertElliott(0.1, 0.2).flip_masks((2, 3), np.random.default_rng(0))


def test_flip_masks_rates_and_message_drop_structure():
    rng = np.random.default_rng(20)
    if_zero, if_one = BitFlip(0.1, 0.05).flip_masks((50000, 8), rng)
    assert_rate(np.count_nonzero(if_zero), if_zero.size, 0.1)
    assert_rate(np.count_nonzero(if_one), if_one.size, 0.05)
    if_zero, if_one = MessageDrop(0.3).flip_masks((40000, 2, 1, 6), rng)
    assert not if_zero.any()
    np.testing.assert_array_equal(if_one, np.repeat(if_one[..., :1], 6, axis=-1))  # whole messages
    assert_rate(np.count_nonzero(if_one[..., 0]), if_one[..., 0].size, 0.3)


@pytest.mark.parametrize(
    "models",
    [(MessageDrop(0.3), BitFlip(0.1, 0.05)), (BitFlip(0.2, 0.4), MessageDrop(0.5)), (BitFlip(0.3), BitFlip(0.1, 0.6))],
    ids=repr,
)
def test_composed_masks_equal_applying_the_models_in_turn(models):
    bits = random_bits((3000, 3, 2, 8), seed=21)
    composed = Compose(*models)(bits, np.random.default_rng(22))
    rng = np.random.default_rng(22)
    in_turn = bits
    for model in models:
        in_turn = model(in_turn, rng)
    np.testing.assert_array_equal(composed, in_turn)


def test_drawn_ahead_serves_the_models_own_draws_one_call_at_a_time():
    calls, shape = 64, (2, 1, 40)
    bits = random_bits((calls, *shape), seed=23)
    for model in (BitFlip(0.1, 0.05), MessageDrop(0.2) | BitFlip(0.3)):
        ahead = DrawnAhead(model, block_bits=calls * 80)
        rng = np.random.default_rng(24)
        one_by_one = np.stack([ahead(bits[t], rng) for t in range(calls)])
        assert ahead.calls_left == 0
        np.testing.assert_array_equal(one_by_one, model(bits, np.random.default_rng(24)))


def test_drawn_ahead_rates_and_independence_over_many_small_calls():
    ahead, rng = DrawnAhead(BitFlip(0.1, 0.05)), np.random.default_rng(25)
    bits = random_bits((30000, 2, 1, 8), seed=26)
    flipped = np.stack([ahead(step_bits, rng) for step_bits in bits]) != bits
    assert_rate(np.count_nonzero(flipped & ~bits), np.count_nonzero(~bits), 0.1)
    assert_rate(np.count_nonzero(flipped & bits), np.count_nonzero(bits), 0.05)
    errors = flipped.sum(axis=-1)  # per call and link
    assert_uncorrelated(errors[:, 0, 0], errors[:, 1, 0])  # across links
    assert_uncorrelated(errors[:-1, 0, 0], errors[1:, 0, 0])  # across calls, also across block boundaries
    assert_uncorrelated(flipped[:, 0, 0, 0], flipped[:, 0, 0, 1])  # across bits


def test_drawn_ahead_starts_a_new_block_for_a_new_shape_or_generator():
    ahead, rng = DrawnAhead(BitFlip(0.5), block_bits=800), np.random.default_rng(27)
    zeros = np.zeros((2, 1, 40), dtype=bool)
    first = ahead(zeros, rng)
    assert ahead.calls_left == 9
    assert not np.array_equal(ahead(zeros, rng), first)  # the next call's masks, not the same again
    ahead(np.zeros((3, 2, 40), dtype=bool), rng)
    assert ahead.calls_left == 3 - 1  # 800 // 240 calls in the new block
    np.testing.assert_array_equal(ahead(zeros, np.random.default_rng(27)), first)  # a reseeded generator restarts
    with pytest.raises(TypeError, match="bool numpy array"):
        ahead(np.zeros((2, 1, 40), dtype=np.int8), rng)


def test_drawn_ahead_passes_stateful_models_through():
    bits = random_bits((50, 2, 1, 16), seed=28)
    plain, ahead = GilbertElliott(0.2, 0.3, 0.05, 0.5), DrawnAhead(GilbertElliott(0.2, 0.3, 0.05, 0.5))
    plain_rng, ahead_rng = np.random.default_rng(29), np.random.default_rng(29)
    plain.reset(plain_rng, bits.shape[1:-1])
    ahead.reset(ahead_rng, bits.shape[1:-1])
    for step_bits in bits:
        np.testing.assert_array_equal(ahead(step_bits, ahead_rng), plain(step_bits, plain_rng))
    assert not ahead.memoryless and DrawnAhead(DistanceBitFlip(0.1, 0.2, 1)).requires_distance


@pytest.mark.parametrize(
    "make_model",
    [lambda: BitFlip(0.1, 0.05), lambda: BitFlip(0.4, 0.3), lambda: MessageDrop(0.2) | BitFlip(0.3),
     lambda: GilbertElliott(0.2, 0.3, 0.05, 0.5)],
    ids=["bitflip", "dense-bitflip", "drop-bitflip", "gilbert-elliott"],
)
def test_received_bytes_delivers_what_the_array_call_does(make_model):
    """Calls on bytes (with and without the sent integer) and on arrays, mixed, deliver what array calls alone do
    from the same draws: across blocks, for a new shape, after a reseed and for calls too large for masks; a stateful
    model is passed through."""
    on_arrays, mixed = DrawnAhead(make_model(), block_bits=800), DrawnAhead(make_model(), block_bits=800)
    if on_arrays.memoryless:
        shapes = [(2, 1, 40)] * 25 + [(3, 2, 8)] * 10 + [(2, 1, 40)] * 5 + [(4, 3, 200)] * 2
    else:
        shapes = [(2, 1, 40)] * 40
    for ahead in (on_arrays, mixed):
        ahead.reset(np.random.default_rng(41), (2, 1))
    rng_arrays, rng_mixed = np.random.default_rng(42), np.random.default_rng(42)
    for t, shape in enumerate(shapes):
        if t == 31:  # reseeded (the next call is on bytes): both restart their streams
            rng_arrays, rng_mixed = np.random.default_rng(43), np.random.default_rng(43)
        bits = random_bits(shape, seed=40 + t)
        expected = on_arrays(bits, rng_arrays)
        if t % 3:
            sent_int = int.from_bytes(bits.tobytes(), "little") if t % 2 else None
            received = mixed.received_bytes(bits.tobytes(), shape, rng_mixed, sent_int)
            assert type(received) is bytes
            np.testing.assert_array_equal(np.frombuffer(received, np.bool_).reshape(shape), expected)
        else:
            np.testing.assert_array_equal(mixed(bits, rng_mixed), expected)
    assert on_arrays.calls_left == mixed.calls_left


def test_received_of_code_is_the_bit_each_sent_bit_and_pair_of_flips_deliver():
    for sent, if_zero, if_one in itertools.product((0, 1), repeat=3):
        expected = if_zero if sent == 0 else 1 - if_one
        assert RECEIVED_OF_CODE[sent + 2 * if_zero + 4 * if_one] == expected
    assert len(RECEIVED_OF_CODE) == 256


def test_drawn_ahead_refuses_bad_arguments():
    with pytest.raises(TypeError, match="ChannelNoise"):
        DrawnAhead("BitFlip")
    with pytest.raises(TypeError, match="block_bits"):
        DrawnAhead(BitFlip(0.1), block_bits=1.5)
    with pytest.raises(ValueError, match="got 0"):
        DrawnAhead(BitFlip(0.1), block_bits=0)
    assert repr(DrawnAhead(BitFlip(0.1), 64)) == "DrawnAhead(BitFlip(p01=0.1, p10=0.1), block_bits=64)"


# ---------------------------------------------------------------------------------------------------------------
# the sparse sampler: only the flipped positions are drawn
# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("p", [0.01, 0.1, 0.25])
def test_poisson_points_hit_every_entry_independently_with_p(p):
    from wrappers.noise import poisson_hits

    mask = np.zeros((400, 1000), dtype=bool)
    rng = np.random.default_rng(11)
    for row in mask:
        poisson_hits(row, p, rng)
    assert_rate(np.count_nonzero(mask), mask.size, p)
    assert_rate(np.count_nonzero(mask[:, 17]), mask.shape[0], p)  # one entry across draws
    assert_uncorrelated(mask[:, :-1], mask[:, 1:])  # neighbours
    assert_uncorrelated(mask[:-1], mask[1:])  # consecutive draws


def test_poisson_points_cover_every_power_of_two_piece_at_rate_p():
    from wrappers.noise import poisson_points, power_of_two_pieces

    size, draws, p = 65_536 + 16_384 + 4 + 1, 400, 0.1
    pieces = power_of_two_pieces(size)
    assert pieces == ((0, 65_536), (65_536, 16_384), (81_920, 4), (81_924, 1))
    rng = np.random.default_rng(13)
    hits = np.zeros(size, dtype=np.int64)
    for _ in range(draws):
        hits += np.bincount(np.unique(poisson_points(size, p, rng)), minlength=size)
    assert hits.size == size
    for start, piece in pieces:
        assert_rate(int(hits[start : start + piece].sum()), piece * draws, p)
    assert_rate(int(hits[-1]), draws, p)  # the last entry is a piece of its own


def points_by_definition(size, rates, rng, calls=1):
    """The sparse sampler written out: every count first (call, process, piece; the pieces of odd processes in
    reverse), then every position from one stream of 16-bit draws, each the low bits of its draw within its piece.
    Returns each call's positions, one array per process."""
    from wrappers.noise import power_of_two_pieces

    pieces = power_of_two_pieces(size)
    orders = [pieces[::-1] if process % 2 else pieces for process in range(len(rates))]
    counts = [[[int(rng.poisson(-np.log1p(-q) * piece)) if q else 0 for _, piece in order]
               for q, order in zip(rates, orders)] for _ in range(calls)]
    total = int(np.sum(counts))
    draws = rng.bit_generator.random_raw(-(-total // 4)).view(np.uint16)[:total].astype(np.int64)
    start, points = 0, []
    for call_counts in counts:
        points.append([])
        for process_counts, order in zip(call_counts, orders):
            process = []
            for (offset, piece), count in zip(order, process_counts):
                process.append(offset + draws[start : start + count] % piece)
                start += count
            points[-1].append(np.concatenate(process))
    return points


@pytest.mark.parametrize("size", [1, 80, 65_536, 81_920, 3 * 65_536 + 5])
@pytest.mark.parametrize("rates", [(0.1,), (0.05, 0.0526), (0.0, 0.1), (0.2, 0.0, 0.03)])
def test_poisson_points_are_the_draws_of_the_piece_by_piece_definition(size, rates):
    """So the stream (and every seeded channel) is the one this definition fixes, however the sampler is made faster."""
    from wrappers.noise import poisson_points

    [expected] = points_by_definition(size, rates, np.random.default_rng(size))
    got = poisson_points(size, rates[0], np.random.default_rng(size), *rates[1:])
    got = got if len(rates) > 1 else [got]
    for g, e in zip(got, expected, strict=True):
        assert g.dtype == np.intp
        np.testing.assert_array_equal(g, e)


def test_uniform_below_is_uniform_including_the_redrawn_values():
    from wrappers.noise import uniform_below

    rng = np.random.default_rng(12)
    small = uniform_below(10, 100_000, rng)
    counts = np.bincount(small, minlength=10)
    chi2 = ((counts - 10_000) ** 2 / 10_000).sum()
    assert small.max() < 10 and abs(chi2 - 9) < 5 * np.sqrt(18)
    # a bound of 3 * 2**30 rejects a quarter of the raw draws: the thirds of the range stay equally likely
    large = uniform_below(3 << 30, 90_000, rng)
    thirds = np.bincount(large >> 30, minlength=3)
    assert large.max() < 3 << 30 and thirds.size == 3
    for count in thirds:
        assert_rate(count, 90_000, 1 / 3)


@pytest.mark.parametrize(
    "noise",
    [BitFlip(0.1, 0.05), BitFlip(0.05, 0.1), BitFlip(0.02), BitFlip(0.3, 0.2), BitFlip(0.0, 0.2), MessageDrop(0.2),
     MessageDrop(0.1) | BitFlip(0.02, 0.01)],
    ids=repr,
)
def test_received_once_equals_the_flip_masks_delivery(noise):
    from wrappers.noise import received_bits

    bits = random_bits((300, 3, 2, 40), seed=4)
    fast_rng, masks_rng = np.random.default_rng(5), np.random.default_rng(5)
    for _ in range(3):
        if_zero, if_one = noise.flip_masks((1, *bits.shape), masks_rng)
        expected = received_bits(bits, if_zero[0], (if_zero == if_one)[0])
        np.testing.assert_array_equal(noise.received_once(bits, fast_rng), expected)
    assert fast_rng.random() == masks_rng.random()  # the same draws were made


@pytest.mark.parametrize(
    "noise",
    [BitFlip(0.1, 0.05), BitFlip(0.02), BitFlip(0.3, 0.2), MessageDrop(0.2), MessageDrop(0.1) | BitFlip(0.02, 0.01),
     DrawnAhead(BitFlip(0.1, 0.05)), DrawnAhead(BitFlip(0.1), block_bits=64)],
    ids=repr,
)
def test_overwrite_delivers_the_same_bits_in_place_and_otherwise_leaves_the_input(noise):
    bits = random_bits((300, 3, 2, 40), seed=6)
    kept = bits.copy()
    for _ in range(3):
        scratch = bits.copy()
        in_place = noise(scratch, np.random.default_rng(7), overwrite=True)
        np.testing.assert_array_equal(in_place, noise(bits, np.random.default_rng(7)))
        np.testing.assert_array_equal(bits, kept)  # without overwrite the sent bits are never touched
        if noise.memoryless:
            assert in_place is scratch or np.shares_memory(in_place, scratch)


@pytest.fixture
def small_sparse_blocks(monkeypatch):
    """Blocks of positions of 2**22 bits' worth of calls, a quarter of the default, so that a test's few calls span
    several blocks; returns that size."""
    import wrappers.noise

    monkeypatch.setattr(wrappers.noise, "SPARSE_BLOCK_BITS", 1 << 22)
    return 1 << 22


@pytest.mark.parametrize("p01, p10", [(0.1, 0.05), (0.02, 0.01), (0.25, 0.25)])
def test_large_calls_through_drawn_ahead_keep_the_rates(p01, p10, small_sparse_blocks):
    noise = DrawnAhead(BitFlip(p01, p10))
    bits = random_bits((4096, 2, 1, 40), seed=6)
    rng = np.random.default_rng(7)
    flipped = np.stack([noise(bits, rng) != bits for _ in range(20)])
    assert small_sparse_blocks // bits.size == 12 and noise.calls_left == 4  # two blocks of positions
    assert_rate(np.count_nonzero(flipped & ~bits), 20 * np.count_nonzero(~bits), p01)
    assert_rate(np.count_nonzero(flipped & bits), 20 * np.count_nonzero(bits), p10)
    for kind in (bits, ~bits):  # within one kind of sent bit (their rates differ), calls are independent
        assert_uncorrelated(flipped[:-1][:, kind], flipped[1:][:, kind])


def sparse_block_by_definition(model, bits_per_call, rng, calls):
    """The bits of ``calls`` calls of a sparse BitFlip block written out: the positions of
    :func:`points_by_definition`, then each call's flips applied through dense masks."""
    low, high = sorted((model.p01, model.p10))
    rates = (low,) if low == high else (low, 1 - (1 - high) / (1 - low))
    delivered = []
    for call_points in points_by_definition(bits_per_call.size, rates, rng, calls):
        masks = []
        for process_points in call_points:
            mask = np.zeros(bits_per_call.size, dtype=bool)
            mask[process_points] = True
            masks.append(mask.reshape(bits_per_call.shape))
        received = bits_per_call.copy()
        if len(masks) == 2:  # the extra process turns the commoner kind into the other
            commoner = model.p10 > model.p01
            received[masks[1] & (bits_per_call == commoner)] = not commoner
        received[masks[0]] = ~bits_per_call[masks[0]]
        delivered.append(received)
    return delivered


@pytest.mark.parametrize("model", [BitFlip(0.1, 0.05), BitFlip(0.01, 0.2), BitFlip(0.02)], ids=repr)
@pytest.mark.parametrize("shape", [(4096, 2, 1, 40), (1024, 2, 1, 40), (1000, 3, 2, 40)], ids=str)
def test_sparse_blocks_deliver_the_draws_of_their_definition(model, shape, small_sparse_blocks):
    """Across two blocks of positions, on 5 whole pieces, on 65,536 + 16,384 bits (the last piece placed from the
    end) and on 240,000 bits (three whole pieces, then pieces placed by offset and a last one from the end)."""
    bits = random_bits(shape, seed=31)
    calls_per_block = small_sparse_blocks // bits.size
    ahead, rng, reference_rng = DrawnAhead(model, 1 << 16), np.random.default_rng(32), np.random.default_rng(32)
    expected = [
        *sparse_block_by_definition(model, bits, reference_rng, calls_per_block),
        *sparse_block_by_definition(model, bits, reference_rng, calls_per_block),
    ]
    for call, want in enumerate(expected):
        np.testing.assert_array_equal(ahead(bits, rng), want, err_msg=f"call {call}")
    assert ahead.calls_left == 0 and rng.random() == reference_rng.random()  # the same draws were made


def test_flip_in_place_makes_the_calls_flips_and_declines_what_no_block_of_positions_serves(small_sparse_blocks):
    """The same flips as ``__call__(overwrite=True)`` on links of any shape of the block's size, the block's
    bookkeeping shared; False, with nothing changed, for a first call, another generator or size, or masks."""
    bits = random_bits((4096, 2, 1, 40), seed=41)
    fast, reference = DrawnAhead(BitFlip(0.1, 0.05)), DrawnAhead(BitFlip(0.1, 0.05))
    rng, reference_rng = np.random.default_rng(42), np.random.default_rng(42)
    scratch = bits.copy()
    assert not fast.flip_in_place(scratch, rng) and np.array_equal(scratch, bits)  # no block yet
    calls = 2 * (small_sparse_blocks // bits.size) + 3  # three blocks
    for call in range(calls):
        want = reference(bits, reference_rng)
        links = bits.reshape(4096, 80).copy()  # another shape of the same bits
        if not fast.flip_in_place(links, rng):
            links = fast(links.reshape(bits.shape), rng, overwrite=True)
        np.testing.assert_array_equal(links.reshape(bits.shape), want, err_msg=f"call {call}")
        assert fast.calls_left == reference.calls_left
    scratch = bits.copy()
    assert not fast.flip_in_place(scratch, np.random.default_rng(42))  # another generator
    assert not fast.flip_in_place(scratch[:2048], rng)  # another size
    assert not fast.flip_in_place(np.asfortranarray(scratch.reshape(4096, 80)), rng)  # a flat view would copy
    assert not fast.flip_in_place(scratch.view(np.int8), rng)  # not bools
    assert np.array_equal(scratch, bits)
    masks = DrawnAhead(BitFlip(0.1, 0.05))
    masks(bits[:1], rng)  # a block of masks
    assert not masks.flip_in_place(bits[:1].copy(), rng) and np.array_equal(scratch, bits)


def test_sparse_blocks_continue_identically_after_pickling_mid_block(small_sparse_blocks):
    import pickle

    bits = random_bits((4096, 2, 1, 40), seed=33)
    ahead, rng = DrawnAhead(BitFlip(0.1, 0.05), 1 << 16), np.random.default_rng(34)
    for _ in range(5):
        ahead(bits, rng)
    clone, clone_rng = pickle.loads(pickle.dumps((ahead, rng)))
    assert clone.calls_left == ahead.calls_left == small_sparse_blocks // bits.size - 5 == 7
    for _ in range(20):  # past the block boundary
        np.testing.assert_array_equal(clone(bits, clone_rng), ahead(bits, rng))


def test_sparse_blocks_overwrite_only_what_a_flat_view_writes_through():
    bits = random_bits((40, 2, 1, 1024), seed=35).transpose(3, 1, 2, 0)  # not C-contiguous: reshape would copy
    kept = bits.copy()
    for overwrite in (False, True):
        ahead = DrawnAhead(BitFlip(0.1, 0.05), 1 << 16)
        received = ahead(bits, np.random.default_rng(36), overwrite=overwrite)
        np.testing.assert_array_equal(received, ahead(kept.copy(), np.random.default_rng(36)))
        np.testing.assert_array_equal(bits, kept)
    read_only = kept.copy()
    read_only.flags.writeable = False
    ahead = DrawnAhead(BitFlip(0.1, 0.05), 1 << 16)
    assert ahead(read_only, np.random.default_rng(36), overwrite=True).flags.writeable


def test_masks_after_a_sparse_block_come_from_a_block_of_masks():
    ahead, rng = DrawnAhead(BitFlip(0.1, 0.05), 1 << 16), np.random.default_rng(37)
    ahead(np.zeros((1024, 2, 1, 40), dtype=bool), rng)
    if_zero, if_one = ahead.flip_masks((1024, 2, 1, 40), rng)
    assert if_zero.shape == if_one.shape == (1024, 2, 1, 40) and ahead.calls_left == 0
    assert_rate(np.count_nonzero(if_zero), if_zero.size, 0.1)
    assert_rate(np.count_nonzero(if_one), if_one.size, 0.05)


def test_every_model_declares_its_fields_once_and_both_readers_use_them():
    pytest.importorskip("torch")  # the CLI's reader lives in baselines
    from baselines.experiment import NOISE_SPECS, parse_noise
    from wrappers.noise import NOISE_MODELS, config_fields, noise_from_config, noise_to_config

    assert sorted(NOISE_SPECS) == sorted(model.spec_name for model in NOISE_MODELS)
    for model in NOISE_MODELS:
        values = [0.1 + 0.1 * i for i in range(len(config_fields(model)))]
        noise = model(*values)
        config = noise_to_config(noise)
        assert config == {"type": model.__name__, **dict(zip(config_fields(model), values))}
        assert noise_to_config(noise_from_config(config)) == config
        assert noise_to_config(parse_noise(f"{model.spec_name}:{','.join(map(str, values))}")) == config
