"""Protocol analysis: the estimators on synthetic protocols with known answers, the report on models, the CLI."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

from baselines import DiffComm
from baselines.analysis import (
    DecoderConfig,
    Estimate,
    add_analyze_parser,
    collect_messages,
    decoder_information,
    entropy,
    mutual_information,
    protocol_report,
    run_analyze,
)
from wrappers import BitFlip

HIDDEN = "commgrid/HiddenGoalComm-v0"
SMALL_DECODER = DecoderConfig(hidden=32, steps=200)


def binary_entropy(p: float) -> float:
    return 0.0 if p in (0.0, 1.0) else -(p * math.log2(p) + (1 - p) * math.log2(1 - p))


def goal_bits(goal: np.ndarray, width: int) -> np.ndarray:
    return ((goal[..., None] >> np.arange(width - 1, -1, -1)) & 1).astype(bool)


def decoder_allowance(classes: int, features: int, samples: int) -> float:
    """Excess held-out log loss (bits) allowed to a decoder fit on a 0.8 share of half the independent samples: twice
    the asymptotic P / (2 n ln 2) of a model with the posterior's P = (classes − 1)(features + 1) parameters. In an
    env the independent draws of the target are the episodes × links (a goal is fixed for its episode)."""
    fitted = 0.8 * samples / 2
    return 2 * (classes - 1) * (features + 1) / (2 * fitted * math.log(2))


# ---------------------------------------------------------------------------------------------------------------
# estimators on arrays
# ---------------------------------------------------------------------------------------------------------------
def test_entropy_of_uniform_symbols_is_log_of_their_number():
    rng = np.random.default_rng(0)
    n = 4000
    estimate = entropy(rng.integers(0, 8, n), np.arange(n))
    # the jackknife removes the (m-1)/(2n ln 2) = 0.0013-bit bias; what is left is sampling error
    assert abs(estimate.value - 3.0) < 4 * estimate.se + 1e-3
    assert 0 < estimate.se < 0.02


def test_entropy_of_whole_rows_counts_joint_values():
    rng = np.random.default_rng(1)
    rows = rng.integers(0, 2, (8000, 3))
    estimate = entropy(rows, np.arange(8000))
    assert abs(estimate.value - 3.0) < 4 * estimate.se + 1e-3
    assert entropy(np.zeros((50, 3), int), np.arange(50)).value == 0.0


def test_mutual_information_of_a_copy_is_the_entropy():
    rng = np.random.default_rng(2)
    goal = rng.integers(0, 16, 6000)
    mi, h = mutual_information(goal, goal, np.arange(6000)), entropy(goal, np.arange(6000))
    assert mi.value == pytest.approx(h.value, abs=1e-9)
    assert abs(mi.value - 4.0) < 4 * mi.se + 2e-3


def test_mutual_information_of_independent_symbols_is_zero_within_its_error():
    rng = np.random.default_rng(3)
    n = 20_000
    goal, message = rng.integers(0, 16, n), rng.integers(0, 16, n)
    mi = mutual_information(message, goal, np.arange(n))
    # the plug-in bias (15·15/(2n ln 2) = 0.008 bits) is removed to first order; the second order is (225/n)² ≈ 1e-4
    assert abs(mi.value) < 4 * mi.se + 1e-3


def test_mutual_information_of_a_noisy_copy_matches_the_binary_symmetric_channel():
    rng = np.random.default_rng(4)
    n, width, p = 20_000, 4, 0.1
    goal = rng.integers(0, 2**width, n)
    received = BitFlip(p)(goal_bits(goal, width), np.random.default_rng(5))
    expected = width * (1 - binary_entropy(p))
    whole = mutual_information(received, goal, np.arange(n))
    assert abs(whole.value - expected) < 4 * whole.se + 5e-3
    for bit in range(width):  # each bit carries 1 − h(p) about the goal
        per_bit = mutual_information(received[:, bit], goal, np.arange(n))
        assert abs(per_bit.value - (1 - binary_entropy(p))) < 4 * per_bit.se + 2e-3


def test_standard_errors_count_episodes_not_samples():
    """Ten identical copies of each episode's sample carry no more information than one: the SE says so."""
    rng = np.random.default_rng(6)
    goal = rng.integers(0, 4, 500)
    message = np.where(rng.random(500) < 0.5, goal, rng.integers(0, 4, 500))
    once = mutual_information(message, goal, np.arange(500))
    repeated = mutual_information(np.repeat(message, 10), np.repeat(goal, 10), np.repeat(np.arange(500), 10))
    assert repeated.se == pytest.approx(once.se, rel=0.35)


