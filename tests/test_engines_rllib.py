"""examples/rllib_ppo.py: two RLlib PPO iterations with two env-runner processes, then the trained module in
PettingZoo. Runs where ``ray[rllib]`` is installed (its own venv: .ci/engines-rllib.sh)."""

from __future__ import annotations

import math
import os

import pettingzoo
import pytest

pytest.importorskip("ray.rllib")
from test_engines_common import check_bits_arrive, check_every_argument_is_a_flag, load_example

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
    check_bits_arrive(noise_free, pettingzoo.make("parallel", args.env_id, **kwargs), act, args.message_bits)


def test_every_argument_is_a_flag():
    check_every_argument_is_a_flag("rllib_ppo")
