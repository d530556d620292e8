"""examples/agilerl_ippo.py: a few AgileRL IPPO updates over two env processes, then the trained agent in PettingZoo.
Runs where ``agilerl`` is installed (its own venv: .ci/engines-agilerl.sh)."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("agilerl")
from test_engines_common import check_bits_arrive, check_every_argument_is_a_flag, load_example

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trained():
    example = load_example("agilerl_ippo")
    args = example.Args(size=3, max_cycles=12, message_bits=8, num_envs=2, total_steps=768, learn_step=256,
                        batch_size=64, update_epochs=2)
    return example, args, example.train(args)


def test_trains_the_requested_env_steps_with_finite_losses(trained):
    _, args, result = trained
    assert result.env_steps == args.total_steps
    assert len(result.losses) == args.total_steps // args.learn_step
    assert all(math.isfinite(loss) for loss in result.losses)
    # 768 steps of 12-step-limited episodes in 2 envs: at least 768 / 12 episodes ended, each with a team return in
    # [-12 * 1.0, 0] (an agent's step reward is in [-0.5, 0], two agents)
    assert len(result.episode_returns) >= args.total_steps // args.max_cycles
    assert all(-12.0 - 1e-6 <= score <= 0 for score in result.episode_returns)


def test_trained_agent_sends_bits_that_arrive(trained):
    example, args, result = trained
    kwargs = args.env_kwargs()
    act = example.pettingzoo_policy(result.agent)
    check_bits_arrive(example.make_pettingzoo_env(args.env_id, {**kwargs, "noise": None}),
                      example.make_pettingzoo_env(args.env_id, kwargs), act, args.message_bits)


def test_every_argument_is_a_flag():
    check_every_argument_is_a_flag("agilerl_ippo")
