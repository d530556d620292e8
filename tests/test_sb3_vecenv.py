"""The SB3 VecEnv adapter over the batched comm face, and the PettingZoo → supersuit → SB3 path."""

from __future__ import annotations

import pathlib
import pickle
import subprocess
import sys

import numpy as np
import pytest
import torch as th
from conftest import assert_frequency
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecMonitor
from supersuit import concat_vec_envs_v1, pettingzoo_env_to_vec_env_v1

import commgrid
from baselines.rcl import GridCommExtractor
from baselines.sb3_vecenv import CommVecEnv, SupersuitVecEnv
from commgrid import HiddenGoal
from commgrid.state import vantage_plane_index
from wrappers import BitFlip, CommChannel, FlattenComm, VectorCommChannel, sender_index

TINY_EXTRACTOR = {"conv_channels": 4, "message_dim": 8, "features_dim": 16}


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny networks on a shared 2-core machine run many times faster on one thread (see baselines.rcl)."""
    previous = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(previous)


def _pickled_env_steps_like_the_original() -> bool:
    """Whether a pickled commgrid env (supersuit copies envs with cloudpickle) behaves as the original."""
    env = HiddenGoal(size=5)
    copy = pickle.loads(pickle.dumps(env))
    runs = []
    for candidate in (env, copy):
        obs, _ = candidate.reset(seed=0)
        trace = [obs["agent_0"].copy()]
        for step in range(12):
            if not candidate.agents:
                break
            obs, rewards, *_ = candidate.step({agent: step % 5 for agent in candidate.agents})
            trace += [obs["agent_0"].copy(), np.array(list(rewards.values()))]
        runs.append(trace)
    first, second = runs
    return len(first) == len(second) and all(np.array_equal(a, b) for a, b in zip(first, second, strict=True))




def make_env(env_id="commgrid/HiddenGoalComm-v0", num_envs=3, **kwargs):
    kwargs = {"size": 5, "message_bits": 4, **kwargs}
    return CommVecEnv(commgrid.make_vector(env_id, num_envs, **kwargs))


def random_actions(env, rng):
    return rng.integers(0, env.action_space.nvec, size=(env.num_envs, env.action_space.nvec.size))


def test_spaces():
    env = make_env(num_envs=3, num_agents=3, message_bits=6)
    assert env.num_envs == 9
    space = env.observation_space
    assert isinstance(space, spaces.Dict)
    assert set(space.spaces) == {"observation", "messages", "state"}
    assert space["observation"] == spaces.Box(0.0, 1.0, (3, 5, 5), np.float32)
    assert space["messages"] == spaces.MultiBinary(12)
    assert space["state"] == spaces.Box(0.0, 1.0, (6, 5, 5), np.float32)
    assert env.action_space == spaces.MultiDiscrete([5, 2, 2, 2, 2, 2, 2])
    obs = env.reset()
    for key, value in obs.items():
        assert value.shape == (9, *space[key].shape)
        assert value.dtype == space[key].dtype
    decentralised = CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 2, size=5), centralised_state=False)
    assert set(decentralised.observation_space.spaces) == {"observation", "messages"}
    assert set(decentralised.reset()) == {"observation", "messages"}
    silent = CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 2, size=5), no_comm=True)
    assert silent.action_space == spaces.MultiDiscrete([5])


def test_vantage_plane_index_puts_own_planes_first():
    index = vantage_plane_index(3)
    assert index.tolist() == [[0, 1, 2, 3, 4, 5], [2, 3, 0, 1, 4, 5], [4, 5, 0, 1, 2, 3]]


def test_slots_map_to_world_and_agent():
    worlds, k, bits = 3, 3, 4
    env = make_env(num_envs=worlds, num_agents=k, message_bits=bits)
    env.seed(5)
    env.reset()
    venv = env.venv
    codes = np.arange(1, worlds * k + 1)  # slot w*K+i sends the 4-bit code of w*K+i+1: all distinct, none zero
    sent_bits = (codes[:, None] >> np.arange(bits)) & 1
    stay = np.zeros((worlds * k, 1), dtype=np.int64)
    obs, rewards, *_ = env.step(np.concatenate([stay, sent_bits], axis=1))
    after = venv.positions()
    for world in range(worlds):
        for receiver in range(k):
            slot = world * k + receiver
            received = obs["messages"][slot].reshape(k - 1, bits)
            for position, sender in enumerate(sender_index(k)[receiver]):
                np.testing.assert_array_equal(received[position], sent_bits[world * k + sender])
            np.testing.assert_array_equal(obs["observation"][slot], venv.venv.world.obs[world, receiver])
            state = venv.state()[world]
            np.testing.assert_array_equal(obs["state"][slot][:2], state[2 * receiver : 2 * receiver + 2])
            row, col = after[world, receiver]
            assert obs["state"][slot][0, row, col] == 1.0 and obs["state"][slot][0].sum() == 1.0
            assert rewards[slot] == rewards[world * k]  # the shared team reward


def test_moves_of_a_slot_move_that_agent():
    env = make_env(num_envs=2)
    env.reset()
    world = env.venv.venv.world
    world.place(np.array([[6, 12], [0, 24]]), np.array([[3, 4], [2, 3]]))  # row-major cells on the 5×5 grid
    actions = np.zeros((4, 5), dtype=np.int64)
    actions[0, 0] = 2  # world 0 agent 0: east, 6 -> 7
    actions[3, 0] = 1  # world 1 agent 1: north, 24 -> 19
    env.step(actions)
    assert world.pos.tolist() == [[7, 12], [0, 19]]


def test_truncation_gives_terminal_observation_and_time_limit():
    max_cycles, bits = 3, 4
    env = make_env(num_envs=2, max_cycles=max_cycles, message_bits=bits)
    env.seed(0)
    env.reset()
    stay = np.zeros((4, 1 + bits), dtype=np.int64)
    for _ in range(max_cycles - 1):
        _, _, dones, infos = env.step(stay)
        assert not dones.any()
        assert all(info == {"TimeLimit.truncated": False} for info in infos)
    last = stay.copy()
    last[:, 1:] = [[1, 0, 0, 1], [0, 1, 1, 0], [1, 1, 0, 0], [0, 0, 1, 1]]
    state_before = env.venv.state().copy()
    obs_before = env.venv.venv.world.obs.copy()
    obs, rewards, dones, infos = env.step(last)
    assert dones.all()
    assert (obs["messages"] == 0).all()  # the new episode starts with zero messages
    for slot, info in enumerate(infos):
        world, agent = divmod(slot, 2)
        assert info["TimeLimit.truncated"] is True
        terminal = info["terminal_observation"]
        assert set(terminal) == {"observation", "messages", "state"}
        np.testing.assert_array_equal(terminal["observation"], obs_before[world, agent])
        np.testing.assert_array_equal(terminal["messages"], last[world * 2 + 1 - agent, 1:])
        np.testing.assert_array_equal(terminal["state"], state_before[world][vantage_plane_index(2)[agent]])
        if agent == 0:
            assert info["episode"]["l"] == max_cycles
            assert info["episode"]["r"] == pytest.approx(max_cycles * 2 * -0.4)
            assert info["is_success"] is False
        else:
            assert "episode" not in info and "is_success" not in info
    np.testing.assert_allclose(rewards, -0.8)


def test_termination_is_not_a_time_limit():
    env = make_env(num_envs=1)
    env.reset()
    env.venv.venv.world.place(np.array([[0, 10]]), np.array([[1, 11]]))
    actions = np.zeros((2, 5), dtype=np.int64)
    actions[:, 0] = 2  # both step east onto their goals
    _, rewards, dones, infos = env.step(actions)
    assert dones.tolist() == [True, True]
    assert [info["TimeLimit.truncated"] for info in infos] == [False, False]
    assert infos[0]["episode"]["l"] == 1 and infos[0]["episode"]["r"] == 0.0 and infos[0]["is_success"] is True
    assert "terminal_observation" in infos[1] and "episode" not in infos[1]
    assert rewards.tolist() == [0.0, 0.0]


def test_seeded_runs_are_identical_and_seeds_matter():
    def run(seed):
        env = make_env("commgrid/HiddenGoalNoisyComm-v0", num_envs=4, max_cycles=10)
        env.seed(seed)
        history = [env.reset()]
        rng = np.random.default_rng(0)
        for _ in range(30):
            obs, rewards, dones, _ = env.step(random_actions(env, rng))
            history.append({**obs, "rewards": rewards, "dones": dones})
        return history

    first, second, other = run(3), run(3), run(4)
    for a, b in zip(first, second, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    assert any(not np.array_equal(a["state"], c["state"]) for a, c in zip(first, other, strict=True))


def test_seed_is_used_once_and_none_draws_fresh():
    env = make_env(num_envs=2)
    assert env.seed(11) == [11, 12, 13, 14]
    first = env.reset()["state"]
    second = env.reset()["state"]  # continues the generator
    env.seed(11)
    again = env.reset()["state"]
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, second)
    assert all(isinstance(seed, int) for seed in env.seed(None))


def test_observations_are_fresh_arrays():
    env = make_env(num_envs=2)
    obs = env.reset()
    kept = {key: value.copy() for key, value in obs.items()}
    env.step(np.full((4, 5), 1, dtype=np.int64))
    for key in obs:
        np.testing.assert_array_equal(obs[key], kept[key])


def test_symbol_counters_match_the_bit_flip_rates():
    env = make_env("commgrid/HiddenGoalNoisyComm-v0", num_envs=16, message_bits=40)
    env.seed(0)
    env.reset()
    rng = np.random.default_rng(1)
    steps = 200
    for _ in range(steps):
        env.step(random_actions(env, rng))
    n = steps * 16 * 2 * 10
    assert env.symbols_delivered == n
    bit_error = 0.5 * 0.1 + 0.5 * 0.05  # uniform random bits through BitFlip(0.1, 0.05)
    expected = 1 - (1 - bit_error) ** 4
    assert_frequency(env.symbols_corrupted, n, expected)
    clean = make_env(num_envs=4)
    clean.reset()
    clean.step(random_actions(clean, rng))
    assert clean.symbols_corrupted == 0 and clean.symbols_delivered == 4 * 2 * 1


def test_no_comm_hides_every_message_even_over_noise():
    env = CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalNoisyComm-v0", 8, size=5), no_comm=True)
    env.reset()
    rng = np.random.default_rng(0)
    delivered = []
    for _ in range(20):
        obs, *_ = env.step(rng.integers(0, 5, (16, 1)))
        assert (obs["messages"] == 0).all()
        delivered.append(env.venv._received.mean())
    assert np.mean(delivered) == pytest.approx(0.1, abs=0.02)  # zeros sent, flipped to 1 w.p. 0.1 by the channel


def test_bad_inputs():
    with pytest.raises(TypeError, match="VectorCommChannel"):
        CommVecEnv(commgrid.make_vector("commgrid/HiddenGoal-v0", 2))
    with pytest.raises(ValueError, match="symbol_bits"):
        CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 2), symbol_bits=0)
    env = make_env(num_envs=2)
    env.reset()
    with pytest.raises(ValueError, match=r"shape \(4, 5\)"):
        env.step(np.zeros((4, 3), dtype=np.int64))
    with pytest.raises(ValueError, match="0 and 1"):
        env.step(np.full((4, 5), 2, dtype=np.int64))
    with pytest.raises(ValueError, match="step_async"):
        env.step_wait()
    env.set_options({"difficulty": 1})
    with pytest.raises(ValueError, match="no reset options"):
        env.reset()


def test_attribute_access():
    env = make_env(num_envs=2)
    assert env.get_attr("message_bits") == [4] * 4
    assert env.get_attr("num_agents", [1, 3]) == [2, 2]
    assert env.get_attr("render_mode") == [None] * 4
    assert env.render_mode is None
    with pytest.raises(AttributeError):
        env.get_attr("no_such_attribute")
    with pytest.raises(ValueError, match=r"in \[0, 4\)"):
        env.get_attr("message_bits", [4])
    env.reset()
    states = env.env_method("state", indices=[0, 2])
    assert len(states) == 2 and states[0].shape == (2, 4, 5, 5)
    env.set_attr("noise", BitFlip(0.5, 0.5))
    assert repr(env.venv.noise) == "BitFlip(p01=0.5, p10=0.5)"
    with pytest.raises(ValueError, match="all 4 slots"):
        env.set_attr("noise", None, indices=[0])
    assert env.env_is_wrapped(VectorCommChannel) == [True] * 4
    assert env.env_is_wrapped(commgrid.GridVectorEnv, [0]) == [True]
    assert env.env_is_wrapped(Monitor) == [False] * 4
    env.close()


def test_sb3_ppo_trains_on_the_adapter_and_counts_episodes_once():
    max_cycles = 8
    env = make_env(num_envs=4, max_cycles=max_cycles)
    model = PPO(
        "MultiInputPolicy",
        env,
        n_steps=32,
        batch_size=64,
        n_epochs=2,
        seed=0,
        policy_kwargs={
            "features_extractor_class": GridCommExtractor,
            "features_extractor_kwargs": TINY_EXTRACTOR,
            "share_features_extractor": False,
            "net_arch": [],
        },
    )
    model.learn(2560)
    assert model.num_timesteps == 2560
    episodes = list(model.ep_info_buffer)
    assert len(episodes) == 100  # the buffer is full: at least 1280 world-steps / 8 = 160 episodes ended
    assert all(1 <= episode["l"] <= max_cycles for episode in episodes)
    assert len(model.ep_success_buffer) == 100
    counter = make_env(num_envs=4, max_cycles=max_cycles)
    counter.reset()
    rng = np.random.default_rng(0)
    finished = episodes_seen = 0
    for _ in range(40):
        _, _, dones, infos = counter.step(random_actions(counter, rng))
        finished += int(dones.sum()) // 2
        episodes_seen += sum("episode" in info for info in infos)
    assert episodes_seen == finished >= 4 * (40 // max_cycles)


def _flat_env(max_cycles=16):
    return FlattenComm(CommChannel(HiddenGoal(size=5, max_cycles=max_cycles), message_bits=4))


def test_a_pickled_env_steps_like_the_original():
    assert _pickled_env_steps_like_the_original()  # supersuit's concat_vec_envs_v1 copies every env by pickling


def test_supersuit_sb3_path_steps_with_ppo():
    venv = concat_vec_envs_v1(
        pettingzoo_env_to_vec_env_v1(_flat_env()), num_vec_envs=1, base_class="stable_baselines3"
    )
    assert venv.num_envs == 2 and venv.action_space == spaces.MultiDiscrete([5, 2, 2, 2, 2])
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, policy_kwargs={"net_arch": [16]})
    model.learn(1024)  # PPO(seed=...) would raise here: supersuit's ConcatVecEnv has no seed()
    assert model.num_timesteps == 1024


def test_supersuit_own_sb3_wrapper_cannot_be_seeded():
    venv = concat_vec_envs_v1(pettingzoo_env_to_vec_env_v1(_flat_env()), num_vec_envs=1, base_class="stable_baselines3")
    with pytest.raises(AttributeError, match="seed"):  # the trap SupersuitVecEnv exists for
        PPO("MlpPolicy", venv, seed=0)


def _supersuit_fixed(max_cycles=16):
    concat = concat_vec_envs_v1(pettingzoo_env_to_vec_env_v1(_flat_env(max_cycles)), 1)
    return SupersuitVecEnv(concat)


def test_supersuit_fix_marks_truncation():
    venv = _supersuit_fixed(max_cycles=3)
    venv.seed(0)
    venv.reset()
    stay = np.zeros((2, 5), dtype=np.int64)
    for step in range(3):
        _, _, dones, infos = venv.step(stay)
        assert dones.tolist() == [step == 2] * 2
        assert [info["TimeLimit.truncated"] for info in infos] == [step == 2] * 2
    assert "terminal_observation" in infos[0]
    with pytest.raises(TypeError, match="gymnasium"):
        SupersuitVecEnv(concat_vec_envs_v1(pettingzoo_env_to_vec_env_v1(_flat_env()), 1,
                                                     base_class="stable_baselines3"))


def test_supersuit_fix_is_seedable_and_deterministic():
    def train():
        model = PPO("MlpPolicy", VecMonitor(_supersuit_fixed()), n_steps=64, batch_size=64, n_epochs=1, seed=0,
                    policy_kwargs={"net_arch": [16]})
        model.learn(1024)
        return model

    first, second = train(), train()
    assert len(first.ep_info_buffer) > 0
    for a, b in zip(first.policy.parameters(), second.policy.parameters(), strict=True):
        assert th.equal(a, b)


def test_seeds_and_sizes_are_checked_by_type_and_value():
    env = make_env(num_envs=2)
    for bad in (1.5, "3", True):
        with pytest.raises(TypeError, match="seed"):
            env.seed(bad)
    with pytest.raises(ValueError, match="seed"):
        env.seed(-1)
    assert env.seed(np.int64(5))[:2] == [5, 6]
    with pytest.raises(TypeError, match="symbol_bits"):
        CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 2), symbol_bits=2.0)
    venv = _supersuit_fixed()
    with pytest.raises(TypeError, match="seed"):
        venv.seed(1.5)


def test_rcl_and_the_adapter_load_no_supersuit():
    code = "import sys, baselines.rcl, baselines.sb3_vecenv; print(any(m.startswith('supersuit') for m in sys.modules))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                            cwd=pathlib.Path(__file__).resolve().parents[1])
    assert result.stdout.strip() == "False"


@pytest.mark.parametrize("layout", ["hwc", "flat"])
def test_other_observation_layouts_are_refused_by_name(layout):
    venv = commgrid.make_vector("commgrid/HiddenGoalComm-v0", 2, size=3, observation_layout=layout)
    with pytest.raises(ValueError, match=f"observation_layout='chw'.*got observation_layout='{layout}'"):
        CommVecEnv(venv)
    assert CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 2, size=3, observation_layout="chw"))


def test_shared_state_planes_stay_last_from_every_vantage():
    venv = commgrid.make_vector("commgrid/HiddenGoalComm-v0", 2, size=5, message_bits=4)
    plain_state = venv.state
    shared = np.random.default_rng(0).integers(0, 2, (2, 1, 5, 5)).astype(np.float32)  # e.g. an obstacle map
    venv.state_space = spaces.Box(0, 1, (5, 5, 5), np.float32)
    venv.state = lambda: np.concatenate([plain_state(), shared], axis=1)
    env = CommVecEnv(venv)
    obs = env.reset()
    assert obs["state"].shape == (4, 5, 5, 5)
    state = venv.state()
    for world in range(2):
        for agent, order in enumerate(vantage_plane_index(2, shared_planes=1)):
            np.testing.assert_array_equal(obs["state"][world * 2 + agent], state[world, order])
            np.testing.assert_array_equal(obs["state"][world * 2 + agent, -1], shared[world, 0])
