"""CommChannel, noise-free and noisy, and the NoisyChannel alias: API, timing, routing, checks, seeding, noise."""

import warnings
from typing import ClassVar

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.test import api_test as _aec_api_check
from pettingzoo.test import parallel_api_test as _parallel_api_check
from pettingzoo.utils import parallel_to_aec

from wrappers.comm import ROWS_PER_CHUNK, CommChannel, NoisyChannel
from wrappers.noise import BitFlip, DistanceBitFlip, GilbertElliott, MessageDrop
from wrappers.routing import sender_index

MOVES = (0, -1, 1, -2, 2)


class LineWalk(ParallelEnv):
    """Deterministic test env: K walkers on a line of ``length`` cells, each with a goal cell.

    Action a in Discrete(5) moves by MOVES[a] (clipped to the line). Observation: one-hot of the own cell (float32).
    A walker terminates on reaching its goal (if ``terminate_on_goal``); all truncate after ``max_cycles`` steps.
    ``reset(options={"positions": [...], "goals": [...]})`` places them; otherwise the seed does.
    """

    metadata: ClassVar[dict] = {"name": "line_walk_v0", "render_modes": ["rgb_array", "ansi"]}

    def __init__(
        self, num_agents=3, length=9, max_cycles=25, terminate_on_goal=True, render_mode=None, odd_agent=False
    ):
        self.possible_agents = [f"walker_{i}" for i in range(num_agents)]
        self.length = length
        self.max_cycles = max_cycles
        self.terminate_on_goal = terminate_on_goal
        self.render_mode = render_mode
        self.state_space = spaces.Box(0, length - 1, (2 * num_agents,), np.float32)
        self.observation_spaces = {agent: spaces.Box(0.0, 1.0, (length,), np.float32) for agent in self.possible_agents}
        if odd_agent:
            self.observation_spaces[self.possible_agents[-1]] = spaces.Box(0.0, 1.0, (length + 1,), np.float32)
        self.action_spaces = dict.fromkeys(self.possible_agents, spaces.Discrete(5))
        self.received_actions = []

    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    def reset(self, seed=None, options=None):
        rng = np.random.default_rng(seed)
        options = options or {}
        num_agents = len(self.possible_agents)
        self.positions = np.array(options.get("positions", rng.choice(self.length, num_agents, replace=False)))
        self.goals = np.array(options.get("goals", rng.integers(0, self.length, num_agents)))
        self.agents = list(self.possible_agents)
        self.steps = 0
        return {agent: self._observe(agent) for agent in self.agents}, {agent: {} for agent in self.agents}

    def _observe(self, agent):
        observation = np.zeros(self.observation_space(agent).shape, np.float32)
        observation[self.positions[self.possible_agents.index(agent)]] = 1.0
        return observation

    def step(self, actions):
        assert set(actions) == set(self.agents), (sorted(actions), self.agents)
        self.received_actions.append(dict(actions))
        for agent, action in actions.items():
            index = self.possible_agents.index(agent)
            self.positions[index] = np.clip(self.positions[index] + MOVES[int(action)], 0, self.length - 1)
        self.steps += 1
        index = {agent: self.possible_agents.index(agent) for agent in self.agents}
        at_goal = {agent: bool(self.positions[i] == self.goals[i]) for agent, i in index.items()}
        rewards = {agent: -float(abs(self.positions[i] - self.goals[i])) for agent, i in index.items()}
        terminations = {agent: self.terminate_on_goal and at_goal[agent] for agent in self.agents}
        truncations = dict.fromkeys(self.agents, self.steps >= self.max_cycles)
        observations = {agent: self._observe(agent) for agent in self.agents}
        infos = {agent: {"steps": self.steps} for agent in self.agents}
        self.agents = [agent for agent in self.agents if not (terminations[agent] or truncations[agent])]
        return observations, rewards, terminations, truncations, infos

    def state(self):
        return np.concatenate([self.positions, self.goals]).astype(np.float32)

    def render(self):
        if self.render_mode == "ansi":
            return "".join(str(self.positions.tolist().index(c)) if c in self.positions else "." for c in range(9))
        frame = np.full((8, 8 * self.length, 3), 40, np.uint8)
        for position in self.positions:
            frame[2:6, 8 * position + 2 : 8 * position + 6, 0] = 255
        return frame

    def close(self):
        pass


class LocatedLineWalk(LineWalk):
    """LineWalk that reports agent positions (row 0, column = cell) for distance-dependent noise."""

    def agent_positions(self):
        return {agent: (0, int(self.positions[i])) for i, agent in enumerate(self.possible_agents)}


