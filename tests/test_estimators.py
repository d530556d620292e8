"""Tests of baselines.estimators: the interface, routing, gradient paths and (un)biasedness of the gradients."""

import math

import numpy as np
import pytest
import torch
from conftest import flip_bits
from scipy import integrate

from baselines.codec import symbols_to_bits
from baselines.estimators import (
    ESTIMATOR_NAMES,
    DRUEstimator,
    KeyContext,
    MessageEstimator,
    make_estimator,
    sender_index,
)
from baselines.key import SharedKey


def deliver(bits: np.ndarray) -> np.ndarray:
    """Reference routing, written independently of the library: receiver j gets senders i != j in order."""
    num_agents = bits.shape[1]
    per_receiver = [
        np.concatenate([bits[:, i] for i in range(num_agents) if i != j], axis=-1) for j in range(num_agents)
    ]
    return np.stack(per_receiver, axis=1)


def context(num_worlds: int, seed: int = 0, step: int = 0, training: bool = True, generator_seed: int | None = 0):
    generator = None if generator_seed is None else torch.Generator().manual_seed(generator_seed)
    return KeyContext(SharedKey(seed), np.arange(num_worlds), np.full(num_worlds, step), training, generator)


def send(est: MessageEstimator, z: torch.Tensor, ctx: KeyContext, rng: np.random.Generator | None = None):
    """Encode, deliver (optionally through bit flips) and decode, as a trainer would."""
    bits = est.encode(z, ctx)
    received = None if bits is None else deliver(bits if rng is None else flip_bits(bits, rng))
    return est.decode(z, received, ctx)


def sender_signatures(est: MessageEstimator, num_worlds: int, num_agents: int) -> torch.Tensor:
    """Messages that identify their sender: a distinct, well separated message per agent, for every estimator."""
    length = est.message_length
    agent = torch.arange(num_agents, dtype=torch.float32)[:, None].expand(num_agents, length)
    element = torch.arange(length)[None, :].expand(num_agents, length)
    if est.name == "noisy_dither":
        angle = -2.0 + 2.0 * agent
        raw = torch.stack((torch.cos(angle), torch.sin(angle)), dim=-1).reshape(num_agents, -1)
    elif est.name == "gumbel":
        raw = 30.0 * torch.nn.functional.one_hot(agent.long(), est.levels).float().reshape(num_agents, -1)
    elif est.name in ("dru", "reinforce"):  # near-certain bits: the sample is the signature
        element = torch.arange(est.output_dim)[None, :].expand(num_agents, est.output_dim)
        agent = agent[:, :1].expand(num_agents, est.output_dim)
        raw = torch.where(((element >> agent.long()) & 1).bool(), 30.0, -30.0)
    else:
        raw = torch.logit(0.1 + 0.4 * agent)
    return est.head(raw).expand(num_worlds, num_agents, est.output_dim).clone()


def expected_input(est: MessageEstimator, sender: int) -> torch.Tensor:
    """What a receiver should decode from sender_signatures' message of `sender` (to the tolerance in tolerance())."""
    signatures = sender_signatures(est, 1, sender + 1)[0, sender]
    if est.name == "gumbel":
        return torch.nn.functional.one_hot(torch.tensor(sender), est.levels).float().repeat(est.message_length)
    if est.name == "dru":
        return (signatures > 0).float()
    if est.name == "reinforce":
        return (signatures > 0.5).float()
    return signatures


def tolerance(est: MessageEstimator) -> float:
    """Largest noise-free decoding error: δ/2 for dither, the chord of δ/2 for rotation, tiny for the others."""
    if est.name == "dither":
        return est.quantizer.delta / 2 + 1e-6
    if est.name == "noisy_dither":
        return 2 * math.sin(est.codec.delta / 4) + 1e-6
    return 1e-5


# --------------------------------------------------------------------------------------------------- construction


def test_sender_index_matches_the_wrappers_convention():
    for num_agents in (1, 2, 3, 5):
        expected = [[i for i in range(num_agents) if i != j] for j in range(num_agents)]
        assert sender_index(num_agents).tolist() == expected
        assert sender_index(num_agents).shape == (num_agents, num_agents - 1)
    with pytest.raises(ValueError, match="num_agents"):
        sender_index(0)


