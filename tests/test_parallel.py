"""The PettingZoo face (commgrid.parallel): PettingZoo's checkers on every task id, determinism, bad input."""

from __future__ import annotations

import types

import numpy as np
import pettingzoo
import pettingzoo.test as pzt
import pytest
from pettingzoo.utils import parallel_to_aec

import commgrid
from commgrid import ENV_IDS, CoordinatedSearch, GridVectorEnv, HiddenGoal
from commgrid.registration import PETTINGZOO_REGISTRY


# ---------------------------------------------------------------------------------------------------------------
# determinism and the two faces
# ---------------------------------------------------------------------------------------------------------------
def rollout(env, seed, steps, action_seed=0):
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    trace = [np.stack(list(obs.values()))]
    for _ in range(steps):
        if not env.agents:
            obs, _ = env.reset()
            trace.append(np.stack(list(obs.values())))
        obs, rewards, *_ = env.step({a: int(rng.integers(5)) for a in env.agents})
        trace.append(np.stack(list(obs.values())))
        trace.append(np.array(list(rewards.values())))
    return trace


# ---------------------------------------------------------------------------------------------------------------
# PettingZoo and gymnasium checkers on every registered id
# ---------------------------------------------------------------------------------------------------------------
NEEDS_REGISTRY = pytest.mark.skipif(not PETTINGZOO_REGISTRY, reason="pettingzoo < 1.27 has no pettingzoo.make")


@NEEDS_REGISTRY
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pettingzoo_parallel_api(env_id):
    pzt.parallel_api_test(pettingzoo.make("parallel", env_id), num_cycles=300)


@NEEDS_REGISTRY
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pettingzoo_aec_api(env_id):
    pzt.api_test(pettingzoo.make("aec", env_id), num_cycles=300)
    pzt.api_test(parallel_to_aec(commgrid.make_parallel(env_id, size=5, num_agents=3)), num_cycles=100)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pettingzoo_render(env_id):
    pzt.render_test(lambda render_mode=None: parallel_to_aec(commgrid.make_parallel(env_id, render_mode=render_mode)))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pettingzoo_state(env_id):
    pzt.state_test(parallel_to_aec(commgrid.make_parallel(env_id)), commgrid.make_parallel(env_id))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pettingzoo_max_cycles(env_id):
    module = types.SimpleNamespace(
        parallel_env=lambda **kw: commgrid.make_parallel(env_id, **kw),
        env=lambda **kw: commgrid.make_aec(env_id, **kw),
    )
    pzt.max_cycles_test(module)


@pytest.mark.parametrize("task", [HiddenGoal, CoordinatedSearch])
def test_multi_step_determinism(task):
    a = rollout(task(max_cycles=30), seed=7, steps=400)
    b = rollout(task(max_cycles=30), seed=7, steps=400)
    c = rollout(task(max_cycles=30), seed=8, steps=400)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(x.shape == y.shape and np.array_equal(x, y) for x, y in zip(a, c))


# ---------------------------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("task", [HiddenGoal, CoordinatedSearch])
def test_bad_actions(task):
    env = task()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="7"):
        env.step({"agent_0": 7, "agent_1": 0})
    with pytest.raises(ValueError, match="-1"):
        env.step({"agent_0": 0, "agent_1": -1})
    with pytest.raises(TypeError, match=r"1\.5"):
        env.step({"agent_0": 1.5, "agent_1": 0})
    with pytest.raises(TypeError, match="'north'"):
        env.step({"agent_0": "north", "agent_1": 0})
    with pytest.raises(ValueError, match="agent_9"):
        env.step({"agent_0": 0, "agent_9": 0})
    with pytest.raises(ValueError, match="agent_9"):
        env.observation_space("agent_9")
    with pytest.raises(TypeError, match="dict"):
        env.step([0, 0])


def test_action_picker_and_validate_actions_take_the_agents_in_order():
    import pickle

    from commgrid.parallel import action_picker, validate_actions

    actions = {"agent_0": 3, "agent_1": np.int64(4), "agent_2": 0}
    for agents in (["agent_1"], ["agent_2", "agent_0"]):
        picker = pickle.loads(pickle.dumps(action_picker(agents)))  # envs holding one pickle
        assert picker(actions) == tuple(actions[agent] for agent in agents)
    with pytest.raises(KeyError, match="agent_9"):
        action_picker(["agent_9"])(actions)
    moves = validate_actions(actions, ["agent_0", "agent_1", "agent_2"])
    assert moves == [3, 4, 0] and all(type(move) is int for move in moves)
    assert type(validate_actions({"agent_0": 1, "agent_1": 2}, ["agent_0", "agent_1"])) is list


def test_spaces_built_once_and_bools():
    env = CoordinatedSearch()
    assert env.observation_space("agent_0") is env.observation_space("agent_0")
    assert env.observation_space("agent_0") is env.observation_space("agent_1")
    env.reset(seed=0)
    _, _, terms, truncs, _ = env.step({"agent_0": 0, "agent_1": 0})
    assert all(type(v) is bool for v in [*terms.values(), *truncs.values()])


@pytest.mark.parametrize("task", [HiddenGoal, CoordinatedSearch])
def test_pickled_and_copied_envs_continue_identically(task):
    import copy
    import pickle

    env = task(size=6)
    env.reset(seed=4)
    clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    rng = np.random.default_rng(0)
    for _ in range(40):
        if not env.agents:
            for e in (env, *clones):
                e.reset()
        actions = {agent: int(rng.integers(5)) for agent in env.agents}
        expected = env.step(actions)
        for clone in clones:
            got = clone.step(actions)
            for mine, theirs in zip(expected[:2], got[:2]):
                assert all(np.array_equal(mine[agent], theirs[agent]) for agent in mine)


@pytest.mark.parametrize(
    ("seed", "error"), [(1.5, TypeError), ("3", TypeError), (True, TypeError), (np.array(3), TypeError),
                        (-1, ValueError), (2**70, ValueError)],
)
def test_every_face_refuses_a_bad_seed_before_changing_anything(seed, error):
    parallel, joint, vector = HiddenGoal(size=5), commgrid.JointEnv(HiddenGoal(size=5)), GridVectorEnv(HiddenGoal, 3)
    for env in (parallel, joint, vector):
        env.reset(seed=0)
    before = [parallel.state(), joint.parallel_env.state(), vector.state()]
    rng_states = [parallel._rng.bit_generator.state, joint.parallel_env._rng.bit_generator.state,
                  vector._rng.bit_generator.state]
    for env in (parallel, joint, vector):
        with pytest.raises(error, match="seed"):
            env.reset(seed=seed)
    after = [parallel.state(), joint.parallel_env.state(), vector.state()]
    assert all(np.array_equal(a, b) for a, b in zip(before, after))
    assert rng_states == [parallel._rng.bit_generator.state, joint.parallel_env._rng.bit_generator.state,
                          vector._rng.bit_generator.state]
    assert parallel.reset(seed=np.uint64(2**64 - 1))[0] and vector.reset(seed=np.int32(7))[0].shape[0] == 3