def random_messages(env, rng):
    return {agent: rng.integers(0, 2, env.message_bits).astype(np.int8) for agent in env.agents}


def comm_actions(messages, moves=None):
    return {agent: {"action": 0 if moves is None else moves[agent], "message": m} for agent, m in messages.items()}


def expected_received(env, messages, receiver):
    """What `receiver` should get: the senders' messages in possible_agents order, itself skipped, zeros if silent."""
    senders = [agent for agent in env.possible_agents if agent != receiver]
    return np.concatenate([messages.get(agent, np.zeros(env.message_bits, np.int8)) for agent in senders])


def run_api_checks(env):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _parallel_api_check(env, num_cycles=60)
        _aec_api_check(parallel_to_aec(env), num_cycles=60)


@pytest.mark.parametrize("num_agents", [2, 3])
@pytest.mark.parametrize(
    "wrap",
    [
        lambda env: CommChannel(env, message_bits=8),
        lambda env: CommChannel(env, 8, noise=BitFlip(0.1, 0.05)),
        lambda env: CommChannel(env, 8, noise=MessageDrop(0.2) | GilbertElliott(0.1, 0.3)),
        lambda env: CommChannel(env, 8, noise=DistanceBitFlip(0.0, 0.5, 2), distance_metric="chebyshev"),
    ],
    ids=["clean", "bitflip", "drop+burst", "distance"],
)
def test_pettingzoo_parallel_and_aec_api(num_agents, wrap):
    run_api_checks(wrap(LocatedLineWalk(num_agents=num_agents)))


def test_pettingzoo_shipped_env_passes_the_api():
    pytest.importorskip("pygame", reason="PettingZoo's rps env needs pygame")
    from pettingzoo.classic import rps_v2

    run_api_checks(CommChannel(rps_v2.parallel_env(), message_bits=4))


def test_spaces_are_shared_built_once_and_flat():
    env = CommChannel(LineWalk(num_agents=3), message_bits=5)
    first, *others = env.possible_agents
    for agent in others:
        assert env.observation_space(agent) is env.observation_space(first)
        assert env.action_space(agent) is env.action_space(first)
    observation_space, action_space = env.observation_space(first), env.action_space(first)
    assert observation_space["messages"] == spaces.MultiBinary(10)
    assert observation_space["observation"] == spaces.Box(0.0, 1.0, (9,), np.float32)
    assert action_space["message"] == spaces.MultiBinary(5)
    assert action_space["action"] == spaces.Discrete(5)


@pytest.mark.parametrize("num_agents", [2, 3])
def test_messages_arrive_in_the_senders_slots_in_the_same_step(num_agents):
    env = CommChannel(LineWalk(num_agents=num_agents, terminate_on_goal=False), message_bits=6)
    observations, _ = env.reset(seed=0)
    for agent in env.possible_agents:
        assert observations[agent]["messages"].dtype == np.int8
        np.testing.assert_array_equal(observations[agent]["messages"], np.zeros((num_agents - 1) * 6))
    np.testing.assert_array_equal(env.last_messages, np.zeros((num_agents, 6)))
    rng = np.random.default_rng(1)
    for _ in range(10):
        messages = random_messages(env, rng)
        observations, *_ = env.step(comm_actions(messages))
        for receiver in env.possible_agents:
            expected = expected_received(env, messages, receiver)
            np.testing.assert_array_equal(observations[receiver]["messages"], expected)
        np.testing.assert_array_equal(env.last_messages, np.stack([messages[a] for a in env.possible_agents]))
        assert env.last_senders.all()
    observations, _ = env.reset()
    assert not any(observations[agent]["messages"].any() for agent in env.possible_agents)


def test_slot_layout_matches_sender_index():
    env = CommChannel(LineWalk(num_agents=4), message_bits=1)
    env.reset(seed=0)
    messages = {agent: np.array([i % 2], np.int8) for i, agent in enumerate(env.possible_agents)}
    observations, *_ = env.step(comm_actions(messages))
    for receiver_index, receiver in enumerate(env.possible_agents):
        assert observations[receiver]["messages"].tolist() == [s % 2 for s in sender_index(4)[receiver_index]]


def test_inner_env_gets_the_actions_and_its_outputs_pass_through():
    inner = LineWalk(num_agents=2)
    env = CommChannel(inner, message_bits=3)
    reference = LineWalk(num_agents=2)
    _, infos = env.reset(seed=5)
    reference.reset(seed=5)
    moves = {"walker_0": 2, "walker_1": 1}
    messages = {agent: np.array([1, 0, 1], np.int8) for agent in moves}
    observations, rewards, terminations, truncations, infos = env.step(comm_actions(messages, moves))
    expected = reference.step(moves)
    assert inner.received_actions == [moves]
    for agent in moves:
        np.testing.assert_array_equal(observations[agent]["observation"], expected[0][agent])
    assert (rewards, terminations, truncations, infos) == expected[1:]
    np.testing.assert_array_equal(env.state(), reference.state())
    assert env.state_space is inner.state_space


