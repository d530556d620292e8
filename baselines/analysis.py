"""What a learned protocol says: message entropy, mutual information with what the receiver needs, channel use.

:func:`protocol_report` runs a trained model decentralised (as :func:`baselines.evaluate` does), records every
message on every link with what only its sender knew that the receiver needs, and estimates, in bits:

- ``message_entropy_bits``: the entropy of each message element (``per_element``) and of the whole message
  (``per_message``) as it goes on the channel, in channel symbols (for ``noisy_dither`` decrypted with the shared
  key, as its receiver reads it). It includes the codec's own randomness (the dither makes one intended value spread
  over adjacent symbols), so it bounds what a message could carry, not what it does.
- ``mutual_information_bits``: I(target; message) where the *target* is what the sender knows and the receiver
  needs: in hidden goal the receiver's goal cell (which the sender sees); in coordinated search the receiver's goal
  cell if the sender has seen it so far in the episode, else "not seen". ``decoder`` (the headline number) is a
  held-out decoder lower bound on the whole message; ``per_element`` is I(target; element) for each element;
  ``message_plugin`` the plug-in estimate on the whole (hashed) message.
- ``bits_used``: how much of the channel the protocol carries: I(message; sender's view) with the view the target
  and the sender's own cell, by the chain rule I(m; target) + I(m; own cell | target), both by decoders (a lower
  bound: what the message says about the sender's history beyond that is not counted).
- ``bits_available``: the channel's bits per message, L·⌈log2 M⌉ (∞ for the analog ``real`` link, 0 for ``none``).
- ``target_entropy_bits``: H(target), what the receiver lacks (log2 100 = 6.64 bits on 10×10 hidden goal).

Estimators and their bias (samples are the messages of every step of every link; the episodes are the independent
units, so every standard error is over episodes):

- plug-in entropies and informations are bias-corrected by the delete-one-block jackknife over G = 20 blocks of
  whole episodes, which removes the O(1/n) bias (the Miller–Madow term and its MI analogue); the jackknife also gives
  the standard error. A plug-in estimate on a variable with about as many distinct values as samples (a whole
  40-bit message under dither) still underestimates entropy and overestimates information; the report gives
  ``distinct_messages`` and ``samples`` to judge it, and the decoder does not have this problem.
- the decoder bound: a small MLP trained on half of the episodes predicts the target from the receiver's decoded
  input (what its network is given, noise-free: the key's dither undone); on the other half
  I ≥ H(target) − CE(target | decoder), cross-fitted both ways, with H(target) the plug-in entropy of all samples
  (biased low, so conservative). Any decoder gives a lower bound (cross entropy ≥ conditional entropy); the
  estimate falls short of the truth by the decoder's excess held-out loss (O(parameters / samples) for a decoder
  that can represent the posterior; what limits it is the number of episodes per target value, so a 100-cell goal
  wants 1000 episodes), and an independent message gives ≈ 0 (slightly negative). The decoder's output is
  calibrated on held-out training episodes (temperature, and a mix with the prior that caps the loss of a
  confident mistake). The standard error is over episodes of the per-sample gains. ``bits_used``'s second term is
  the difference of two held-out decoders (with and without the message, both given the target): not a strict
  bound, off by the difference of their excess losses.

``commgrid analyze MODEL`` prints the report and writes a plot (:func:`add_analyze_parser`, :func:`run_analyze`).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

import commgrid
from baselines.evaluation import Predictor
from baselines.threads import torch_threads
from commgrid._io import atomic_open
from wrappers._checks import check_int, check_seed, positive_int
from wrappers.routing import route, sender_index
from wrappers.vector import VectorCommChannel

__all__ = [
    "DecoderConfig",
    "Estimate",
    "MessageSamples",
    "ProtocolReport",
    "add_analyze_parser",
    "analyze_samples",
    "collect_messages",
    "decoder_information",
    "entropy",
    "mutual_information",
    "plot_protocol_report",
    "protocol_report",
    "run_analyze",
]

JACKKNIFE_BLOCKS = 20
REAL_BINS = 16  # an analog message element is binned into this many equal intervals of [0, 1] for its entropy


@dataclass(frozen=True)
class Estimate:
    """A bias-corrected estimate in bits and its standard error.

    Example:
        >>> str(Estimate(6.5, 0.04))
        '6.50 ± 0.04'
    """

    value: float
    se: float

    def __str__(self) -> str:
        return f"{self.value:.2f} ± {self.se:.2f}"

    def as_dict(self) -> dict[str, float]:
        """``{"value": ..., "se": ...}``."""
        return {"value": self.value, "se": self.se}


# ---------------------------------------------------------------------------------------------------------------
# plug-in estimators with the block jackknife
# ---------------------------------------------------------------------------------------------------------------
def _codes(values: np.ndarray) -> np.ndarray:
    """Dense integer codes 0..S-1 of the rows of ``values`` (n,) or (n, d): a hash of each whole row."""
    values = np.asarray(values)
    if values.ndim == 1:
        return np.unique(values, return_inverse=True)[1].reshape(-1)
    return np.unique(values.reshape(len(values), -1), axis=0, return_inverse=True)[1].reshape(-1)


def _blocks(groups: np.ndarray, n_blocks: int = JACKKNIFE_BLOCKS) -> tuple[np.ndarray, int]:
    """Assign whole groups (episodes) to at most ``n_blocks`` blocks; returns (block of every sample, blocks)."""
    episodes = _codes(groups)
    n = min(n_blocks, int(episodes.max()) + 1)
    return episodes % n, n


def _entropy_rows(counts: np.ndarray) -> np.ndarray:
    """Plug-in entropy in bits of every row of a count array (..., S)."""
    counts = counts.astype(np.float64)
    total = counts.sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        xlogx = np.where(counts > 0, counts * np.log2(np.where(counts > 0, counts, 1)), 0.0).sum(-1)
        return np.where(total > 0, np.log2(np.where(total > 0, total, 1)) - xlogx / np.where(total > 0, total, 1), 0.0)


def _jackknife(statistic: Callable[..., np.ndarray], variables: Sequence[np.ndarray], groups: np.ndarray) -> Estimate:
    """Delete-one-block jackknife of a statistic of count vectors: bias-corrected value and standard error.

    ``statistic(*counts)`` maps one count array (..., S_v) per variable to values (...); it is evaluated on all samples
    and with each block of episodes left out, from counts (no resampling loop over the data).
    """
    block, n_blocks = _blocks(groups)
    totals, left_out = [], []
    for values in variables:
        codes = _codes(values)
        size = int(codes.max()) + 1 if len(codes) else 1
        per_block = np.bincount(block * size + codes, minlength=n_blocks * size).reshape(n_blocks, size)
        total = per_block.sum(0)
        totals.append(total)
        left_out.append(total[None] - per_block)
    full = float(statistic(*totals))
    if n_blocks < 2:
        return Estimate(full, math.nan)
    partial = statistic(*left_out)
    mean = partial.mean()
    value = n_blocks * full - (n_blocks - 1) * mean
    se = math.sqrt((n_blocks - 1) / n_blocks * float(((partial - mean) ** 2).sum()))
    return Estimate(float(value), se)


def entropy(values: np.ndarray, groups: np.ndarray) -> Estimate:
    """Entropy in bits of discrete ``values`` (one row per sample, a row is one symbol), jackknifed over episodes.

    Args:
        values: (n,) or (n, d) integers; a row of d symbols is one value.
        groups: (n,) the episode of every sample (blocks of whole episodes are left out).

    Example:
        >>> rng = np.random.default_rng(0)
        >>> estimate = entropy(rng.integers(0, 4, 4000), np.arange(4000))
        >>> abs(estimate.value - 2.0) < 4 * estimate.se + 0.01
        True
    """
    values, groups = _check_samples(values, groups)
    return _jackknife(_entropy_rows, [values], groups)


def mutual_information(x: np.ndarray, y: np.ndarray, groups: np.ndarray) -> Estimate:
    """Plug-in I(x; y) = H(x) + H(y) − H(x, y) in bits, jackknifed over blocks of episodes.

    Args:
        x: (n,) or (n, d) integers (a row is one value).
        y: (n,) or (n, d) integers.
        groups: (n,) the episode of every sample.

    Example:
        >>> rng = np.random.default_rng(0)
        >>> goal = rng.integers(0, 8, 4000)
        >>> round(mutual_information(goal, goal, np.arange(4000)).value, 2)
        3.0
    """
    x, groups = _check_samples(x, groups)
    y, _ = _check_samples(y, groups)
    joint = np.concatenate([_codes(x)[:, None], _codes(y)[:, None]], axis=1)
    return _jackknife(lambda cx, cy, cxy: _entropy_rows(cx) + _entropy_rows(cy) - _entropy_rows(cxy),
                      [x, y, joint], groups)


def _check_samples(values: np.ndarray, groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    values, groups = np.asarray(values), np.asarray(groups)
    if values.ndim not in (1, 2) or len(values) == 0:
        raise ValueError(f"values must be a non-empty (n,) or (n, d) array, got shape {values.shape}")
    if groups.shape != (len(values),):
        raise ValueError(f"groups must have shape ({len(values)},), one episode per sample, got {groups.shape}")
    return values, groups


# ---------------------------------------------------------------------------------------------------------------
# decoder lower bound
# ---------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DecoderConfig:
    """The decoder of :func:`decoder_information`: one hidden layer, full-batch Adam with weight decay, stopped early
    at the lowest loss on ``validation_fraction`` of the training episodes (checked every ``check_every`` steps).
    At most ``max_samples`` messages, drawn uniformly, are decoded: the bound is their mean, an unbiased estimate of
    the mean over all messages (what limits the decoder is the number of episodes per target value, not of
    messages)."""

    hidden: int = 128
    steps: int = 400
    learning_rate: float = 1e-2
    weight_decay: float = 1e-4
    check_every: int = 10
    validation_fraction: float = 0.2
    max_samples: int = 12_000


def _one_hot(values: np.ndarray) -> np.ndarray:
    codes = _codes(values)
    out = np.zeros((len(codes), int(codes.max()) + 1), dtype=np.float32)
    out[np.arange(len(codes)), codes] = 1.0
    return out


def _fit_log_likelihood(x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, y_test: np.ndarray,
                        n_classes: int, generator: torch.Generator, config: DecoderConfig,
                        validation: np.ndarray) -> np.ndarray:
    """Train the MLP decoder on (x_train, y_train); return log2 q(y | x) of every test sample.

    ``validation`` (bool per training sample) marks whole episodes kept out of the fit: the weights with the lowest
    validation loss are kept (early stopping), so an uninformative input ends near the prior instead of overfitting,
    and the output's temperature and a mix with the prior are chosen on them too (:func:`_calibrate`).
    """
    # standardise on the training half; a feature constant there (a cell never seen in training) is not amplified
    mean, spread = x_train.mean(0), x_train.std(0)
    scale = np.where(spread > 1e-3, spread, 1.0)
    x_all = torch.from_numpy(((x_train - mean) / scale).astype(np.float32))
    xs, xv = x_all[~validation], x_all[validation]
    xt = torch.from_numpy(((x_test - mean) / scale).astype(np.float32))
    ys, yv, yt = (torch.from_numpy(y) for y in (y_train[~validation], y_train[validation], y_test))
    width = xs.shape[1]
    w1 = (torch.randn(width, config.hidden, generator=generator) * math.sqrt(2.0 / max(width, 1))).requires_grad_()
    b1 = torch.zeros(config.hidden, requires_grad=True)
    w2 = (torch.randn(config.hidden, n_classes, generator=generator) * 0.01).requires_grad_()
    # the output bias starts at the training prior, so the decoder begins where the no-message baseline is
    prior = np.bincount(y_train, minlength=n_classes) + 0.5
    b2 = torch.from_numpy(np.log(prior / prior.sum()).astype(np.float32)).requires_grad_()
    params = [w1, b1, w2, b2]
    optimizer = torch.optim.Adam(params, lr=config.learning_rate, weight_decay=config.weight_decay)

    def logits(x: torch.Tensor) -> torch.Tensor:
        return torch.relu(x @ w1 + b1) @ w2 + b2

    best, best_params = math.inf, [p.detach().clone() for p in params]
    for step in range(config.steps + 1):
        if step % config.check_every == 0 or step == config.steps:
            with torch.no_grad():
                loss = float(torch.nn.functional.cross_entropy(logits(xv), yv)) if len(yv) else -step
            if loss < best:
                best, best_params = loss, [p.detach().clone() for p in params]
        if step == config.steps:
            break
        optimizer.zero_grad()
        torch.nn.functional.cross_entropy(logits(xs), ys).backward()
        optimizer.step()
    with torch.no_grad():
        for param, kept in zip(params, best_params):
            param.copy_(kept)
        prior_log = torch.from_numpy(np.log(prior / prior.sum()).astype(np.float32))
        temperature, mix = _calibrate(logits(xv), yv, prior_log) if len(yv) else (1.0, 0.0)
        log_q = _calibrated_log_q(logits(xt), prior_log, temperature, mix).gather(1, yt[:, None]).squeeze(1)
    return log_q.numpy().astype(np.float64) / math.log(2)


TEMPERATURES = (0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0)
PRIOR_MIXES = (0.0, 0.003, 0.01, 0.03, 0.1, 0.3)


def _calibrated_log_q(logits: torch.Tensor, prior_log: torch.Tensor, temperature: float, mix: float) -> torch.Tensor:
    """log((1 − mix)·softmax(logits / temperature) + mix·prior): still a distribution, so still a valid bound."""
    log_q = torch.log_softmax(logits / temperature, dim=-1)
    if mix == 0.0:
        return log_q
    return torch.logaddexp(log_q + math.log1p(-mix), prior_log + math.log(mix))


def _calibrate(logits: torch.Tensor, y: torch.Tensor, prior_log: torch.Tensor) -> tuple[float, float]:
    """The temperature and prior mix with the lowest validation loss: a decoder that is sharp and sometimes wrong
    loses tens of bits on a few samples, and mixing in the prior caps that loss at log2 of the prior's odds."""
    best = (math.inf, 1.0, 0.0)
    for temperature in TEMPERATURES:
        for mix in PRIOR_MIXES:
            loss = float(-_calibrated_log_q(logits, prior_log, temperature, mix).gather(1, y[:, None]).mean())
            best = min(best, (loss, temperature, mix))
    return best[1], best[2]