def test_decoder_bound_of_a_copy_reaches_the_goal_entropy():
    rng = np.random.default_rng(7)
    n = 4000
    goal = rng.integers(0, 16, n)
    estimate = decoder_information(goal_bits(goal, 4).astype(np.float32), goal, np.arange(n), config=SMALL_DECODER)
    assert 4.0 - decoder_allowance(16, 4, n) <= estimate.value <= 4.0 + 4 * estimate.se + 1e-3


def test_decoder_bound_of_an_independent_message_is_zero_within_its_error():
    rng = np.random.default_rng(8)
    n = 4000
    goal, message = rng.integers(0, 16, n), rng.random((n, 4))
    estimate = decoder_information(message, goal, np.arange(n), config=SMALL_DECODER)
    assert -decoder_allowance(16, 4, n) <= estimate.value <= 4 * estimate.se


def test_decoder_bound_of_a_noisy_copy_matches_the_binary_symmetric_channel():
    rng = np.random.default_rng(9)
    n, width, p = 8000, 4, 0.1
    goal = rng.integers(0, 2**width, n)
    received = BitFlip(p)(goal_bits(goal, width), np.random.default_rng(10)).astype(np.float32)
    expected = width * (1 - binary_entropy(p))
    estimate = decoder_information(received, goal, np.arange(n), config=SMALL_DECODER)
    # a lower bound: never above the truth beyond its error, below it by at most the decoder's excess loss
    assert expected - 4 * estimate.se - decoder_allowance(16, width, n) <= estimate.value
    assert estimate.value <= expected + 4 * estimate.se


def test_decoder_bound_with_a_condition_counts_only_new_information():
    rng = np.random.default_rng(11)
    n = 4000
    goal = rng.integers(0, 8, n)
    # the message is the goal: given the goal it says nothing more
    estimate = decoder_information(goal[:, None], goal, np.arange(n), condition=goal, config=SMALL_DECODER)
    assert abs(estimate.value) <= 4 * estimate.se + decoder_allowance(8, 9, n)


@pytest.mark.parametrize(
    ("call", "error"),
    [
        (lambda: entropy(np.zeros(3), np.zeros(4)), ValueError),
        (lambda: entropy(np.zeros((0,)), np.zeros(0)), ValueError),
        (lambda: mutual_information(np.zeros(3), np.zeros(4), np.zeros(3)), ValueError),
        (lambda: decoder_information(np.zeros((3, 1)), np.zeros(4), np.zeros(4)), ValueError),
        (lambda: decoder_information(np.zeros((4, 1)), np.zeros(4), np.arange(4), seed=-1), ValueError),
        (lambda: decoder_information(np.zeros((4, 1)), np.zeros(4), np.arange(4), seed=1.5), TypeError),
    ],
    ids=["entropy-lengths", "entropy-empty", "information-lengths", "decoder-lengths", "decoder-seed-negative",
         "decoder-seed-float"],
)
def test_bad_estimator_input_is_refused(call, error):
    with pytest.raises(error):
        call()


# ---------------------------------------------------------------------------------------------------------------
# protocol_report on synthetic protocols (hidden goal 4×4: 16 goal cells, 4-bit messages)
# ---------------------------------------------------------------------------------------------------------------
SYNTHETIC_ENV = {"size": 4, "max_cycles": 6, "message_bits": 4}
REPORT = {"decoder": SMALL_DECODER, **SYNTHETIC_ENV}


class GoalTeller:
    """Both agents stay put and send the partner's goal cell (4 bits), exactly, through BitFlip(p), or not at all."""

    def __init__(self, mode: str, p: float = 0.0, seed: int = 0) -> None:
        self.mode, self.noise, self.rng = mode, BitFlip(p), np.random.default_rng(seed)

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        grid = obs["observation"]  # (N, K, C, S, S); hidden goal's plane 1 is the other agent's goal
        n, k = grid.shape[:2]
        bits = goal_bits(grid[:, :, 1].reshape(n, k, -1).argmax(-1), 4)
        if self.mode == "noisy":
            bits = self.noise(bits, self.rng)
        elif self.mode == "independent":
            bits = self.rng.random(bits.shape) < 0.5
        return {"action": np.zeros((n, k), dtype=np.int64), "message": bits}, None