def test_silent_and_departed_senders_fill_their_slots_with_zeros():
    env = CommChannel(LineWalk(num_agents=3), message_bits=4)
    env.reset(options={"positions": [3, 0, 8], "goals": [4, 5, 6]})
    ones = {agent: np.ones(4, np.int8) for agent in env.agents}
    observations, _, terminations, *_ = env.step(comm_actions(ones, {"walker_0": 2, "walker_1": 0, "walker_2": 0}))
    assert terminations == {"walker_0": True, "walker_1": False, "walker_2": False}
    assert env.agents == ["walker_1", "walker_2"]
    assert observations["walker_1"]["messages"].tolist() == [1] * 8
    observations, *_ = env.step(comm_actions({agent: np.ones(4, np.int8) for agent in env.agents}))
    assert set(observations) == {"walker_1", "walker_2"}
    assert observations["walker_1"]["messages"].tolist() == [0] * 4 + [1] * 4
    assert observations["walker_2"]["messages"].tolist() == [0] * 4 + [1] * 4
    assert env.last_senders.tolist() == [False, True, True]
    assert env.last_messages[0].tolist() == [0] * 4
    with pytest.raises(ValueError, match=r"'walker_0'.*not in env.agents"):
        env.step(comm_actions(ones))


@pytest.mark.parametrize(
    "action, error, match",
    [
        ({"action": 0, "message": np.ones(3, np.int8)}, ValueError, r"shape \(4,\), got shape \(3,\)"),
        ({"action": 0, "message": np.ones((2, 2), np.int8)}, ValueError, r"got shape \(2, 2\)"),
        ({"action": 0, "message": np.array([0, 1, 2, 1])}, ValueError, r"only 0 and 1, got values \[2\]"),
        ({"action": 0, "message": np.array([0, -1, 0, 1])}, ValueError, r"got values \[-1\]"),
        ({"action": 0, "message": np.array([0, 255, 0, 1], np.uint8)}, ValueError, r"got values \[255\]"),
        ({"action": 0, "message": np.array([0, 2, 0, 1], np.int8)}, ValueError, r"got values \[2\]"),
        ({"action": 0, "message": np.array([0, -1, 0, 1], np.int8)}, ValueError, r"got values \[-1\]"),
        ({"action": 0, "message": np.array([0, 256, 0, 1], np.int16)}, ValueError, r"got values \[256\]"),
        ({"action": 0, "message": [0, 1, 1]}, ValueError, r"got shape \(3,\)"),
        ({"action": 0, "message": np.array([0.0, 1.0, 0.0, 1.0])}, TypeError, "float64"),
        ({"action": 0, "message": "0101"}, TypeError, "'0101'"),
        ({"action": 0, "message": [None] * 4}, TypeError, "object"),
        ({"action": 0}, ValueError, r"keys \('action', 'message'\), got \['action'\]"),
        ({"action": 0, "message": np.ones(4, np.int8), "extra": 1}, ValueError, "'extra'"),
        (np.int64(0), TypeError, "int64"),
    ],
    ids=["short", "2d", "two", "negative", "uint8-255", "int8-2", "int8-negative", "int16-256", "short-list", "float",
         "str", "object", "missing", "extra", "bare"],
)
def test_bad_actions_are_refused_before_stepping(action, error, match):
    inner = LineWalk(num_agents=2)
    env = CommChannel(inner, message_bits=4)
    env.reset(seed=0)
    good = {"action": 0, "message": np.zeros(4, np.int8)}
    with pytest.raises(error, match=match):
        env.step({"walker_0": good, "walker_1": action})
    assert inner.received_actions == []
    with pytest.raises(TypeError, match="list"):
        env.step([good, good])


def test_bool_and_list_messages_are_accepted():
    env = CommChannel(LineWalk(num_agents=2), message_bits=3)
    env.reset(seed=0)
    actions = {
        "walker_0": {"action": 0, "message": np.array([True, False, True])},
        "walker_1": {"action": 0, "message": [0, 1, 1]},
    }
    observations, *_ = env.step(actions)
    assert observations["walker_0"]["messages"].tolist() == [0, 1, 1]
    assert observations["walker_1"]["messages"].tolist() == [1, 0, 1]


