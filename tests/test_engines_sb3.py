"""examples/sb3_supersuit.py: a few SB3 PPO updates through SuperSuit, then the trained policy in PettingZoo."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")
from conftest import binomial_tolerance
from test_engines_common import assert_messages_travel, flipped_fraction, load_example, run_policy

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trained():
    example = load_example("sb3_supersuit")
    args = example.Args(size=3, max_cycles=12, message_bits=8, num_worlds=2, total_timesteps=1_000, n_steps=64,
                        batch_size=64, n_epochs=2)
    return example, args, example.train(args)


def test_trains_whole_rollouts_of_every_slot_with_a_finite_loss(trained):
    _, args, result = trained
    slots = args.num_worlds * 2  # one per agent per world
    rollout = args.n_steps * slots
    assert result.timesteps == math.ceil(args.total_timesteps / rollout) * rollout  # 4 rollouts of 256 agent-steps
    assert math.isfinite(result.loss)
    # episodes ended (at the 12-step limit or on the goals) and were counted per slot
    lengths = [episode["l"] for episode in result.model.ep_info_buffer]
    assert lengths and all(1 <= length <= args.max_cycles for length in lengths)


def test_trained_policy_sends_bits_that_arrive(trained):
    example, args, result = trained
    act = example.pettingzoo_policy(result.model)
    kwargs = args.env_kwargs()
    noise_free = example.make_pettingzoo_env(args.env_id, {**kwargs, "noise": None})
    assert assert_messages_travel(run_policy(noise_free, act, steps=50), args.message_bits) == 50 * 2 * 8
    noisy = example.make_pettingzoo_env(args.env_id, kwargs)
    # BitFlip(0.1, 0.05): 5% to 10% of the bits flip, whatever the policy sends; 100 steps, 2 receivers, 8 bits
    tolerance = binomial_tolerance(0.1, 100 * 2 * 8)
    assert 0.05 - tolerance < flipped_fraction(run_policy(noisy, act, steps=100), args.message_bits) < 0.10 + tolerance


def test_every_argument_is_a_flag():
    example = load_example("sb3_supersuit")
    args = example.parse_args(["--size", "4", "--env-id", "commgrid/CoordinatedSearchNoisyComm-v0", "--seed", "3"])
    assert args == example.Args(size=4, env_id="commgrid/CoordinatedSearchNoisyComm-v0", seed=3)
