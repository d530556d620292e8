"""examples/rllib_ppo.py: two RLlib PPO iterations with two env-runner processes, then the trained module in
PettingZoo. Runs where ``ray[rllib]`` is installed (its own venv: .ci/engines-rllib.sh)."""

from __future__ import annotations

import math
import os

import pettingzoo
import pytest

pytest.importorskip("ray.rllib")
from conftest import binomial_tolerance
from test_engines_common import assert_messages_travel, flipped_fraction, load_example, run_policy

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trained():
    example = load_example("rllib_ppo")
    args = example.Args(size=3, max_cycles=12, message_bits=8, iterations=2, num_env_runners=2,
                        rollout_fragment_length=64, train_batch_size=256, minibatch_size=64, num_epochs=2)
    return example, args, example.train(args)


def test_two_iterations_on_two_env_runner_processes(trained):
    _, args, result = trained
    assert result.env_steps == [256, 512]  # train_batch_size env steps per iteration
    assert all(math.isfinite(loss) for loss in result.losses)
    assert len(set(result.env_runner_pids)) == 2 and os.getpid() not in result.env_runner_pids
    # episodes end within the 12-step limit
    assert all(1 <= length <= args.max_cycles for length in result.episode_lengths)


def test_trained_module_sends_bits_that_arrive(trained):
    example, args, result = trained
    kwargs = args.env_kwargs()
    noise_free = pettingzoo.make("parallel", args.env_id, **kwargs, noise=None)
    act = example.pettingzoo_policy(result.module, noise_free)
    assert assert_messages_travel(run_policy(noise_free, act, steps=50), args.message_bits) == 50 * 2 * 8
    noisy = pettingzoo.make("parallel", args.env_id, **kwargs)
    # BitFlip(0.1, 0.05): 5% to 10% of the bits flip, whatever the policy sends; 100 steps, 2 receivers, 8 bits
    tolerance = binomial_tolerance(0.1, 100 * 2 * 8)
    assert 0.05 - tolerance < flipped_fraction(run_policy(noisy, act, steps=100), args.message_bits) < 0.10 + tolerance


def test_every_argument_is_a_flag():
    example = load_example("rllib_ppo")
    args = example.parse_args(["--size", "4", "--env-id", "commgrid/CoordinatedSearchNoisyComm-v0", "--seed", "3"])
    assert args == example.Args(size=4, env_id="commgrid/CoordinatedSearchNoisyComm-v0", seed=3)