def test_bad_constructions_are_refused():
    with pytest.raises(ValueError, match="observation space of 'walker_2'"):
        CommChannel(LineWalk(num_agents=3, odd_agent=True))
    with pytest.raises(ValueError, match="at least two possible agents, got \\['walker_0'\\]"):
        CommChannel(LineWalk(num_agents=1))
    with pytest.raises(ValueError, match="message_bits must be >= 1, got 0"):
        CommChannel(LineWalk(), message_bits=0)
    with pytest.raises(TypeError, match="message_bits must be an int, got '8'"):
        CommChannel(LineWalk(), message_bits="8")
    with pytest.raises(TypeError, match="ParallelEnv, got str"):
        CommChannel("line_walk")
    with pytest.raises(TypeError, match=r"noise must be a wrappers.noise.ChannelNoise model or None, got 0\.1"):
        CommChannel(LocatedLineWalk(), noise=0.1)
    with pytest.raises(ValueError, match=r"distance_metric.*'euclid'"):
        CommChannel(LocatedLineWalk(), noise=BitFlip(0.1), distance_metric="euclid")
    with pytest.raises(ValueError, match=r"DistanceBitFlip.*LineWalk has no agent_positions"):
        CommChannel(LineWalk(), noise=DistanceBitFlip(0.1, 0.2, 1))
    with pytest.raises(ValueError, match="message_space must be one of 'multibinary', 'multidiscrete', got 'bits'"):
        CommChannel(LineWalk(), message_space="bits")


def test_noisy_channel_is_an_alias_of_comm_channel_with_noise():
    comm = CommChannel(LocatedLineWalk(num_agents=2), 6, message_space="multidiscrete")
    noisy = NoisyChannel(comm, BitFlip(0.1, 0.05), count_corrupted=True)
    assert isinstance(noisy, CommChannel) and noisy.env is comm.env
    assert (noisy.message_bits, noisy.message_space, noisy.count_corrupted) == (6, "multidiscrete", True)
    assert repr(noisy.noise) == "BitFlip(p01=0.1, p10=0.05)"
    direct = CommChannel(LocatedLineWalk(num_agents=2), 6, noise=BitFlip(0.1, 0.05), message_space="multidiscrete")
    rng = np.random.default_rng(4)
    for env in (noisy, direct):
        env.reset(seed=9)
    for _ in range(40):
        actions = comm_actions(random_messages(noisy, rng))
        first, second = noisy.step(actions)[0], direct.step(actions)[0]
        for agent in first:
            np.testing.assert_array_equal(first[agent]["messages"], second[agent]["messages"])
    with pytest.raises(TypeError, match="wraps a noise-free CommChannel, got LineWalk"):
        NoisyChannel(LineWalk(), BitFlip(0.1))
    with pytest.raises(TypeError, match=r"got a CommChannel with noise BitFlip\(p01=0\.1, p10=0\.1\)"):
        NoisyChannel(NoisyChannel(comm, BitFlip(0.1)), BitFlip(0.1))
    with pytest.raises(TypeError, match="got None"):
        NoisyChannel(comm, None)


def test_multidiscrete_message_spaces_carry_the_same_int8_bits():
    env = CommChannel(LineWalk(num_agents=3), 4, message_space="multidiscrete")
    action_space, observation_space = env.action_space("walker_0"), env.observation_space("walker_0")
    assert action_space["message"] == spaces.MultiDiscrete([2] * 4, dtype=np.int8)
    assert observation_space["messages"] == spaces.MultiDiscrete([2] * 8, dtype=np.int8)
    observations, _ = env.reset(seed=0)
    assert observation_space.contains(observations["walker_2"])
    action_space.seed(0)
    actions = {agent: action_space.sample() for agent in env.agents}
    observations, *_ = env.step(actions)
    assert observation_space.contains(observations["walker_2"])
    expected = np.concatenate([actions["walker_0"]["message"], actions["walker_1"]["message"]])
    np.testing.assert_array_equal(observations["walker_2"]["messages"], expected)
    run_api_checks(CommChannel(LocatedLineWalk(), 8, noise=BitFlip(0.1), message_space="multidiscrete"))


def test_public_attributes_of_the_inner_env_are_forwarded_and_private_ones_refused():
    """The channel runs its steps on a plain object of its own, and still forwards what a PettingZoo wrapper does."""
    inner = LineWalk(num_agents=2, length=7, render_mode="ansi")
    env = CommChannel(inner, message_bits=3, noise=BitFlip(0.1))
    assert (env.length, env.max_cycles, env.render_mode, env.unwrapped) == (7, 25, "ansi", inner)
    assert env.state_space is inner.state_space and env.metadata is inner.metadata
    with pytest.raises(AttributeError, match="private attribute '_rng'"):
        env._rng  # noqa: B018