def _decoder_gains(features: np.ndarray, target: np.ndarray, groups: np.ndarray, condition: np.ndarray | None,
                   seed: int, config: DecoderConfig) -> np.ndarray:
    """Per-sample held-out gain log2 q(y | m, c) − log2 q(y | c), cross-fitted over two halves of the episodes."""
    y = _codes(target)
    n_classes = int(y.max()) + 1
    if condition is None and (np.asarray(features) == np.asarray(features)[:1]).all():
        return np.zeros(len(y))  # a constant message carries nothing, exactly
    episodes = _codes(groups)
    rng = np.random.default_rng(seed)
    order = rng.permutation(int(episodes.max()) + 1)
    fold = order[episodes] % 2
    # a random validation_fraction of the episodes of each training half stops its fit early
    validation_episode = rng.random(int(episodes.max()) + 1) < config.validation_fraction
    features = np.asarray(features, dtype=np.float32).reshape(len(y), -1)
    generator = torch.Generator().manual_seed(seed)
    cond = None if condition is None else _one_hot(condition)
    with_message = features if cond is None else np.concatenate([features, cond], axis=1)
    gains = np.zeros(len(y))
    with torch_threads(1):
        for held_out in (0, 1):
            train, test = fold != held_out, fold == held_out
            if not train.any() or not test.any():
                raise ValueError("decoder_information needs samples from at least two episodes")
            validation = validation_episode[episodes[train]]
            ll_message = _fit_log_likelihood(with_message[train], y[train], with_message[test], y[test], n_classes,
                                             generator, config, validation)
            if cond is None:  # the baseline without the message: the prior of all samples (never above H(y))
                ll_base = np.log2(np.bincount(y, minlength=n_classes) / len(y))[y[test]]
            else:
                ll_base = _fit_log_likelihood(cond[train], y[train], cond[test], y[test], n_classes, generator,
                                              config, validation)
            gains[test] = ll_message - ll_base
    return gains