def test_collected_targets_are_the_receivers_goals():
    samples = collect_messages(GoalTeller("copy"), HIDDEN, n_episodes=16, seed=0, n_envs=4, **SYNTHETIC_ENV)
    assert len(samples) == 16 * 6 * 2  # episodes × steps × links
    decoded = samples.symbols @ (1 << np.arange(3, -1, -1))
    assert np.array_equal(decoded, samples.target)
    assert samples.bits_available == 4.0 and samples.levels == 2
    assert np.array_equal(np.bincount(samples.step), np.full(6, 32))


def test_report_of_a_copy_of_the_goal_carries_the_goal_entropy():
    n = 600
    report = protocol_report(GoalTeller("copy"), HIDDEN, n_episodes=n, seed=0, **REPORT)
    h = report.target_entropy_bits
    assert abs(h.value - 4.0) < 4 * h.se + 0.01
    mi = report.mutual_information_bits
    assert h.value - decoder_allowance(16, 4, 2 * report.episodes) - 4 * mi["decoder"].se <= mi["decoder"].value
    assert mi["decoder"].value <= h.value + 4 * mi["decoder"].se
    assert mi["message_plugin"].value == pytest.approx(h.value, abs=1e-9)
    for element in mi["per_element"]:
        assert abs(element.value - 1.0) < 4 * element.se + 0.01
    assert report.message_entropy_bits["per_message"].value == pytest.approx(h.value, abs=1e-9)
    assert report.bits_available == 4.0
    # the senders stay put, so the message says nothing about their cell beyond the goal
    assert abs(report.bits_used.value - mi["decoder"].value) < 4 * report.bits_used.se + 0.1


def test_report_of_an_independent_message_carries_nothing():
    report = protocol_report(GoalTeller("independent"), HIDDEN, n_episodes=400, seed=1, **REPORT)
    mi = report.mutual_information_bits
    assert -decoder_allowance(16, 4, 2 * report.episodes) <= mi["decoder"].value <= 4 * mi["decoder"].se
    assert abs(mi["message_plugin"].value) < 4 * mi["message_plugin"].se + 0.01
    assert abs(report.message_entropy_bits["per_message"].value - 4.0) < 0.02


@pytest.mark.parametrize("p", [0.05, 0.2])
def test_report_of_a_noisy_copy_matches_the_binary_symmetric_channel(p):
    report = protocol_report(GoalTeller("noisy", p=p), HIDDEN, n_episodes=600, seed=2, **REPORT)
    expected = 4 * (1 - binary_entropy(p))
    mi = report.mutual_information_bits
    assert abs(mi["message_plugin"].value - expected) < 4 * mi["message_plugin"].se + 0.01
    decoder = mi["decoder"]
    assert expected - decoder_allowance(16, 4, 2 * report.episodes) - 4 * decoder.se <= decoder.value
    assert decoder.value <= expected + 4 * decoder.se


def test_report_through_a_noisy_channel_bounds_what_arrives():
    p = 0.1
    report = protocol_report(GoalTeller("copy"), HIDDEN, n_episodes=600, seed=3, noise=BitFlip(p), **REPORT)
    mi = report.mutual_information_bits
    expected = 4 * (1 - binary_entropy(p))
    received = mi["decoder_received"]
    assert expected - decoder_allowance(16, 4, 2 * report.episodes) - 4 * received.se <= received.value
    assert received.value <= expected + 4 * received.se
    assert mi["decoder"].value > received.value + 1.0  # what was sent still carries the whole goal


def test_no_communication_model_carries_nothing():
    model = DiffComm(HIDDEN, estimator="none", n_envs=4, network="tiny", seed=0, env_kwargs={"size": 3})
    report = protocol_report(model, HIDDEN, n_episodes=40, seed=0, size=3, max_cycles=8, decoder=SMALL_DECODER)
    assert report.bits_available == 0.0
    assert report.mutual_information_bits["decoder"].value == pytest.approx(0.0, abs=1e-6)
    assert report.message_entropy_bits["per_message"].value == 0.0
    assert report.distinct_messages == 1