@pytest.mark.parametrize(
    ("name", "uses_bits", "output_dim", "input_dim", "bits"),
    [
        ("real", False, 10, 10, 0),
        ("none", False, 10, 10, 0),
        ("dither", True, 10, 10, 40),
        ("noisy_dither", True, 20, 20, 40),
        ("gumbel", True, 160, 160, 40),
        ("dru", True, 10, 10, 10),
        ("reinforce", True, 40, 40, 40),
    ],
)
def test_factory_dimensions(name, uses_bits, output_dim, input_dim, bits):
    est = make_estimator(name, message_length=10, levels=16)
    assert isinstance(est, MessageEstimator) and est.name == name
    assert (est.uses_bit_channel, est.output_dim, est.input_dim, est.bits) == (uses_bits, output_dim, input_dim, bits)


def test_factory_options_and_small_alphabets():
    assert make_estimator("dither", message_length=5, levels=2).bits == 5
    assert make_estimator("dither", message_length=10, levels=10).bits == 40
    assert make_estimator("noisy_dither", levels=8, encrypt=False).codec.encrypt is False
    assert make_estimator("gumbel", temperature=0.5).temperature == 0.5
    assert make_estimator("dru", sigma=0.5).sigma == 0.5


def test_factory_rejects_bad_names_levels_and_options():
    with pytest.raises(ValueError) as error:
        make_estimator("gumble")
    assert "'gumble'" in str(error.value) and all(name in str(error.value) for name in ESTIMATOR_NAMES)
    for name, levels in (("dither", 1), ("noisy_dither", 12), ("noisy_dither", 1), ("gumbel", 1)):
        with pytest.raises(ValueError, match="levels"):
            make_estimator(name, levels=levels)
    with pytest.raises(ValueError, match="message_length"):
        make_estimator("real", message_length=0)
    with pytest.raises(ValueError, match="temperature"):
        make_estimator("gumbel", temperature=0.0)
    with pytest.raises(ValueError, match="sigma"):
        make_estimator("dru", sigma=-1.0)
    with pytest.raises(TypeError):
        make_estimator("dither", encrypt=True)