def _subsample(n: int, seed: int, config: DecoderConfig) -> np.ndarray:
    """Indices of at most ``config.max_samples`` of ``n`` samples, drawn uniformly without replacement, sorted."""
    if n <= config.max_samples:
        return np.arange(n)
    return np.sort(np.random.default_rng([seed, 1]).choice(n, config.max_samples, replace=False))


def _cluster_mean(values: np.ndarray, groups: np.ndarray) -> Estimate:
    """Mean of per-sample values with its standard error over clusters (episodes)."""
    episodes = _codes(groups)
    n, n_clusters = len(values), int(episodes.max()) + 1
    mean = float(values.mean())
    if n_clusters < 2:
        return Estimate(mean, math.nan)
    residual = np.bincount(episodes, weights=values - mean, minlength=n_clusters)
    se = math.sqrt(n_clusters / (n_clusters - 1) * float((residual**2).sum())) / n
    return Estimate(mean, se)


def decoder_information(features: np.ndarray, target: np.ndarray, groups: np.ndarray,
                        condition: np.ndarray | None = None, seed: int = 0,
                        config: DecoderConfig | None = None) -> Estimate:
    """Held-out decoder lower bound on I(target; features | condition) in bits.

    Two halves of the episodes take turns: an MLP trained on one half predicts the target from the features (and the
    condition, one-hot); on the other half the bound is the mean of log2 q(target | features, condition) −
    log2 q(target | condition), the second from the training half's prior (no condition) or from the same MLP given
    the condition only. Cross entropy is never below the conditional entropy, so the mean is a lower bound up to
    its sampling error; its standard error is over episodes.

    Args:
        features: (n, d) floats (or ints) that the decoder reads: a whole message per row.
        target: (n,) discrete values to predict.
        groups: (n,) the episode of every sample.
        condition: optional (n,) discrete values both decoders are given.
        seed: seeds the split and the decoder's initial weights.
        config: the decoder's size and training.

    Example:
        >>> rng = np.random.default_rng(0)
        >>> goal = rng.integers(0, 4, 2000)
        >>> estimate = decoder_information(goal[:, None], goal, np.arange(2000))
        >>> abs(estimate.value - 2.0) < 0.1
        True
    """
    features = np.asarray(features)
    target, groups = _check_samples(target, groups)
    if features.shape[0] != len(target):
        raise ValueError(f"features must have one row per sample ({len(target)}), got shape {features.shape}")
    if condition is not None:
        condition, _ = _check_samples(condition, groups)
    check_seed("seed", seed)
    config = config or DecoderConfig()
    keep = _subsample(len(target), seed, config)
    gains = _decoder_gains(features[keep], target[keep], groups[keep],
                           None if condition is None else condition[keep], seed, config)
    return _cluster_mean(gains, groups[keep])