@pytest.mark.parametrize(("estimator", "env", "available"), [
    ("dither", HIDDEN, 40.0),
    ("noisy_dither", "commgrid/HiddenGoalNoisyComm-v0", 40.0),
    ("real", HIDDEN, math.inf),
])
def test_report_reads_every_estimator(estimator, env, available):
    model = DiffComm(env, estimator=estimator, n_envs=4, network="tiny", seed=0, env_kwargs={"size": 3})
    report = protocol_report(model, env, n_episodes=12, seed=0, size=3, max_cycles=6, decoder=SMALL_DECODER,
                             message_bits=model.env.message_bits)
    assert report.bits_available == available
    levels = 16
    for element in report.message_entropy_bits["per_element"]:
        assert -0.1 <= element.value <= math.log2(levels) + 0.1
    assert ("decoder_received" in report.mutual_information_bits) == (env != HIDDEN)
    json.dumps(report.as_dict())


def test_noisy_dither_symbols_are_read_decrypted():
    """An encrypted message read without the key looks uniform; decrypted, a constant intention stays constant."""
    model = DiffComm("commgrid/HiddenGoalNoisyComm-v0", estimator="noisy_dither", n_envs=4, network="tiny", seed=0,
                     env_kwargs={"size": 3})
    for param in model.actor.parameters():  # weights 0 and biases 1: every z is the same vector
        param.data.fill_(1.0 if param.ndim == 1 else 0.0)
    samples = collect_messages(model, "commgrid/HiddenGoalNoisyComm-v0", n_episodes=8, seed=0, n_envs=4, size=3,
                               max_cycles=6)
    # the dither moves a constant angle across at most two adjacent sectors
    assert all(len(np.unique(samples.symbols[:, element])) <= 2 for element in range(10))


def test_protocol_report_refuses_bad_arguments():
    with pytest.raises(ValueError, match="n_episodes"):
        protocol_report(GoalTeller("copy"), HIDDEN, n_episodes=1, **REPORT)
    with pytest.raises(TypeError, match="n_episodes"):
        protocol_report(GoalTeller("copy"), HIDDEN, n_episodes=2.5, **REPORT)
    with pytest.raises(TypeError, match="env"):
        collect_messages(GoalTeller("copy"), object(), n_episodes=2)


def test_estimate_prints_with_its_error():
    assert str(Estimate(1.234, 0.05)) == "1.23 ± 0.05"


# ---------------------------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------------------------
def test_analyze_command_prints_the_report_and_writes_the_plot(tmp_path, capsys):
    model = DiffComm(HIDDEN, estimator="dither", n_envs=4, network="tiny", seed=0, env_kwargs={"size": 3})
    model_path = model.save(tmp_path / "model.pt")
    parser = argparse.ArgumentParser()
    add_analyze_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["analyze", str(model_path), "--episodes", "12", "--max-cycles", "6",
                              "--out", str(tmp_path / "protocol.png"), "--json", str(tmp_path / "protocol.json")])
    assert args.func is run_analyze
    assert run_analyze(args) == 0
    out = capsys.readouterr().out
    assert "I(target; message), decoder" in out and "bits available per message      40" in out
    assert (tmp_path / "protocol.png").read_bytes()[:4] == b"\x89PNG"
    report = json.loads((tmp_path / "protocol.json").read_text())
    assert report["bits_available"] == 40.0 and report["estimator"] == "dither"
    assert set(report["mutual_information_bits"]["decoder"]) == {"value", "se"}


def test_analyze_command_applies_noise_option(tmp_path, capsys):
    model = DiffComm(HIDDEN, estimator="dither", n_envs=4, network="tiny", seed=0, env_kwargs={"size": 3})
    model_path = model.save(tmp_path / "model.pt")
    parser = argparse.ArgumentParser()
    add_analyze_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["analyze", str(model_path), "--episodes", "6", "--max-cycles", "4", "--noise",
                              "bitflip:0.2", "--out", str(tmp_path / "p.png")])
    assert run_analyze(args) == 0
    assert "I(target; received), decoder" in capsys.readouterr().out


def test_search_targets_are_the_goals_the_sender_has_seen():
    env = "commgrid/CoordinatedSearchComm-v0"
    samples = collect_messages(GoalTeller("independent"), env, n_episodes=8, seed=0, n_envs=4, size=4, max_cycles=6,
                               message_bits=4)
    unseen = 16  # size²: the sender has not seen the receiver's goal yet
    assert set(np.unique(samples.target)) <= set(range(17))
    assert (samples.target == unseen).any() and (samples.target < unseen).any()
    # once seen, a goal stays known until the episode ends
    for episode in np.unique(samples.episode):
        rows = samples.episode == episode
        for link in range(2):
            known = samples.target[rows][link::2] < unseen
            assert not (np.diff(known.astype(int)) < 0).any()
