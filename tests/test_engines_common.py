"""What every engine test checks after training: the policy's actions fit the spaces and its messages travel.

The engine tests (``tests/test_engines_<library>.py``) train an example of ``examples/`` for a few iterations, then hand
the trained policy, as a function from PettingZoo observations to PettingZoo actions, to :func:`run_policy` on the
noise-free twin of the id they trained on (same spaces, no noise), and assert with :func:`assert_messages_travel`
that every bit an agent received is the bit its partner sent one step before. This module also tests that check.
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pettingzoo
import pytest
from conftest import binomial_tolerance
from gymnasium import spaces

import commgrid

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load_example(name: str) -> ModuleType:
    """Import ``examples/<name>.py`` as the module ``<name>`` (examples/ is no package)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def sent_bits(action: Any) -> np.ndarray:
    """The message bits of one agent's action: ``action["message"]`` (Dict) or ``action[1:]`` (flat)."""
    if isinstance(action, Mapping):
        return np.asarray(action["message"]).astype(np.int64)
    return np.asarray(action)[1:].astype(np.int64)


def received_bits(observation: Any, n_received: int) -> np.ndarray:
    """The received bits of one agent's observation: ``["messages"]`` (Dict) or the last ``n_received`` entries."""
    if isinstance(observation, Mapping):
        return np.asarray(observation["messages"]).astype(np.int64)
    return np.asarray(observation)[-n_received:].astype(np.int64)


def run_policy(
    env: pettingzoo.ParallelEnv, act: Callable[[dict], dict], steps: int, seed: int = 0
) -> list[tuple[dict, dict, dict]]:
    """Step ``env`` with ``act`` for ``steps`` steps (resetting as episodes end), checking every action fits its space.

    Returns:
        ``(observations, actions, next_observations)`` per step, within episodes (no step spans a reset).
    """
    transitions = []
    observations, _ = env.reset(seed=seed)
    episode = 0
    for _ in range(steps):
        actions = act(observations)
        assert set(actions) == set(env.agents)
        for agent, action in actions.items():
            assert env.action_space(agent).contains(action), f"{agent}: {action!r} not in {env.action_space(agent)}"
        next_observations, _, terminations, truncations, _ = env.step(actions)
        transitions.append((observations, actions, next_observations))
        observations = next_observations
        if not env.agents or any(terminations.values()) or any(truncations.values()):
            episode += 1
            observations, _ = env.reset(seed=seed + episode)
    return transitions


def assert_messages_travel(transitions: list[tuple[dict, dict, dict]], message_bits: int) -> int:
    """Every agent received, sender-major, exactly the bits the others sent the step before; some 0s and 1s sent.

    Returns:
        The number of bits compared.
    """
    compared = 0
    all_sent = []
    for _, actions, next_observations in transitions:
        agents = list(actions)
        n_received = (len(agents) - 1) * message_bits
        for receiver in next_observations:
            expected = np.concatenate([sent_bits(actions[sender]) for sender in agents if sender != receiver])
            np.testing.assert_array_equal(received_bits(next_observations[receiver], n_received), expected)
            compared += expected.size
        all_sent.extend(sent_bits(action) for action in actions.values())
    all_sent = np.concatenate(all_sent)
    assert 0 < all_sent.mean() < 1, "the policy sent only zeros or only ones: the check would be vacuous"
    return compared


def flipped_fraction(transitions: list[tuple[dict, dict, dict]], message_bits: int) -> float:
    """The fraction of received bits that differ from what was sent (the channel's noise)."""
    differ = total = 0
    for _, actions, next_observations in transitions:
        agents = list(actions)
        n_received = (len(agents) - 1) * message_bits
        for receiver in next_observations:
            expected = np.concatenate([sent_bits(actions[sender]) for sender in agents if sender != receiver])
            differ += int(np.count_nonzero(received_bits(next_observations[receiver], n_received) != expected))
            total += expected.size
    return differ / total


# -- the check itself ----------------------------------------------------------------------------------------------

SMALL = {"size": 3, "max_cycles": 6, "message_bits": 8}


def check_bits_arrive(noise_free: pettingzoo.ParallelEnv, noisy: pettingzoo.ParallelEnv,
                      act: Callable[[dict], dict], message_bits: int) -> None:
    """A trained policy's bits reach the partner one step late on the noise-free id, and BitFlip(0.1, 0.05) flips
    5% to 10% of them on the noisy id (100 steps, 2 receivers), whatever the policy sends."""
    assert assert_messages_travel(run_policy(noise_free, act, steps=50), message_bits) == 50 * 2 * message_bits
    tolerance = binomial_tolerance(0.1, 100 * 2 * message_bits)
    assert 0.05 - tolerance < flipped_fraction(run_policy(noisy, act, steps=100), message_bits) < 0.10 + tolerance


def check_every_argument_is_a_flag(name: str) -> None:
    """The example's command line fills its dataclass of arguments."""
    example = load_example(name)
    args = example.parse_args(["--size", "4", "--env-id", "commgrid/CoordinatedSearchNoisyComm-v0", "--seed", "3"])
    assert args == example.Args(size=4, env_id="commgrid/CoordinatedSearchNoisyComm-v0", seed=3)


def random_policy(env: pettingzoo.ParallelEnv, seed: int = 0) -> Callable[[dict], dict]:
    for agent in env.possible_agents:
        env.action_space(agent).seed(seed + env.possible_agents.index(agent))
    return lambda observations: {agent: env.action_space(agent).sample() for agent in observations}


def test_random_bits_travel_noise_free():
    env = commgrid.make_parallel("commgrid/HiddenGoalComm-v0", **SMALL)
    transitions = run_policy(env, random_policy(env), steps=40)
    assert assert_messages_travel(transitions, SMALL["message_bits"]) == 40 * 2 * 8


def test_the_check_sees_noise():
    env = commgrid.make_parallel("commgrid/HiddenGoalNoisyComm-v0", **SMALL)
    transitions = run_policy(env, random_policy(env), steps=200)
    with pytest.raises(AssertionError):
        assert_messages_travel(transitions, SMALL["message_bits"])
    # BitFlip(0.1, 0.05) on fair bits flips 7.5% of them: 200 steps, 2 receivers, 8 bits
    fraction = flipped_fraction(transitions, SMALL["message_bits"])
    assert fraction == pytest.approx(0.075, abs=binomial_tolerance(0.075, 200 * 2 * 8))


def test_the_check_reads_flat_spaces():
    from wrappers import FlattenComm

    env = FlattenComm(commgrid.make_parallel("commgrid/HiddenGoalComm-v0", **SMALL))
    assert isinstance(env.action_space("agent_0"), spaces.MultiDiscrete)
    transitions = run_policy(env, random_policy(env), steps=20)
    assert assert_messages_travel(transitions, SMALL["message_bits"]) == 20 * 2 * 8