# ---------------------------------------------------------------------------------------------------------------
# recording messages
# ---------------------------------------------------------------------------------------------------------------
@dataclass
class MessageSamples:
    """Every message a model sent on every link, one row per (step, world, receiver, sender slot).

    Args:
        symbols: (n, L) int the sender's channel symbols (decrypted for ``noisy_dither``; for an analog link the
            elements binned into :data:`REAL_BINS` intervals).
        features: (n, D) float the receiver's decoded input from the sent message (noise-free).
        received_features: (n, D) float the same from what the channel delivered.
        target: (n,) int what the sender knows that the receiver needs (see the module docstring).
        own_cell: (n,) int the sender's cell when it sent.
        episode: (n,) int the episode (unique over worlds).
        step: (n,) int the step within the episode.
        levels: symbols per element (2 for raw bits; None for an analog link).
        bits_available: channel bits per message.
        estimator: the model's estimator name ("bits" for a model that is not a DiffComm).
    """

    symbols: np.ndarray
    features: np.ndarray
    received_features: np.ndarray
    target: np.ndarray
    own_cell: np.ndarray
    episode: np.ndarray
    step: np.ndarray
    levels: int | None
    bits_available: float
    estimator: str

    def __len__(self) -> int:
        return len(self.target)


class _MessageView:
    """Reads one predict() call's messages: channel symbols per sender and decoded inputs per link."""

    def __init__(self, model: Any, num_agents: int, message_bits: int) -> None:
        from baselines.codec import bits_per_symbol

        est = getattr(model, "estimator", None)
        self.model, self.est, self.k, self.bits = model, est, num_agents, message_bits
        if est is None:  # any other predictor: its message is its bits
            self.name, self.levels, self.width, self.available = "bits", 2, 1, float(message_bits)
            return
        self.name = est.name
        if not est.uses_bit_channel:
            self.levels, self.width = None, 0
            self.available = math.inf if est.name == "real" else 0.0
            return
        # a channel symbol is an element's bits (one bit each for reinforce, whose bits are independent)
        self.width = getattr(est, "symbol_bits", bits_per_symbol(est.levels))
        self.levels = min(est.levels, 2**self.width)
        self.available = float(est.bits)

    def read(self, message: np.ndarray, state: Any) -> tuple[np.ndarray, np.ndarray, Callable]:
        """(symbols (N, K, L), features (N, K, K-1, D), decode(received bits) -> (N, K, K-1, D))."""
        n = message.shape[0]
        if self.est is None:
            def decode_bits(bits: np.ndarray) -> np.ndarray:
                return np.asarray(bits, dtype=np.float32).reshape(n, self.k, self.k - 1, -1)

            return message.astype(np.int64), route(message.astype(np.float32)), decode_bits
        from baselines.estimators import KeyContext

        est = self.est
        # the context the message was encoded with: predict() returns the state of the next step
        ctx = KeyContext(self.model.key, state.episode, np.maximum(state.step - 1, 0), training=False)
        if not est.uses_bit_channel:
            with torch.no_grad():
                features = est.decode(state.sent, None, ctx).numpy().reshape(n, self.k, self.k - 1, -1)
            symbols = np.clip((state.sent.numpy() * REAL_BINS).astype(np.int64), 0, REAL_BINS - 1)
            if est.name == "none":
                symbols = np.zeros_like(symbols)
            return symbols, features, lambda _bits: features

        def decode(bits: np.ndarray) -> np.ndarray:
            received = np.asarray(bits, dtype=bool).reshape(n, self.k, -1)
            with torch.no_grad():
                return est.decode_bits(received, ctx).numpy().reshape(n, self.k, self.k - 1, -1)

        sent = route(message).reshape(n, self.k, -1)
        return self._symbols(message, ctx), decode(sent), decode

    def _symbols(self, message: np.ndarray, ctx: Any) -> np.ndarray:
        from baselines.codec import bits_to_symbols, inverse_permutation

        est = self.est
        symbols = bits_to_symbols(message, self.width, message.shape[-1] // self.width)
        symbols = np.minimum(symbols, self.levels - 1)  # unused codes read as the top level, as the decoder does
        codec = getattr(est, "codec", None)
        if codec is not None and codec.encrypt:  # what the receiver reads with the key: the plain sector
            perm = ctx.key.permutation(ctx.episode, ctx.step, self.k, est.message_length, est.levels)
            inverse = inverse_permutation(perm).numpy()
            symbols = np.take_along_axis(inverse, symbols[..., None], axis=-1)[..., 0]
        return symbols


def collect_messages(model: Predictor, env: str | VectorCommChannel, n_episodes: int = 500, seed: int = 0,
                     n_envs: int = 32, deterministic: bool = False, **env_kwargs: Any) -> MessageSamples:
    """Run ``model`` decentralised for ``n_episodes`` episodes and record every message with its target.

    Args:
        model: a trained model with the trainers' ``predict`` (a ``DiffComm`` is decoded with its estimator; any
            other predictor's message is read as raw bits).
        env: a comm env id (built with ``n_envs`` worlds and ``env_kwargs``) or a VectorCommChannel.
        n_episodes: episodes to record (the first ⌈n/N⌉ of every world, as :func:`baselines.evaluate`).
        seed: seeds the env and its channel.
        n_envs: worlds run together when ``env`` is an id.
        deterministic: act greedily.
        **env_kwargs: the env's arguments when ``env`` is an id.

    Returns:
        The messages, one row per link and step.
    """
    positive_int("n_episodes", n_episodes)
    check_seed("seed", seed)
    if isinstance(env, str):
        env = commgrid.make_vector(env, positive_int("n_envs", n_envs), **env_kwargs)
    if not isinstance(env, VectorCommChannel):
        raise TypeError(f"env must be a comm env id or a wrappers.VectorCommChannel, got {type(env).__name__}")
    world, n, k = env.venv.world, env.num_envs, env.num_agents
    if k < 2:
        raise ValueError(f"a protocol needs at least 2 agents, got num_agents={k}")
    search = isinstance(world, commgrid.CoordinatedSearchWorld)
    view = _MessageView(model, k, env.message_bits)
    senders = sender_index(k)  # (K, K-1): senders[j, s] sends on receiver j's slot s
    # for search: the plane pair m of observer senders[j, s] that shows agent j
    pair_of = np.array([[1 + (j if j < i else j - 1) for i in senders[j]] for j in range(k)])
    per_world = -(-n_episodes // n)
    counts, steps = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    seen = np.zeros((n, k, k), dtype=bool)
    records: list[tuple[np.ndarray, ...]] = []
    obs, _ = env.reset(seed=seed)
    state, episode_start = None, np.ones(n, dtype=bool)
    while counts.min() < per_world:
        goal, pos = world.goal.copy(), world.pos.copy()
        if search:
            seen |= world.visible()
        action, state = model.predict(obs, state, episode_start, deterministic)
        message = np.asarray(action["message"], dtype=bool)
        symbols, features, decode = view.read(message, state)
        obs, _, terminated, truncated, info = env.step(action["action"], message)
        received = obs["messages"].astype(bool)
        if "final_index" in info:
            received[info["final_index"]] = info["final_messages"]
        received_features = decode(received)
        worlds = np.flatnonzero(counts < per_world)
        target = np.broadcast_to(goal[worlds][:, :, None], (len(worlds), k, k - 1))
        if search:
            known = seen[worlds[:, None, None], senders[None], pair_of[None]]
            target = np.where(known, target, world.size**2)
        records.append((
            symbols[worlds][:, senders].reshape(-1, symbols.shape[-1]),
            features[worlds].reshape(-1, features.shape[-1]),
            received_features[worlds].reshape(-1, features.shape[-1]),
            target.reshape(-1),
            pos[worlds][:, senders].reshape(-1),
            np.repeat(worlds * per_world + counts[worlds], k * (k - 1)),
            np.repeat(steps[worlds], k * (k - 1)),
        ))
        done = terminated | truncated
        counts += done
        steps = np.where(done, 0, steps + 1)
        seen[done] = False
        episode_start = done
    columns = [np.concatenate(column) for column in zip(*records)]
    return MessageSamples(*columns, levels=view.levels, bits_available=view.available, estimator=view.name)


# ---------------------------------------------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------------------------------------------
@dataclass
class ProtocolReport:
    """What a protocol carries, in bits, each with its standard error (see the module docstring for definitions).

    Args:
        estimator: the model's estimator name.
        samples: messages analysed (links × steps).
        episodes: episodes they came from.
        distinct_messages: distinct whole messages among them.
        bits_available: channel bits per message.
        target_entropy_bits: H(target).
        message_entropy_bits: ``{"per_element": [Estimate], "per_message": Estimate}``.
        mutual_information_bits: ``{"decoder": Estimate, "per_element": [Estimate], "message_plugin": Estimate}``
            and, when the channel is noisy, ``"decoder_received"`` (the same bound on what arrived).
        bits_used: I(message; target, sender's cell), by decoders.
    """

    estimator: str
    samples: int
    episodes: int
    distinct_messages: int
    bits_available: float
    target_entropy_bits: Estimate
    message_entropy_bits: dict[str, Any]
    mutual_information_bits: dict[str, Any]
    bits_used: Estimate
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def fraction_used(self) -> float:
        """bits_used / bits_available (0 when nothing is available)."""
        if not self.bits_available:
            return 0.0
        return self.bits_used.value / self.bits_available

    def as_dict(self) -> dict[str, Any]:
        """Plain values (JSON-ready): every Estimate as ``{"value", "se"}``."""
        def plain(value: Any) -> Any:
            if isinstance(value, Estimate):
                return value.as_dict()
            if isinstance(value, dict):
                return {key: plain(item) for key, item in value.items()}
            if isinstance(value, list):
                return [plain(item) for item in value]
            return value

        return plain({
            "estimator": self.estimator, "samples": self.samples, "episodes": self.episodes,
            "distinct_messages": self.distinct_messages, "bits_available": self.bits_available,
            "target_entropy_bits": self.target_entropy_bits, "message_entropy_bits": self.message_entropy_bits,
            "mutual_information_bits": self.mutual_information_bits, "bits_used": self.bits_used,
            "fraction_used": self.fraction_used, **self.extra,
        })

    def format(self) -> str:
        """A few lines for the terminal."""
        mi, entropy_ = self.mutual_information_bits, self.message_entropy_bits
        lines = [
            f"protocol of {self.estimator}: {self.samples:,} messages from {self.episodes:,} episodes "
            f"({self.distinct_messages:,} distinct)",
            f"bits available per message      {self.bits_available:g}",
            f"H(target) (what the receiver lacks) {self.target_entropy_bits}",
            f"message entropy, whole message  {entropy_['per_message']}   (sum over elements "
            f"{sum(e.value for e in entropy_['per_element']):.2f})",
            f"I(target; message), decoder     {mi['decoder']}",
            f"I(target; message), plug-in     {mi['message_plugin']}",
            f"sum over elements of I(target; element) {sum(e.value for e in mi['per_element']):.2f}",
        ]
        if "decoder_received" in mi:
            lines.append(f"I(target; received), decoder    {mi['decoder_received']}")
        lines.append(f"bits used (I(message; target, own cell)) {self.bits_used}"
                     + (f"  = {self.fraction_used:.0%} of the channel" if math.isfinite(self.bits_available)
                        and self.bits_available else ""))
        lines.append("per element: H " + " ".join(f"{e.value:.2f}" for e in entropy_["per_element"])
                     + " | I " + " ".join(f"{e.value:.2f}" for e in mi["per_element"]))
        return "\n".join(lines)


def analyze_samples(samples: MessageSamples, seed: int = 0, noisy: bool = False,
                    config: DecoderConfig | None = None) -> ProtocolReport:
    """Estimate the report's quantities from recorded messages (see :func:`protocol_report`).

    Args:
        samples: what :func:`collect_messages` recorded (or a synthetic protocol in the same form).
        seed: seeds the decoders.
        noisy: also bound the information in what the channel delivered.
        config: the decoders' size and training.
    """
    check_seed("seed", seed)
    config = config or DecoderConfig()
    groups, target = samples.episode, samples.target
    elements = range(samples.symbols.shape[1])
    keep = _subsample(len(target), seed, config)
    gains = _decoder_gains(samples.features[keep], target[keep], groups[keep], None, seed, config)
    position_gains = _decoder_gains(samples.features[keep], samples.own_cell[keep], groups[keep], target[keep],
                                    seed ^ 1, config)
    mi: dict[str, Any] = {
        "decoder": _cluster_mean(gains, groups[keep]),
        "per_element": [mutual_information(samples.symbols[:, i], target, groups) for i in elements],
        "message_plugin": mutual_information(samples.symbols, target, groups),
    }
    if noisy:
        mi["decoder_received"] = decoder_information(samples.received_features, target, groups, seed=seed,
                                                     config=config)
    return ProtocolReport(
        estimator=samples.estimator,
        samples=len(samples),
        episodes=len(np.unique(groups)),
        distinct_messages=int(_codes(samples.symbols).max()) + 1,
        bits_available=samples.bits_available,
        target_entropy_bits=entropy(target, groups),
        message_entropy_bits={"per_element": [entropy(samples.symbols[:, i], groups) for i in elements],
                              "per_message": entropy(samples.symbols, groups)},
        mutual_information_bits=mi,
        bits_used=_cluster_mean(gains + position_gains, groups[keep]),
    )


def protocol_report(model: Predictor, env_id: str | VectorCommChannel, n_episodes: int = 500, seed: int = 0,
                    n_envs: int = 32, deterministic: bool = False, decoder: DecoderConfig | None = None,
                    **env_kwargs: Any) -> ProtocolReport:
    """Run ``model`` for ``n_episodes`` episodes and estimate what its messages carry (see the module docstring).

    Args:
        model: a trained model with the trainers' ``predict``.
        env_id: a comm env id (built with ``n_envs`` worlds and ``env_kwargs``) or a VectorCommChannel.
        n_episodes: episodes to record (≥ 2; standard errors are over episodes: 500 give ~0.05 bits).
        seed: seeds the env, its channel and the decoders.
        n_envs: worlds run together.
        deterministic: act greedily.
        decoder: the decoders' size and training (:class:`DecoderConfig`; smaller is faster and looser).
        **env_kwargs: the env's arguments (``message_bits`` must match the model's channel; ``noise`` applies).

    Returns:
        The report: entropies, mutual informations, bits available and used, each with a standard error.

    Example:
        >>> from baselines import DiffComm
        >>> model = DiffComm("commgrid/HiddenGoalComm-v0", n_envs=4, network="tiny", seed=0, env_kwargs={"size": 3})
        >>> report = protocol_report(model, "commgrid/HiddenGoalComm-v0", n_episodes=8, size=3, max_cycles=4,
        ...                          message_bits=40)
        >>> report.bits_available, len(report.message_entropy_bits["per_element"])
        (40.0, 10)
    """
    check_int("n_episodes", n_episodes, minimum=2)
    samples = collect_messages(model, env_id, n_episodes, seed, n_envs, deterministic, **env_kwargs)
    env = env_id if isinstance(env_id, VectorCommChannel) else None
    noise = env.noise if env is not None else _noise_of(env_id, env_kwargs)
    return analyze_samples(samples, seed=seed, noisy=noise is not None, config=decoder)


def _noise_of(env_id: str, env_kwargs: dict[str, Any]) -> Any:
    return commgrid.make_vector(env_id, 1, **env_kwargs).noise


# ---------------------------------------------------------------------------------------------------------------
# plot and command line
# ---------------------------------------------------------------------------------------------------------------
def plot_protocol_report(report: ProtocolReport, path: str | Path, title: str = "") -> Path:
    """Per-element entropy and information (left) and the whole-message numbers against the channel (right).

    Args:
        report: a :func:`protocol_report`.
        path: the PNG to write (atomically).
        title: the figure's title.

    Returns:
        The written path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    entropy_, mi = report.message_entropy_bits, report.mutual_information_bits
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    index = np.arange(len(entropy_["per_element"]))
    for offset, label, estimates in ((-0.2, "H(element)", entropy_["per_element"]),
                                     (0.2, "I(target; element)", mi["per_element"])):
        left.bar(index + offset, [e.value for e in estimates], 0.4, yerr=[e.se for e in estimates], label=label)
    left.set_xlabel("message element")
    left.set_ylabel("bits")
    left.set_xticks(index)
    left.legend()
    bars = [("available", report.bits_available, 0.0), ("H(message)", entropy_["per_message"].value,
                                                          entropy_["per_message"].se),
            ("bits used", report.bits_used.value, report.bits_used.se),
            ("I(target; message)", mi["decoder"].value, mi["decoder"].se),
            ("H(target)", report.target_entropy_bits.value, report.target_entropy_bits.se)]
    finite = [value for _, value, _ in bars if math.isfinite(value)]
    top = max([*finite, 1.0]) * 1.1
    heights = [value if math.isfinite(value) else top for _, value, _ in bars]
    right.bar(range(len(bars)), heights, yerr=[se for *_, se in bars],
              color=["0.7", "C0", "C2", "C1", "C3"], hatch=None)
    for i, (_, value, _) in enumerate(bars):
        right.text(i, heights[i], "∞" if not math.isfinite(value) else f"{value:.2f}", ha="center", va="bottom")
    right.set_xticks(range(len(bars)), [label for label, *_ in bars], rotation=15)
    right.set_ylabel("bits per message")
    fig.suptitle(title or f"protocol of {report.estimator} ({report.episodes} episodes)")
    fig.tight_layout()
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=110)
    plt.close(fig)
    return path


def add_analyze_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``analyze`` command to ``commgrid``'s subparsers (``run_analyze`` is its handler).

    Args:
        subparsers: what ``ArgumentParser.add_subparsers()`` returned.

    Returns:
        The ``analyze`` parser.
    """
    from baselines.cli import _add_env_options, _positive_int

    parser = subparsers.add_parser("analyze", help="what a trained model's messages carry: entropy, information, "
                                                   "channel use")
    parser.add_argument("model", help="a model.pt (diffcomm) or model.zip (rcl)")
    _add_env_options(parser, None)
    parser.add_argument("--episodes", type=_positive_int, default=500, help="episodes recorded (default 500)")
    parser.add_argument("--seed", type=int, default=12345, help="evaluation seed")
    parser.add_argument("--deterministic", action="store_true", help="greedy actions")
    parser.add_argument("--out", default="protocol.png", help="the plot (default %(default)s)")
    parser.add_argument("--json", help="also write the report as JSON here")
    parser.set_defaults(func=run_analyze)
    return parser


def run_analyze(args: argparse.Namespace) -> int:
    """``commgrid analyze``: print the protocol report of ``args.model`` and write its plot (and JSON)."""
    from baselines.cli import load_model_and_env

    model, env_id, kwargs = load_model_and_env(args)
    report = protocol_report(model, env_id, n_episodes=max(2, args.episodes), seed=args.seed,
                             deterministic=args.deterministic, **kwargs)
    print(report.format())
    path = plot_protocol_report(report, args.out, title=f"{Path(args.model).name} on {env_id}")
    print(f"wrote {path}")
    if args.json:
        with atomic_open(args.json, "w") as handle:
            json.dump(report.as_dict(), handle, indent=2)
            handle.write("\n")
        print(f"wrote {args.json}")
    return 0
