"""Evaluation and the robustness sweep: one evaluation per channel, in order, with common random numbers."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from baselines import DiffComm, evaluate
from baselines.evaluation import (
    EvaluationResult,
    SweepPoint,
    add_sweep_arguments,
    noise_label,
    noise_sweep,
    parse_sweep,
    plot_sweep,
    run_sweep,
    sweep_table,
)
from wrappers import BitFlip, GilbertElliott, MessageDrop

HIDDEN = "commgrid/HiddenGoalComm-v0"
TINY_ENV = {"size": 3, "max_cycles": 12}


def tiny_model(seed: int = 0) -> DiffComm:
    return DiffComm(HIDDEN, estimator="dither", n_envs=4, network="tiny", seed=seed, env_kwargs={"size": 3})


def test_sweep_returns_one_result_per_channel_in_order():
    noises = [None, BitFlip(0.1), MessageDrop(0.5), BitFlip(0.3, 0.1)]
    points = noise_sweep(tiny_model(), HIDDEN, noises, n_episodes=10, seed=3, **TINY_ENV)
    assert [point.noise for point in points] == noises
    assert [point.label for point in points] == ["none", "bitflip:0.1", "drop:0.5", "bitflip:0.3,0.1"]
    for point in points:
        assert isinstance(point.result, EvaluationResult)
        assert len(point.result.lengths) == 10


def test_sweep_at_zero_flips_equals_plain_evaluation_with_the_same_seed():
    plain = evaluate(tiny_model(), HIDDEN, n_episodes=16, seed=5, **TINY_ENV)
    swept = noise_sweep(tiny_model(), HIDDEN, [BitFlip(0.0), None], n_episodes=16, seed=5, **TINY_ENV)
    for point in swept:
        np.testing.assert_array_equal(point.result.lengths, plain.lengths)
        np.testing.assert_array_equal(point.result.rewards, plain.rewards)
        np.testing.assert_array_equal(point.result.successes, plain.successes)


def test_every_channel_starts_from_the_same_sampling_stream():
    model = tiny_model()
    first, second = noise_sweep(model, HIDDEN, [None, None], n_episodes=12, seed=1, **TINY_ENV)
    np.testing.assert_array_equal(first.result.lengths, second.result.lengths)


def test_sweep_refuses_bad_channels_and_arguments():
    model = tiny_model()
    with pytest.raises(TypeError, match=r"0\.1"):
        noise_sweep(model, HIDDEN, [0.1], n_episodes=2, **TINY_ENV)
    with pytest.raises(ValueError, match="at least one"):
        noise_sweep(model, HIDDEN, [], n_episodes=2, **TINY_ENV)
    with pytest.raises(ValueError, match="noise"):
        noise_sweep(model, HIDDEN, [None], n_episodes=2, noise=BitFlip(0.1), **TINY_ENV)
    with pytest.raises(ValueError, match="n_episodes"):
        noise_sweep(model, HIDDEN, [None], n_episodes=0, **TINY_ENV)
    with pytest.raises(TypeError, match="env_id"):
        noise_sweep(model, model.env, [None], n_episodes=2)
    with pytest.raises(ValueError, match="seed"):
        evaluate(model, HIDDEN, n_episodes=2, seed=-1, **TINY_ENV)


def test_parse_sweep_specs():
    assert [noise_label(noise) for noise in parse_sweep("bitflip:0,0.05,0.3")] == ["none", "bitflip:0.05",
                                                                                   "bitflip:0.3"]
    flips = parse_sweep("bitflip:0.05,0.3")
    assert [(f.p01, f.p10) for f in flips] == [(0.05, 0.05), (0.3, 0.3)]
    assert [noise.p for noise in parse_sweep("drop:0.1,0.2")] == [0.1, 0.2]
    mixed = parse_sweep("none;bitflip:0.1,0.05;drop:0.1+bitflip:0.05")
    assert mixed[0] is None and noise_label(mixed[1]) == "bitflip:0.1,0.05" and len(mixed) == 3
    with pytest.raises(ValueError, match="numbers"):
        parse_sweep("bitflip:0,x")
    with pytest.raises(ValueError, match="paper"):
        parse_sweep("paper;none")
    with pytest.raises(ValueError):
        parse_sweep("bitflip:1.5")
    with pytest.raises(TypeError):
        parse_sweep(0.1)


def test_table_and_plot(tmp_path):
    result = EvaluationResult(np.array([8.0, 10.0, 12.0]), np.array([-3.0, -4.0, -5.0]), np.ones(3, bool))
    points = [SweepPoint(None, result), SweepPoint(BitFlip(0.1), result)]
    table = sweep_table(points)
    assert table.splitlines()[2] == "| none | 10.00 ± 1.15 | -4.00 | 100% |"
    assert table.splitlines()[3].startswith("| bitflip:0.1 |")
    for curves in ({"a": points}, {"a": points, "b": [SweepPoint(GilbertElliott(0.1, 0.5), result)]}):
        path = plot_sweep(curves, tmp_path / "sweep.png", oracle_length=8.57)
        assert path.read_bytes()[:4] == b"\x89PNG"


def test_sweep_command_prints_the_table_and_writes_plot_and_table(tmp_path, capsys):
    from baselines.cli import _add_env_options

    path = tiny_model().save(tmp_path / "model.pt")
    parser = argparse.ArgumentParser()
    parser.add_argument("model")
    _add_env_options(parser, None)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--deterministic", action="store_true")
    add_sweep_arguments(parser)
    args = parser.parse_args([str(path), "--episodes", "6", "--max-cycles", "8", "--sweep", "bitflip:0,0.2",
                              "--sweep-out", str(tmp_path / "sweep.png")])
    assert run_sweep(args) == 0
    out = capsys.readouterr().out
    assert "| none |" in out and "| bitflip:0.2 |" in out
    assert (tmp_path / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    assert "| bitflip:0.2 |" in (tmp_path / "sweep.md").read_text()
    args = parser.parse_args([str(path), "--sweep", "bitflip:0", "--noise", "bitflip:0.1"])
    with pytest.raises(ValueError, match="--noise"):
        run_sweep(args)


@pytest.mark.slow
def test_a_noise_free_dither_model_degrades_as_the_flips_grow():
    env = {"size": 3, "max_cycles": 24}
    model = DiffComm(HIDDEN, estimator="dither", learning_rate=2e-3, seed=0, env_kwargs=env).learn(100_000)
    flips = [0.0, 0.1, 0.3, 0.5]
    points = noise_sweep(model, HIDDEN, [BitFlip(p) for p in flips], n_episodes=400, seed=0, **env)
    means = [point.result.mean_length for point in points]
    ses = [point.result.se_length for point in points]
    for (low, low_se), (high, high_se) in zip(zip(means, ses), zip(means[1:], ses[1:])):
        assert high > low - 2 * np.hypot(low_se, high_se)  # non-decreasing within the sampling error
    # at 0.5 every bit is a coin flip: the messages carry nothing, and the team is clearly slower
    assert means[-1] > means[0] + 4 * np.hypot(ses[0], ses[-1])
