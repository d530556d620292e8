"""examples/torchrl_ppo.py: a few PPO iterations under TorchRL's collector, then the trained actor in PettingZoo."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("torchrl")
from conftest import binomial_tolerance
from test_engines_common import (
    assert_messages_travel,
    flipped_fraction,
    load_example,
    run_policy,
)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trained():
    example = load_example("torchrl_ppo")
    args = example.Args(size=3, max_cycles=12, message_bits=8, total_frames=1_200, frames_per_batch=400,
                        num_epochs=2, minibatch_size=100)
    return example, args, example.train(args)


def test_trains_the_requested_env_steps_with_finite_losses(trained):
    _, args, result = trained
    assert result.env_steps == args.total_frames
    updates = (args.total_frames // args.frames_per_batch) * args.num_epochs * (args.frames_per_batch // 100)
    assert len(result.losses) == updates
    assert all(math.isfinite(loss) for loss in result.losses)
    # an agent's step reward is in [-0.5, 0] and the team reward sums two agents: in [-1, 0] per agent-step
    assert all(-1.0 - 1e-6 <= reward <= 0 for reward in result.mean_rewards)


def test_trained_actor_sends_bits_that_arrive(trained):
    example, args, result = trained
    act = example.pettingzoo_policy(result.actor)
    kwargs = args.env_kwargs()
    noise_free = example.make_pettingzoo_env(args.env_id, {**kwargs, "noise": None})
    assert assert_messages_travel(run_policy(noise_free, act, steps=50), args.message_bits) == 50 * 2 * 8
    noisy = example.make_pettingzoo_env(args.env_id, kwargs)
    # BitFlip(0.1, 0.05): 5% to 10% of the bits flip, whatever the policy sends; 100 steps, 2 receivers, 8 bits
    tolerance = binomial_tolerance(0.1, 100 * 2 * 8)
    assert 0.05 - tolerance < flipped_fraction(run_policy(noisy, act, steps=100), args.message_bits) < 0.10 + tolerance


def test_every_argument_is_a_flag():
    example = load_example("torchrl_ppo")
    args = example.parse_args(["--size", "4", "--env-id", "commgrid/CoordinatedSearchNoisyComm-v0", "--seed", "3"])
    assert args == example.Args(size=4, env_id="commgrid/CoordinatedSearchNoisyComm-v0", seed=3)
