"""examples/sb3_supersuit.py: a few SB3 PPO updates through SuperSuit, then the trained policy in PettingZoo."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")
from test_engines_common import check_bits_arrive, check_every_argument_is_a_flag, load_example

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
    kwargs = args.env_kwargs()
    act = example.pettingzoo_policy(result.model)
    check_bits_arrive(example.make_pettingzoo_env(args.env_id, {**kwargs, "noise": None}),
                      example.make_pettingzoo_env(args.env_id, kwargs), act, args.message_bits)


def test_every_argument_is_a_flag():
    check_every_argument_is_a_flag("sb3_supersuit")
