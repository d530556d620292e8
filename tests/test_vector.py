"""The batched face (commgrid.vector): one world equals the PettingZoo face step for step; statistics; bad input."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from conftest import assert_step_alike, stepped_through_a_synchronized_truncation

from commgrid import CoordinatedSearch, GridVectorEnv, HiddenGoal
from commgrid.vector import ReusedZeros


@pytest.mark.parametrize("task", [HiddenGoal, CoordinatedSearch])
def test_parallel_and_vector_faces_agree(task):
    kwargs = {"size": 5, "max_cycles": 25}
    env = task(**kwargs)
    venv = GridVectorEnv(task, num_envs=1, **kwargs)
    obs, _ = env.reset(seed=11)
    vobs, _ = venv.reset(seed=11)
    rng = np.random.default_rng(5)
    finished = 0
    for _ in range(1500):
        np.testing.assert_array_equal(np.stack(list(obs.values())), vobs[0])
        np.testing.assert_array_equal(env.state(), venv.state()[0])
        actions = rng.integers(0, 5, (1, 2))
        obs, rewards, terms, truncs, _ = env.step(dict(zip(env.possible_agents, actions[0].tolist())))
        vobs, vrewards, vterm, vtrunc, info = venv.step(actions)
        np.testing.assert_array_equal(list(rewards.values()), vrewards[0])
        assert terms["agent_0"] == vterm[0] and truncs["agent_0"] == vtrunc[0]
        if not env.agents:
            finished += 1
            np.testing.assert_array_equal(np.stack(list(obs.values())), info["final_obs"][0])
            obs, _ = env.reset()
    assert finished > 20


def test_vector_episode_statistics():
    venv = GridVectorEnv(HiddenGoal, num_envs=64, size=4, max_cycles=12)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    returns = np.zeros(64)
    lengths = np.zeros(64, dtype=int)
    seen = 0
    for _ in range(200):
        _, rewards, terminated, truncated, info = venv.step(rng.integers(0, 5, (64, 2)))
        returns += rewards[:, 0]
        lengths += 1
        if "final_index" in info:
            index = info["final_index"]
            np.testing.assert_allclose(info["episode"]["team_return"], returns[index], rtol=1e-5)
            np.testing.assert_array_equal(info["episode"]["length"], lengths[index])
            np.testing.assert_array_equal(info["episode"]["success"], terminated[index])
            assert np.all(terminated[index] | truncated[index])
            seen += len(index)
            returns[index] = 0
            lengths[index] = 0
    assert seen > 500 and lengths.max() <= 12


def address(array: np.ndarray) -> int:
    return array.__array_interface__["data"][0]


@pytest.mark.parametrize("task", [HiddenGoal, CoordinatedSearch])
def test_final_arrays_are_the_world_before_its_reset_and_never_change_while_held(task):
    # worlds finish at different steps and all together (max_cycles), so the final arrays' rows vary from 1 to N
    kwargs = {"size": 6, "max_cycles": 7, "obstacle_density": 0.1}
    venv, shadow = GridVectorEnv(task, num_envs=16, **kwargs), GridVectorEnv(task, num_envs=16, **kwargs)
    venv.reset(seed=8)
    shadow.reset(seed=8)
    rng = np.random.default_rng(8)
    held, sizes = [], set()
    for t in range(150):
        actions = rng.integers(0, 5, (16, 2))
        *_, info = venv.step(actions)
        shadow.world.step(actions)  # stepped without the face's reset: it holds every world's final arrays
        if "final_index" not in info:
            continue
        index = info["final_index"]
        sizes.add(len(index))
        np.testing.assert_array_equal(info["final_obs"], shadow.world.obs[index])
        np.testing.assert_array_equal(info["final_state"], shadow.world.state(index))
        shadow.world.reset(shadow._rng, index)
        if t % 3 == 0:  # keep some infos, drop the others (whose memory is then reused)
            held.append((info, info["final_obs"].copy(), info["final_state"].copy()))
    assert len(sizes) > 3 and 16 in sizes and len(held) > 5
    for info, final_obs, final_state in held:
        np.testing.assert_array_equal(info["final_obs"], final_obs)
        np.testing.assert_array_equal(info["final_state"], final_state)


def test_reused_zeros_reuses_only_released_memory():
    buffer = ReusedZeros((8, 4, 5), np.float32)
    first = buffer.filled(8, [np.array([0, 21, 159])], [np.array([1.0, 2.0, 3.0])])
    second = buffer.filled(3, [np.array([7, 8])])
    assert address(second) != address(first)  # ``first`` is held: fresh memory, and ``first`` keeps its values
    assert first.reshape(-1)[[0, 21, 159]].tolist() == [1.0, 2.0, 3.0] and first.sum() == 6.0
    view = second[1:]
    del first, second
    third = buffer.filled(2, [np.array([39])])  # a view of ``second`` is held: fresh memory again
    assert address(third) != address(view) - view.strides[0]
    assert view.sum() == 0.0
    del view
    fourth = buffer.filled(1, [np.array([4])])  # ``third`` is held, so this is fresh too
    del third
    kept = address(fourth)
    del fourth
    fifth = buffer.filled(2, [np.array([25])])  # nothing held: the same memory, the old entry cleared
    assert address(fifth) == kept
    expected = np.zeros((8, 4, 5), np.float32)
    expected.reshape(-1)[25] = 1.0
    np.testing.assert_array_equal(fifth.base, expected)
    assert fifth.shape == (2, 4, 5)


def test_reused_buffers_are_left_out_of_pickles():
    fresh = GridVectorEnv(HiddenGoal, num_envs=64, size=12, max_cycles=3)
    fresh.reset(seed=1)
    venv = stepped_through_a_synchronized_truncation()
    # the final observations alone would add 64 * 2 * 2 * 144 * 4 bytes
    assert abs(len(pickle.dumps(venv)) - len(pickle.dumps(fresh))) < 1000
    assert_step_alike([venv, pickle.loads(pickle.dumps(venv))])


def test_bad_vector_input():
    venv = GridVectorEnv(HiddenGoal, num_envs=4)
    with pytest.raises(ValueError, match="reset"):
        venv.step(np.zeros((4, 2), dtype=np.int64))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        venv.step(np.zeros((3, 2), dtype=np.int64))
    with pytest.raises(TypeError, match="float"):
        venv.step(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="5"):
        venv.step(np.full((4, 2), 5))
    with pytest.raises(ValueError, match="sensor_range must be >= 0, got -1"):
        CoordinatedSearch(sensor_range=-1)
    with pytest.raises(ValueError, match="num_agents must be >= 2, got 1"):
        HiddenGoal(num_agents=1)
