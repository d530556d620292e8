"""FlattenComm: MultiDiscrete actions, Box or single-level Dict observations, API checks and validation."""

import warnings
from typing import ClassVar

import numpy as np
import pettingzoo
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.test import api_test as _aec_api_check
from pettingzoo.test import parallel_api_test as _parallel_api_check
from pettingzoo.utils import parallel_to_aec

from wrappers.comm import CommChannel
from wrappers.flatten import FlattenComm
from wrappers.noise import BitFlip


class Counter(ParallelEnv):
    """Two agents; action in Discrete(4, start=1); observation a (2, 3) float32 grid holding the step count and the
    agent's last action (and, with ``dict_obs``, also a Discrete(2) parity flag). Ends after ``max_cycles`` steps."""

    metadata: ClassVar[dict] = {"name": "counter_v0"}

    def __init__(self, dict_obs=False, box_actions=False, max_cycles=12):
        self.possible_agents = ["agent_0", "agent_1"]
        self.dict_obs = dict_obs
        self.max_cycles = max_cycles
        grid = spaces.Box(0.0, 100.0, (2, 3), np.float32)
        self._observation_space = spaces.Dict(grid=grid, parity=spaces.Discrete(2)) if dict_obs else grid
        self._action_space = spaces.Box(-1.0, 1.0, (1,), np.float32) if box_actions else spaces.Discrete(4, start=1)
        self.received_actions = []

    def observation_space(self, agent):
        return self._observation_space

    def action_space(self, agent):
        return self._action_space

    def _observe(self, last_action):
        grid = np.zeros((2, 3), np.float32)
        grid[0, 0], grid[1, 2] = self.steps, last_action
        return {"grid": grid, "parity": self.steps % 2} if self.dict_obs else grid

    def reset(self, seed=None, options=None):
        self.agents = list(self.possible_agents)
        self.steps = 0
        return {agent: self._observe(1) for agent in self.agents}, {agent: {} for agent in self.agents}

    def step(self, actions):
        self.received_actions.append(dict(actions))
        self.steps += 1
        done = self.steps >= self.max_cycles
        observations = {agent: self._observe(actions[agent]) for agent in self.agents}
        rewards = {agent: float(actions[agent]) for agent in self.agents}
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, done)
        infos = {agent: {} for agent in self.agents}
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self):
        return None

    def close(self):
        pass


# pettingzoo < 1.25's AEC api_test reads observation_space(agent)["observation"] of every Dict observation space
OLD_AEC_API_TEST = tuple(int(part) for part in pettingzoo.__version__.split(".")[:2]) < (1, 25)


def flat_action(first, bits):
    return np.array([first, *bits], dtype=np.int64)


@pytest.mark.parametrize("observation", ["box", "dict"])
@pytest.mark.parametrize("dict_obs", [False, True])
@pytest.mark.parametrize("noisy", [False, True])
def test_pettingzoo_parallel_and_aec_api(observation, dict_obs, noisy):
    def build():
        comm = CommChannel(Counter(dict_obs=dict_obs), message_bits=5, noise=BitFlip(0.1) if noisy else None)
        return FlattenComm(comm, observation=observation)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _parallel_api_check(build(), num_cycles=40)
        if not (observation == "dict" and dict_obs and OLD_AEC_API_TEST):
            _aec_api_check(parallel_to_aec(build()), num_cycles=40)


def test_action_space_is_multidiscrete_keeping_the_start():
    env = FlattenComm(CommChannel(Counter(), message_bits=3))
    space = env.action_space("agent_0")
    assert space is env.action_space("agent_1")
    assert isinstance(space, spaces.MultiDiscrete)
    assert space.nvec.tolist() == [4, 2, 2, 2]
    assert space.start.tolist() == [1, 0, 0, 0]