def test_heads_squash_as_documented():
    raw = torch.randn(3, 2, 8, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(make_estimator("dither", message_length=8).head(raw), torch.sigmoid(raw))
    torch.testing.assert_close(make_estimator("real", message_length=8).head(raw), torch.sigmoid(raw))
    assert torch.equal(make_estimator("dru", message_length=8).head(raw), raw)
    assert torch.equal(make_estimator("gumbel", message_length=2, levels=4).head(raw), raw)
    pairs = make_estimator("noisy_dither", message_length=4).head(raw).reshape(3, 2, 4, 2)
    torch.testing.assert_close(pairs.norm(dim=-1), torch.ones(3, 2, 4))
    torch.testing.assert_close(torch.atan2(pairs[..., 1], pairs[..., 0]), torch.atan2(raw[..., 1::2], raw[..., ::2]))
    with pytest.raises(ValueError, match="last axis"):
        make_estimator("noisy_dither", message_length=4).head(raw[..., :4])


def test_key_context_validates_its_counters():
    with pytest.raises(ValueError, match="same length"):
        KeyContext(SharedKey(0), np.arange(3), np.arange(2))
    with pytest.raises(TypeError, match="SharedKey"):
        KeyContext(0, np.arange(3), np.arange(3))
    with pytest.raises(TypeError, match="generator"):
        KeyContext(SharedKey(0), np.arange(3), np.arange(3), generator=np.random.default_rng(0))


# --------------------------------------------------------------------------------------------------- shapes, routing


ALL_MODES = [
    ("real", True),
    ("none", True),
    ("dither", True),
    ("noisy_dither", True),
    ("gumbel", True),
    ("dru", True),
    ("dru", False),
    ("reinforce", True),
]


@pytest.mark.parametrize("num_agents", [2, 3])
@pytest.mark.parametrize(("name", "training"), ALL_MODES)
def test_shapes_and_routing_order(name, training, num_agents):
    est = make_estimator(name, message_length=4, levels=8)
    num_worlds = 6
    z = sender_signatures(est, num_worlds, num_agents)
    ctx = context(num_worlds, training=training)
    bits = est.encode(z, ctx)
    if est.uses_bit_channel and not (name == "dru" and training):
        assert bits.shape == (num_worlds, num_agents, est.bits) and bits.dtype == np.bool_
    else:
        assert bits is None
    received = None if bits is None else deliver(bits)
    inputs = est.decode(z, received, ctx)
    assert inputs.shape == (num_worlds, num_agents, (num_agents - 1) * est.input_dim)
    slots = inputs.reshape(num_worlds, num_agents, num_agents - 1, est.input_dim)
    for receiver in range(num_agents):
        for slot, sender in enumerate(i for i in range(num_agents) if i != receiver):
            want = torch.zeros(est.input_dim) if name == "none" else expected_input(est, sender)
            assert (slots[:, receiver, slot] - want).abs().max() <= tolerance(est), (receiver, slot, sender)


@pytest.mark.parametrize(("name", "training"), [mode for mode in ALL_MODES if mode[0] != "none"])
def test_gradient_reaches_only_the_senders_of_a_receiver(name, training):
    est = make_estimator(name, message_length=4, levels=8)
    num_worlds, num_agents = 5, 3
    raw = torch.randn(num_worlds, num_agents, est.output_dim, generator=torch.Generator().manual_seed(9))
    z = est.head(raw).detach().requires_grad_(True)
    inputs = send(est, z, context(num_worlds, training=training))
    if (name == "dru" and not training) or name == "reinforce":  # no gradient path through the channel
        assert not inputs.requires_grad
        return
    weights = torch.randn(inputs[:, 0].shape, generator=torch.Generator().manual_seed(1))
    (inputs[:, 0] * weights).sum().backward()
    assert torch.count_nonzero(z.grad[:, 0]) == 0
    assert torch.count_nonzero(z.grad[:, 1]) > 0 and torch.count_nonzero(z.grad[:, 2]) > 0


def test_the_registry_is_keyed_by_the_classes_names():
    from baselines.estimators import ESTIMATORS

    assert tuple(ESTIMATORS) == ESTIMATOR_NAMES
    assert all(estimator.name == name for name, estimator in ESTIMATORS.items())
    assert {type(make_estimator(name)) for name in ESTIMATOR_NAMES} == set(ESTIMATORS.values())


@pytest.mark.parametrize("name", ["dither", "noisy_dither", "gumbel", "reinforce"])
def test_the_receiver_decodes_from_the_bits_and_the_key_alone(name):
    """decode = attach_gradient(z, decode_bits(received, ctx)): the values need no z, the gradient path adds none."""
    est = make_estimator(name, message_length=4, levels=8)
    raw = torch.randn(5, 3, est.output_dim, generator=torch.Generator().manual_seed(13))
    z = est.head(raw)
    ctx = context(5)
    received = deliver(flip_bits(est.encode(z, ctx), np.random.default_rng(14)))
    pure = est.decode_bits(received, ctx)
    assert not pure.requires_grad and pure.shape == (5, 3, 2 * est.input_dim)
    torch.testing.assert_close(est.decode(z, received, ctx).detach(), pure, rtol=0, atol=1e-6)
    torch.testing.assert_close(est.attach_gradient(z, pure, ctx).detach(), pure, rtol=0, atol=1e-6)


def test_estimators_without_bits_have_nothing_to_decode_from_bits():
    with pytest.raises(ValueError, match="no bits"):
        make_estimator("real").decode_bits(np.zeros((1, 2, 10), bool), context(1))


def test_reinforce_samples_bits_at_their_probabilities_from_the_context_generator():
    est = make_estimator("reinforce", message_length=1, levels=4)  # 2 bits
    p = torch.tensor([0.1, 0.7]).expand(4000, 2, 2)
    global_state = torch.get_rng_state()
    bits = est.encode(p, context(4000, generator_seed=3))
    assert torch.equal(global_state, torch.get_rng_state())
    np.testing.assert_array_equal(bits, est.encode(p, context(4000, generator_seed=3)))
    frequency = bits.reshape(-1, 2).mean(axis=0)
    assert np.all(np.abs(frequency - [0.1, 0.7]) < 5 * np.sqrt(0.25 / 8000))
    np.testing.assert_array_equal(est.encode(p, context(4000, generator_seed=None))[0, 0], [False, True])
    log_prob = est.log_prob(p[:1], np.array([[[True, False], [False, True]]]))
    torch.testing.assert_close(log_prob, torch.log(torch.tensor([[0.1 * 0.3, 0.9 * 0.7]])))
    entropy = -(p[0, 0] * p[0, 0].log() + (1 - p[0, 0]) * (1 - p[0, 0]).log()).sum()
    torch.testing.assert_close(est.entropy(p[:1]), entropy.expand(1, 2))


def test_reinforce_options_are_checked():
    assert make_estimator("reinforce", message_length=5, levels=2).bits == 5
    assert make_estimator("reinforce", entropy_coef=0.01).entropy_coef == 0.01
    for value, error in ((-0.1, ValueError), (float("nan"), ValueError), ("0", TypeError)):
        with pytest.raises(error, match="entropy_coef"):
            make_estimator("reinforce", entropy_coef=value)


def test_none_gives_zeros_without_gradient():
    est = make_estimator("none", message_length=4)
    z = torch.rand(3, 2, 4, requires_grad=True)
    inputs = est.decode(z, est.encode(z, context(3)), context(3))
    assert torch.equal(inputs, torch.zeros(3, 2, 4)) and not inputs.requires_grad


@pytest.mark.parametrize("name", ["real", "dither"])
def test_identity_jacobian_of_real_and_dither(name):
    """∂ẑ/∂z = 1 per link: the sender's gradient is the sum of the weights of every slot it fills."""
    est = make_estimator(name, message_length=4, levels=16)
    num_worlds, num_agents = 4, 3
    z = torch.rand(num_worlds, num_agents, 4, generator=torch.Generator().manual_seed(2)).requires_grad_(True)
    inputs = send(est, z, context(num_worlds))
    weights = torch.randn(inputs.shape, generator=torch.Generator().manual_seed(3))
    (inputs * weights).sum().backward()
    slot_weights = weights.reshape(num_worlds, num_agents, num_agents - 1, 4)
    expected = torch.zeros_like(z)
    for receiver in range(num_agents):
        for slot, sender in enumerate(i for i in range(num_agents) if i != receiver):
            expected[:, sender] += slot_weights[:, receiver, slot]
    torch.testing.assert_close(z.grad, expected)


def test_rotation_jacobian_is_the_frozen_error_rotation():
    est = make_estimator("noisy_dither", message_length=3, levels=16)
    num_worlds = 50
    raw = torch.randn(num_worlds, 2, 6, generator=torch.Generator().manual_seed(4))
    z = est.head(raw).detach().requires_grad_(True)
    inputs = send(est, z, context(num_worlds), rng=np.random.default_rng(5))
    weights = torch.randn(inputs.shape, generator=torch.Generator().manual_seed(6))
    (inputs * weights).sum().backward()
    sent = z.detach().reshape(num_worlds, 2, 3, 2).flip(1)
    decoded = inputs.detach().reshape(num_worlds, 2, 3, 2)
    cos_e = (sent * decoded).sum(-1)
    sin_e = sent[..., 0] * decoded[..., 1] - sent[..., 1] * decoded[..., 0]
    w = weights.reshape(num_worlds, 2, 3, 2)
    transposed = torch.stack((cos_e * w[..., 0] + sin_e * w[..., 1], -sin_e * w[..., 0] + cos_e * w[..., 1]), -1)
    torch.testing.assert_close(z.grad.reshape(num_worlds, 2, 3, 2), transposed.flip(1))
    torch.testing.assert_close(decoded.norm(dim=-1), torch.ones(num_worlds, 2, 3))


# --------------------------------------------------------------------------------------------------- behaviour


def test_shared_randomness_makes_encoding_reproducible_and_fresh_per_step():
    est = make_estimator("noisy_dither", message_length=10, levels=16)
    z = est.head(torch.randn(200, 2, 20, generator=torch.Generator().manual_seed(7)))
    first, again = est.encode(z, context(200, step=3)), est.encode(z, context(200, step=3))
    np.testing.assert_array_equal(first, again)
    assert (first != est.encode(z, context(200, step=4))).mean() > 0.3


def test_unused_codes_saturate_for_gumbel():
    est = make_estimator("gumbel", message_length=1, levels=10)
    z = torch.zeros(1, 2, 10)
    received = symbols_to_bits(np.array([[[15], [12]]]), 4)
    inputs = est.decode(z, received, context(1))
    assert inputs.argmax(-1).tolist() == [[9, 9]]


def test_dru_noise_comes_only_from_the_context_generator():
    est = DRUEstimator(4, sigma=2.0)
    z = torch.zeros(8, 2, 4)
    global_state = torch.get_rng_state()
    first = send(est, z, context(8, generator_seed=10))
    torch.testing.assert_close(first, send(est, z, context(8, generator_seed=10)))
    assert not torch.allclose(first, send(est, z, context(8, generator_seed=11)))
    assert torch.equal(global_state, torch.get_rng_state())
    torch.testing.assert_close(send(DRUEstimator(4, sigma=0.0), z, context(8)), torch.full((8, 2, 4), 0.5))


def test_no_estimator_touches_the_global_rng():
    global_state = torch.get_rng_state()
    for name in ESTIMATOR_NAMES:
        est = make_estimator(name, message_length=4, levels=8)
        raw = torch.randn(3, 3, est.output_dim, generator=torch.Generator().manual_seed(12))
        send(est, est.head(raw), context(3))
    assert torch.equal(global_state, torch.get_rng_state())


def test_bad_calls_raise():
    dither = make_estimator("dither", message_length=4)
    z = dither.head(torch.zeros(3, 2, 4))
    with pytest.raises(ValueError, match="got None"):
        dither.decode(z, None, context(3))
    with pytest.raises(ValueError, match="received must have shape"):
        dither.decode(z, np.zeros((3, 2, 15), dtype=bool), context(3))
    with pytest.raises(ValueError, match="worlds"):
        dither.encode(z, context(4))
    with pytest.raises(ValueError, match=r"\(N, K, 4\)"):
        dither.encode(torch.zeros(3, 2, 5), context(3))
    with pytest.raises(ValueError, match="received must be None"):
        make_estimator("real", message_length=4).decode(z, np.zeros((3, 2, 4), dtype=bool), context(3))
    with pytest.raises(ValueError, match="generator"):
        make_estimator("dru", message_length=4).decode(z, None, context(3, generator_seed=None))
    with pytest.raises(ValueError, match="unit 2-vectors"):
        make_estimator("noisy_dither", message_length=2).encode(torch.ones(3, 2, 4), context(3))


# --------------------------------------------------------------------------------------------------- (un)biasedness


def mc_gradient(grad: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Monte-Carlo mean and standard error over worlds and both senders, per element: grad (N, K, L)."""
    samples = grad.detach().double().reshape(-1, grad.shape[-1]).numpy()
    return samples.mean(0), samples.std(0, ddof=1) / math.sqrt(samples.shape[0])


def central_difference(function, x: float, step: float = 1e-4) -> float:
    return (function(x + step) - function(x - step)) / (2 * step)


@pytest.mark.parametrize("levels", [4, 16])
def test_dither_gradient_is_unbiased(levels):
    """E[∂f(ẑ)/∂z] = d/dz E[f(ẑ)], the expectation by quadrature over ẑ − z ~ U(±δ/2), f = sin(3ẑ) + ẑ²."""
    est = make_estimator("dither", message_length=4, levels=levels)
    delta = est.quantizer.delta
    points = torch.tensor([0.0, 0.3, 0.71, 1.0])
    num_worlds = 10000
    z = points.expand(num_worlds, 2, 4).clone().requires_grad_(True)
    inputs = send(est, z, context(num_worlds, seed=41))
    (torch.sin(3 * inputs) + inputs**2).sum().backward()
    mean, standard_error = mc_gradient(z.grad)

    def expected_f(value: float) -> float:
        return integrate.quad(lambda u: math.sin(3 * (value + u)) + (value + u) ** 2, -delta / 2, delta / 2)[0] / delta

    truth = np.array([central_difference(expected_f, float(p)) for p in points])
    assert np.all(np.abs(mean - truth) < 5 * standard_error), (mean, truth, standard_error)


def rotation_objective(pairs: torch.Tensor) -> torch.Tensor:
    """A smooth function of each 2-vector (..., 2)."""
    x, y = pairs[..., 0], pairs[..., 1]
    return x + 0.5 * y**2 + 0.3 * x * y


def rotation_gradient_through_bit_flips(encrypt: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """MC mean and s.e. of ∂f(ẑ)/∂φ through BitFlip(0.1, 0.05), and d/dφ E[f(ẑ)] by quadrature over eq. 2."""
    est = make_estimator("noisy_dither", message_length=4, levels=16, encrypt=encrypt)
    delta = est.codec.delta
    error_rate = 1 - 0.925**4
    phases = torch.tensor([-2.5, -0.3, 0.9, 2.0])
    num_worlds = 10000
    phi = phases.expand(num_worlds, 2, 4).clone().requires_grad_(True)
    z = est.head(torch.stack((torch.cos(phi), torch.sin(phi)), dim=-1).reshape(num_worlds, 2, 8))
    inputs = send(est, z, context(num_worlds, seed=42), rng=np.random.default_rng(8))
    rotation_objective(inputs.reshape(num_worlds, 2, 4, 2)).sum().backward()
    mean, standard_error = mc_gradient(phi.grad)

    def f_at(angle: float) -> float:
        return float(rotation_objective(torch.tensor([math.cos(angle), math.sin(angle)], dtype=torch.float64)))

    def expected_f(angle: float) -> float:
        inside = integrate.quad(lambda e: f_at(angle + e), -delta / 2, delta / 2)[0] / delta
        outside = integrate.quad(lambda e: f_at(angle + e), delta / 2, 2 * math.pi - delta / 2, limit=200)[0]
        return (1 - error_rate) * inside + error_rate * outside / (2 * math.pi - delta)

    truth = np.array([central_difference(expected_f, float(p)) for p in phases])
    return mean, standard_error, truth


def test_rotation_gradient_is_unbiased_through_bit_flips():
    """With encryption the error law is eq. 2 whatever φ is, so the frozen-rotation gradient is unbiased."""
    mean, standard_error, truth = rotation_gradient_through_bit_flips(encrypt=True)
    assert np.all(np.abs(mean - truth) < 5 * standard_error), (mean, truth, standard_error)


def test_rotation_gradient_without_encryption_is_biased_through_bit_flips():
    """Without Q the error law depends on the symbol, hence on φ, and the same gradient misses that term."""
    mean, standard_error, truth = rotation_gradient_through_bit_flips(encrypt=False)
    assert np.max(np.abs(mean - truth) / standard_error) > 10, (mean, truth, standard_error)


def test_gumbel_straight_through_gradient_is_biased():
    """One 4-symbol element, f(y) = (c·y)²: the exact gradient of E[f] = Σ p_m c_m² is p ⊙ (c² − p·c²)."""
    est = make_estimator("gumbel", message_length=1, levels=4, temperature=1.0)
    logits = torch.tensor([1.0, -0.5, 0.3, 0.0])
    weights = torch.tensor([1.0, -2.0, 0.5, 3.0])
    num_worlds = 10000
    z = logits.expand(num_worlds, 2, 4).clone().requires_grad_(True)
    inputs = send(est, z, context(num_worlds, seed=43))
    values = (inputs.reshape(num_worlds, 2, 4) @ weights) ** 2
    values.sum().backward()
    probabilities = torch.softmax(logits.double(), 0).numpy()
    squares = weights.double().numpy() ** 2
    value_mean = values.detach().double().mean().item()
    value_se = values.detach().double().std().item() / math.sqrt(values.numel())
    assert abs(value_mean - probabilities @ squares) < 5 * value_se
    truth = probabilities * (squares - probabilities @ squares)
    mean, standard_error = mc_gradient(z.grad)
    assert np.max(np.abs(mean - truth) / standard_error) > 20, (mean, truth, standard_error)