def test_wrappers_read_no_other_wrappers_private_members():
    """No wrapper module reaches into another object's underscore attributes (``self._x`` is its own)."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "wrappers"
    attribute = re.compile(r"(?<![\w.])((?:[A-Za-z_]\w*\.)+)_(?!_)\w+")
    own = ("self.", "wrappers.", "np.")  # a wrapper's own state, the package's own modules, numpy's namespace
    offenders = [f"{path.name}: {match.group(0)}" for path in sorted(root.glob("*.py"))
                 for match in attribute.finditer(path.read_text()) if match.group(1) not in own]
    assert offenders == []


@pytest.mark.parametrize("noise", [None, BitFlip(0.1)], ids=["clean", "noisy"])
def test_channel_seed_checks_and_step_before_reset(noise):
    env = CommChannel(LineWalk(num_agents=2), 4, noise=noise)
    with pytest.raises(ValueError, match=r"step\(\) called before reset\(\)"):
        env.step({a: {"action": 0, "message": np.zeros(4, np.int8)} for a in env.possible_agents})
    with pytest.raises(ValueError, match="got -1"):
        env.reset(seed=-1)
    with pytest.raises(TypeError, match=r"got 1\.5"):
        env.reset(seed=1.5)


def noisy_run(seed, noise, steps=60, num_agents=3, first_seed=None):
    """Messages received over `steps` steps with fixed sent messages; the episode restarts whenever it ends."""
    env = CommChannel(LineWalk(num_agents=num_agents, terminate_on_goal=False), 16, noise=noise)
    rng = np.random.default_rng(99)
    env.reset(seed=seed if first_seed is None else first_seed)
    received = []
    for _ in range(steps):
        if not env.agents:
            env.reset()
        observations, *_ = env.step(comm_actions(random_messages(env, rng)))
        received.append(np.stack([observations[agent]["messages"] for agent in env.possible_agents]))
    return np.stack(received)


@pytest.mark.parametrize("noise", [BitFlip(0.1, 0.05), MessageDrop(0.3) | GilbertElliott(0.2, 0.3)], ids=repr)
def test_same_seed_same_bits_different_seed_differs(noise):
    first = noisy_run(7, noise)
    np.testing.assert_array_equal(first, noisy_run(7, noise))
    assert not np.array_equal(first, noisy_run(8, noise))


def test_unseeded_first_reset_uses_fresh_entropy():
    assert not np.array_equal(noisy_run(None, BitFlip(0.5)), noisy_run(None, BitFlip(0.5)))


def test_reseeding_restarts_the_channel_stream():
    env = CommChannel(LineWalk(num_agents=2, terminate_on_goal=False), 32, noise=GilbertElliott(0.3, 0.3))
    zeros = comm_actions({agent: np.zeros(32, np.int8) for agent in env.possible_agents})

    def episode_start(seed):
        env.reset(seed=seed)
        return [env.step(zeros)[0]["walker_0"]["messages"] for _ in range(5)]

    first = episode_start(3)
    env.step(zeros)
    np.testing.assert_array_equal(first, episode_start(3))


def test_noisy_observations_zero_after_reset_and_counts_in_infos():
    env = CommChannel(LineWalk(num_agents=3), 4, noise=BitFlip(1.0), count_corrupted=True)
    observations, infos = env.reset(options={"positions": [3, 0, 8], "goals": [4, 5, 6]})
    assert all(not observations[agent]["messages"].any() for agent in env.possible_agents)
    assert all(infos[agent]["corrupted_bits"] == 0 for agent in env.possible_agents)
    messages = {"walker_0": np.array([1, 0, 1, 0]), "walker_1": np.ones(4), "walker_2": np.zeros(4)}
    observations, _, _, _, infos = env.step(
        comm_actions({a: m.astype(np.int8) for a, m in messages.items()}, {"walker_0": 2, "walker_1": 0, "walker_2": 0})
    )
    assert observations["walker_1"]["messages"].tolist() == [0, 1, 0, 1, 1, 1, 1, 1]
    assert observations["walker_1"]["messages"].dtype == np.int8
    assert infos["walker_1"] == {"steps": 1, "corrupted_bits": 8}
    assert env.last_corrupted_bits.tolist() == [8, 8, 8]
    observations, _, _, _, infos = env.step(comm_actions({a: np.ones(4, np.int8) for a in env.agents}))
    assert observations["walker_1"]["messages"].tolist() == [0, 0, 0, 0, 0, 0, 0, 0]
    assert infos["walker_1"]["corrupted_bits"] == 4
    # walker_0 has left: its links carry zeros, uncorrupted (its own row, no longer observed, is still counted)
    assert env.last_corrupted_bits.tolist() == [8, 4, 4]


def test_noisy_channel_leaves_infos_alone_unless_counting():
    env = CommChannel(LineWalk(num_agents=2), 4, noise=BitFlip(1.0))
    _, infos = env.reset(seed=0)
    assert infos == {"walker_0": {}, "walker_1": {}}
    _, _, _, _, infos = env.step(comm_actions({a: np.zeros(4, np.int8) for a in env.agents}))
    assert infos == {"walker_0": {"steps": 1}, "walker_1": {"steps": 1}}
    assert env.last_corrupted_bits.tolist() == [4, 4]
    with pytest.raises(TypeError, match="count_corrupted"):
        CommChannel(LineWalk(num_agents=2), 4, noise=BitFlip(1.0), count_corrupted=1)
    env.count_corrupted = True  # settable after construction, and checked
    _, _, _, _, infos = env.step(comm_actions({a: np.zeros(4, np.int8) for a in env.agents}))
    assert infos == {"walker_0": {"steps": 2, "corrupted_bits": 4}, "walker_1": {"steps": 2, "corrupted_bits": 4}}
    with pytest.raises(TypeError, match="count_corrupted"):
        env.count_corrupted = "yes"
    assert env.count_corrupted is True


@pytest.mark.parametrize("dtype", [np.int8, np.uint8, np.int16, np.int64, bool])
def test_every_message_dtype_delivers_the_same_bits(dtype):
    env = CommChannel(LineWalk(num_agents=3), message_bits=5)
    env.reset(seed=0)
    messages = {"walker_0": [1, 0, 1, 1, 0], "walker_1": [0, 0, 1, 0, 1], "walker_2": [1, 1, 1, 0, 0]}
    observations, *_ = env.step(comm_actions({a: np.array(m, dtype=dtype) for a, m in messages.items()}))
    assert observations["walker_1"]["messages"].tolist() == messages["walker_0"] + messages["walker_2"]
    assert observations["walker_2"]["messages"].dtype == np.int8


@pytest.mark.parametrize("noise", [None, BitFlip(0.1, 0.05), GilbertElliott(0.2, 0.3, 0.05, 0.5)], ids=repr)
def test_every_message_form_takes_the_same_draws_into_writable_arrays(noise):
    """1-byte arrays (joined as bytes), strided 1-byte arrays, wider integers and lists (stacked), and steps after a
    sender has left (checked agent by agent) deliver the same bits from the same seed, each step into a writable int8
    array of its own."""
    forms = [lambda m: m.astype(np.int8), lambda m: m.astype(bool), lambda m: np.repeat(m.astype(np.uint8), 2)[::2],
             lambda m: m.astype(np.int64), lambda m: m.tolist()]
    runs = []
    for form in forms:
        env = CommChannel(LineWalk(num_agents=3, max_cycles=100), 8, noise=noise)
        env.reset(seed=5, options={"positions": [3, 0, 8], "goals": [4, 5, 6]})
        rng, delivered = np.random.default_rng(6), []
        for t in range(60):
            moves = {agent: 2 if t == 30 and agent == "walker_0" else 0 for agent in env.agents}  # walker_0 leaves
            messages = {agent: form(m) for agent, m in random_messages(env, rng).items()}
            observations, *_ = env.step(comm_actions(messages, moves))
            for obs in observations.values():
                assert obs["messages"].dtype == np.int8 and obs["messages"].flags.writeable
            observations["walker_1"]["messages"][:] = 7  # the agent's own array: changing it changes nothing else
            assert observations["walker_2"]["messages"].max() <= 1
            delivered.append((observations["walker_2"]["messages"].tolist(), env.last_corrupted_bits.tolist()))
        assert env.agents == ["walker_1", "walker_2"]
        runs.append(delivered)
    assert all(run == runs[0] for run in runs[1:])


def test_corrupted_bits_count_rows_longer_than_255_bits():
    env = CommChannel(LineWalk(num_agents=3), 200, noise=BitFlip(1.0), count_corrupted=True)
    env.reset(seed=0)
    _, _, _, _, infos = env.step(comm_actions({a: np.zeros(200, np.int8) for a in env.agents}))
    assert [infos[a]["corrupted_bits"] for a in env.possible_agents] == [400, 400, 400]


def test_noisy_channel_rates_end_to_end():
    steps, bits = 1500, 40
    env = CommChannel(LineWalk(num_agents=2, terminate_on_goal=False), bits, noise=BitFlip(0.1, 0.05))
    rng = np.random.default_rng(0)
    sent_zero = flipped_zero = sent_one = flipped_one = corrupted = 0
    env.reset(seed=0)
    for _ in range(steps):
        if not env.agents:
            env.reset()
        messages = random_messages(env, rng)
        observations, *_ = env.step(comm_actions(messages))
        sent, received = messages["walker_0"], observations["walker_1"]["messages"]
        sent_zero += np.count_nonzero(sent == 0)
        sent_one += np.count_nonzero(sent == 1)
        flipped_zero += np.count_nonzero((sent == 0) & (received == 1))
        flipped_one += np.count_nonzero((sent == 1) & (received == 0))
        corrupted += env.last_corrupted_bits[1]
    assert corrupted == flipped_zero + flipped_one
    for flips, trials, p in ((flipped_zero, sent_zero, 0.1), (flipped_one, sent_one, 0.05)):
        assert abs(flips / trials - p) <= 5 * np.sqrt(p * (1 - p) / trials)


def test_distance_noise_uses_the_base_env_positions():
    env = CommChannel(LocatedLineWalk(num_agents=3), 5, noise=DistanceBitFlip(0.0, 1.0, radius=2))
    env.reset(options={"positions": [0, 2, 8], "goals": [7, 7, 7]})
    observations, *_ = env.step(comm_actions({agent: np.zeros(5, np.int8) for agent in env.agents}))
    assert observations["walker_0"]["messages"].tolist() == [0] * 5 + [1] * 5
    assert observations["walker_1"]["messages"].tolist() == [0] * 5 + [1] * 5
    assert observations["walker_2"]["messages"].tolist() == [1] * 10


def test_render_adds_a_strip_of_bits_per_agent():
    env = CommChannel(LineWalk(num_agents=2, render_mode="rgb_array"), message_bits=6)
    env.reset(seed=0)
    bare = env.unwrapped.render()
    np.testing.assert_array_equal(env.render()[: bare.shape[0]], bare)
    env.step(comm_actions({"walker_0": np.array([1, 0, 1, 1, 0, 0], np.int8), "walker_1": np.zeros(6, np.int8)}))
    frame = env.render()
    cell = bare.shape[1] // 6
    assert frame.shape == (bare.shape[0] + 2 * (cell + 1), bare.shape[1], 3)
    first_row_top = bare.shape[0] + 1
    centres = frame[first_row_top + cell // 2, cell // 2 :: cell, 0]
    assert centres.tolist() == [255, 0, 255, 255, 0, 0]
    assert not frame[first_row_top + cell + 1 :, : 6 * cell].any()
    ansi = CommChannel(LineWalk(num_agents=2, render_mode="ansi"), message_bits=3)
    ansi.reset(seed=0)
    ansi.step(comm_actions({"walker_0": np.array([1, 1, 0], np.int8), "walker_1": np.array([0, 0, 1], np.int8)}))
    assert ansi.render().splitlines()[-2:] == ["walker_0: 110", "walker_1: 001"]


@pytest.mark.parametrize("noise", [None, BitFlip(0.2, 0.1)], ids=["clean", "noisy"])
@pytest.mark.parametrize(("seed", "error"), [(-1, ValueError), (2**64, ValueError), (1.5, TypeError),
                                             (True, TypeError), ("3", TypeError), (np.array(3), TypeError)])
def test_a_refused_seed_changes_nothing(noise, seed, error):
    """reset(seed=...) is checked before the inner env or the channel's generator move: the run goes on as if the
    bad call had not happened."""
    def run(bad_call):
        env = CommChannel(LineWalk(num_agents=2, terminate_on_goal=False), 6, noise=noise)
        env.reset(seed=4)
        rng = np.random.default_rng(0)
        received = []
        for step in range(20):  # within the 25 cycles of one episode
            if bad_call and step == 10:
                with pytest.raises(error, match="seed"):
                    env.reset(seed=seed)
            observations, *_ = env.step(comm_actions(random_messages(env, rng)))
            received.append([observations[agent]["messages"] for agent in env.possible_agents])
        return np.array(received)

    np.testing.assert_array_equal(run(bad_call=True), run(bad_call=False))
    assert CommChannel(LineWalk(), 4).reset(seed=np.uint64(2**64 - 1))[0]["walker_0"]["messages"].tolist() == [0] * 8


@pytest.mark.parametrize("noise", [None, BitFlip(0.1, 0.05)], ids=["clean", "noisy"])
def test_kept_observations_and_sent_messages_are_never_written_later(noise):
    """PettingZoo users keep observations: a later step must not change them, nor the message arrays they sent."""
    env = CommChannel(LineWalk(num_agents=3, max_cycles=50), 8, noise=noise)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    kept = []
    for _ in range(20):
        messages = random_messages(env, rng)
        sent = {agent: message.copy() for agent, message in messages.items()}
        observations, *_ = env.step(comm_actions(messages))
        kept.append((observations, {agent: obs["messages"].copy() for agent, obs in observations.items()}))
        for agent, message in messages.items():
            np.testing.assert_array_equal(message, sent[agent])
    for observations, copies in kept:
        for agent, obs in observations.items():
            np.testing.assert_array_equal(obs["messages"], copies[agent])


@pytest.mark.parametrize("noise", [None, BitFlip(0.1, 0.05)], ids=["clean", "noisy"])
def test_received_messages_stay_their_own_across_chunks_and_copies(noise):
    """Each step's received messages are cut from a chunk shared by ROWS_PER_CHUNK steps: over three chunks every
    kept array keeps its bits and writing one changes no other; a channel pickled or copied mid-chunk delivers what
    the original does, into arrays of its own."""
    import copy
    import pickle

    steps = 2 * ROWS_PER_CHUNK + ROWS_PER_CHUNK // 2
    env = CommChannel(LineWalk(num_agents=3, max_cycles=10 * steps, terminate_on_goal=False), 8, noise=noise)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    kept, copies = [], []
    for t in range(steps):
        observations, *_ = env.step(comm_actions(random_messages(env, rng)))
        rows = [observations[agent]["messages"] for agent in env.possible_agents]
        kept.append(rows)
        copies.append([row.copy() for row in rows])
        rows[0][:] = 7  # an agent's own array: the others, kept or to come, must not see it
        copies[-1][0][:] = 7
        if t == ROWS_PER_CHUNK + 5:
            clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
            clone_rng = copy.deepcopy(rng)
    for rows, expected in zip(kept, copies):
        for row, bits in zip(rows, expected):
            np.testing.assert_array_equal(row, bits)
    for clone in clones:
        clone_messages = copy.deepcopy(clone_rng)
        for t in range(ROWS_PER_CHUNK + 6, steps):
            observations, *_ = clone.step(comm_actions(random_messages(clone, clone_messages)))
            received = [observations[agent]["messages"] for agent in env.possible_agents]
            assert not any(np.shares_memory(row, mine) for row, mine in zip(received, kept[t]))
            np.testing.assert_array_equal(received[1], copies[t][1])
            np.testing.assert_array_equal(received[2], copies[t][2])


def test_actions_in_any_key_order_deliver_alike():
    """The fast path takes the actions of every agent in any order; the inner env sees the same actions."""
    envs = [CommChannel(LineWalk(num_agents=3), 4, noise=BitFlip(0.2)) for _ in range(2)]
    for env in envs:
        env.reset(seed=3)
    rng = np.random.default_rng(1)
    for _ in range(10):
        actions = comm_actions(random_messages(envs[0], rng), {a: int(rng.integers(5)) for a in envs[0].agents})
        if not all(env.agents for env in envs):
            break
        forward, *_ = envs[0].step(actions)
        backward, *_ = envs[1].step(dict(reversed(list(actions.items()))))
        for agent in forward:
            np.testing.assert_array_equal(forward[agent]["messages"], backward[agent]["messages"])
    assert envs[0].env.received_actions == envs[1].env.received_actions


def test_the_bound_step_is_the_documented_step_and_a_subclass_keeps_its_own():
    """A channel's ``step`` is bound on the instance (a faster call); through the class it delivers the same, and
    a subclass that overrides ``step`` is not shadowed by it."""
    rng = np.random.default_rng(3)
    bound, through_class = (CommChannel(LineWalk(num_agents=3), 8, noise=BitFlip(0.2, 0.1)) for _ in range(2))
    assert "step" in vars(bound)
    for env in (bound, through_class):
        env.reset(seed=5)
    for _ in range(10):
        actions = comm_actions(random_messages(bound, rng))
        got, expected = bound.step(actions), CommChannel.step(through_class, actions)
        for agent in got[0]:
            np.testing.assert_array_equal(got[0][agent]["messages"], expected[0][agent]["messages"])
        assert got[1:] == expected[1:]

    class Counting(CommChannel):
        steps = 0

        def step(self, actions):
            self.steps += 1
            return super().step(actions)

    env = Counting(LineWalk(num_agents=2), 4)
    env.reset(seed=0)
    env.step(comm_actions(random_messages(env, rng)))
    assert env.steps == 1 and "step" not in vars(env)