def test_box_observation_is_flat_original_then_messages():
    inner = Counter()
    env = FlattenComm(CommChannel(inner, message_bits=3))
    space = env.observation_space("agent_0")
    assert space is env.observation_space("agent_1")
    assert space.dtype == np.float32 and space.shape == (6 + 3,)
    assert space.low.tolist() == [0.0] * 9 and space.high.tolist() == [100.0] * 6 + [1.0] * 3
    observations, _ = env.reset(seed=0)
    assert observations["agent_0"].tolist() == [0, 0, 0, 0, 0, 1, 0, 0, 0]
    observations, rewards, *_ = env.step({"agent_0": flat_action(4, [1, 0, 1]), "agent_1": flat_action(2, [0, 1, 1])})
    assert inner.received_actions == [{"agent_0": 4, "agent_1": 2}]
    assert rewards == {"agent_0": 4.0, "agent_1": 2.0}
    assert observations["agent_1"].dtype == np.float32
    assert observations["agent_1"].tolist() == [1, 0, 0, 0, 0, 2, 1, 0, 1]
    assert observations["agent_0"].tolist() == [1, 0, 0, 0, 0, 4, 0, 1, 1]
    assert all(space.contains(observation) for observation in observations.values())


def test_box_mode_one_hot_encodes_discrete_parts_of_a_dict_observation():
    env = FlattenComm(CommChannel(Counter(dict_obs=True), message_bits=2))
    assert env.observation_space("agent_0").shape == (6 + 2 + 2,)
    env.reset(seed=0)
    observations, *_ = env.step({"agent_0": flat_action(3, [1, 1]), "agent_1": flat_action(1, [0, 1])})
    grid, parity, messages = np.split(observations["agent_0"], [6, 8])
    assert grid.tolist() == [1, 0, 0, 0, 0, 3]
    assert parity.tolist() == [0, 1]
    assert messages.tolist() == [0, 1]


def test_dict_mode_is_single_level():
    plain = FlattenComm(CommChannel(Counter(), message_bits=2), observation="dict")
    assert set(plain.observation_space("agent_0").keys()) == {"observation", "messages"}
    lifted = FlattenComm(CommChannel(Counter(dict_obs=True), message_bits=2), observation="dict")
    space = lifted.observation_space("agent_0")
    assert set(space.keys()) == {"grid", "parity", "messages"}
    assert not any(isinstance(sub, (spaces.Dict, spaces.Tuple)) for sub in space.values())
    lifted.reset(seed=0)
    observations, *_ = lifted.step({"agent_0": flat_action(3, [1, 0]), "agent_1": flat_action(1, [0, 1])})
    assert observations["agent_1"]["messages"].tolist() == [1, 0]
    assert observations["agent_1"]["parity"] == 1
    assert space.contains(observations["agent_1"])


@pytest.mark.parametrize(
    "action, error, match",
    [
        (np.array([1, 0, 1]), ValueError, r"shape \(4,\), got shape \(3,\)"),
        (np.array([1.0, 0.0, 1.0, 0.0]), TypeError, "float64"),
        (np.array([0, 0, 1, 0]), ValueError, r"in \[1, 5\), got 0"),
        (np.array([5, 0, 1, 0]), ValueError, r"got 5$"),
        (np.array([2, 0, 3, 0]), ValueError, r"only 0 and 1, got values \[3\]"),
    ],
    ids=["shape", "float", "below", "above", "bit"],
)
def test_bad_flat_actions_are_refused(action, error, match):
    inner = Counter()
    env = FlattenComm(CommChannel(inner, message_bits=3))
    env.reset(seed=0)
    with pytest.raises(error, match=match):
        env.step({"agent_0": flat_action(1, [0, 0, 0]), "agent_1": action})
    assert inner.received_actions == []


def test_bad_constructions_are_refused():
    with pytest.raises(ValueError, match="'flat'"):
        FlattenComm(CommChannel(Counter()), observation="flat")
    with pytest.raises(TypeError, match="wraps a CommChannel"):
        FlattenComm(Counter())
    with pytest.raises(TypeError, match=r"Discrete original action space, got Box\(-1.0, 1.0"):
        FlattenComm(CommChannel(Counter(box_actions=True)))


def test_multidiscrete_message_spaces_flatten_alike():
    binary = FlattenComm(CommChannel(Counter(), message_bits=3))
    discrete = FlattenComm(CommChannel(Counter(), message_bits=3, message_space="multidiscrete"))
    assert discrete.action_space("agent_0") == binary.action_space("agent_0")
    assert discrete.observation_space("agent_0") == binary.observation_space("agent_0")
    for env in (binary, discrete):
        env.reset(seed=0)
    actions = {"agent_0": flat_action(4, [1, 0, 1]), "agent_1": flat_action(2, [0, 1, 1])}
    expected, got = binary.step(actions)[0], discrete.step(actions)[0]
    for agent, observation in expected.items():
        np.testing.assert_array_equal(got[agent], observation)
