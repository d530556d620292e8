"""examples/torchrl_ppo.py: a few PPO iterations under TorchRL's collector, then the trained actor in PettingZoo."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("torchrl")
from test_engines_common import check_bits_arrive, check_every_argument_is_a_flag, load_example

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
    kwargs = args.env_kwargs()
    act = example.pettingzoo_policy(result.actor)
    check_bits_arrive(example.make_pettingzoo_env(args.env_id, {**kwargs, "noise": None}),
                      example.make_pettingzoo_env(args.env_id, kwargs), act, args.message_bits)


def test_every_argument_is_a_flag():
    check_every_argument_is_a_flag("torchrl_ppo")
