"""The registered ids: one rule for every option on every face, the layouts and message spaces, pickling."""

from __future__ import annotations

import pickle
import warnings

import gymnasium
import numpy as np
import pettingzoo
import pettingzoo.test as pzt  # the module, not its test_* names, so pytest collects nothing from it
import pytest
from gymnasium import spaces

import commgrid
from commgrid.layout import to_layout
from commgrid.registration import PETTINGZOO_REGISTRY
from wrappers import BitFlip, MessageDrop

ALL_IDS = (*commgrid.ENV_IDS, *commgrid.COMM_ENV_IDS)
PAPER = {"HiddenGoal": "BitFlip(p01=0.1, p10=0.05)", "CoordinatedSearch": "BitFlip(p01=0.02, p10=0.01)"}
needs_registry = pytest.mark.skipif(not PETTINGZOO_REGISTRY, reason="pettingzoo < 1.27 has no env registry")


def task_of(env_id):
    return "HiddenGoal" if env_id.startswith("commgrid/HiddenGoal") else "CoordinatedSearch"


def noise_cases(env_id):
    """(noise= argument or a marker for 'not given', the repr of the noise both faces must carry)."""
    default = PAPER[task_of(env_id)] if "Noisy" in env_id else "None"
    return [
        ("absent", default),
        (None, "None"),
        ("paper", PAPER[task_of(env_id)]),
        (BitFlip(0.3, 0.2), "BitFlip(p01=0.3, p10=0.2)"),
        ({"type": "MessageDrop", "p": 0.25}, "MessageDrop(p=0.25)"),
    ]


CASES = [(env_id, noise, expected) for env_id in commgrid.COMM_ENV_IDS for noise, expected in noise_cases(env_id)]


def faces(env_id, **kwargs):
    """The PettingZoo face (through the registry where pettingzoo has one) and the batched face (N = 1)."""
    parallel = pettingzoo.make("parallel", env_id, **kwargs) if PETTINGZOO_REGISTRY else commgrid.make_parallel(
        env_id, **kwargs)
    return parallel, commgrid.make_vector(env_id, 1, **kwargs)


@pytest.mark.parametrize(("env_id", "noise", "expected"), CASES, ids=[f"{c[0][9:]}-{c[2]}-{i % 5}"
                                                                      for i, c in enumerate(CASES)])
def test_noise_means_the_same_on_both_faces_of_every_comm_id(env_id, noise, expected):
    kwargs = {} if isinstance(noise, str) and noise == "absent" else {"noise": noise}
    env, venv = faces(env_id, size=5, message_bits=8, **kwargs)
    assert repr(env.noise) == repr(venv.noise) == expected
    obs, _ = env.reset(seed=11)
    vobs, _ = venv.reset(seed=11)
    rng = np.random.default_rng(0)
    for _ in range(40):  # the same bits arrive on both faces for the same seed
        if not env.agents:
            obs, _ = env.reset()
        moves = rng.integers(0, 5, (1, 2))
        sent = rng.integers(0, 2, (1, 2, 8)).astype(np.int8)
        obs, *_ = env.step({a: {"action": int(moves[0, i]), "message": sent[0, i]}
                            for i, a in enumerate(env.possible_agents)})
        vobs, *_ = venv.step(moves, sent)
        np.testing.assert_array_equal(np.stack([obs[a]["messages"] for a in env.possible_agents]),
                                      vobs["messages"][0])


@pytest.mark.parametrize("env_id", commgrid.COMM_ENV_IDS)
@pytest.mark.parametrize(("options", "error", "match"), [
    ({"noise": 0.1}, TypeError, "noise must be a wrappers.noise.ChannelNoise"),
    ({"noise": "loud"}, ValueError, "'paper' or None, got 'loud'"),
    ({"noise": {"type": "Loud"}}, ValueError, "unknown noise type 'Loud'"),
    ({"message_bits": 0}, ValueError, "message_bits must be >= 1"),
    ({"message_bits": 4.0}, TypeError, "message_bits must be an int"),
    ({"message_space": "bits"}, ValueError, "message_space must be one of"),
    ({"observation_layout": "whc"}, ValueError, "observation_layout must be one of"),
])
def test_bad_options_are_refused_alike_on_every_face(env_id, options, error, match):
    builders = [lambda: commgrid.make_parallel(env_id, **options), lambda: commgrid.make_vector(env_id, 2, **options),
                lambda: commgrid.make_aec(env_id, **options)]
    if PETTINGZOO_REGISTRY:
        builders.append(lambda: pettingzoo.make("parallel", env_id, **options))
    for build in builders:
        with pytest.raises(error, match=match):
            build()


@pytest.mark.parametrize("env_id", commgrid.ENV_IDS)
@pytest.mark.parametrize("option", ["noise", "message_bits", "message_space"])
def test_task_ids_refuse_channel_options_on_every_face(env_id, option):
    value = {"noise": BitFlip(0.1), "message_bits": 8, "message_space": "multidiscrete"}[option]
    builders = [lambda: commgrid.make_parallel(env_id, **{option: value}),
                lambda: commgrid.make_vector(env_id, 2, **{option: value}),
                lambda: gymnasium.make(f"commgrid:{env_id}", **{option: value})]
    for build in builders:
        with pytest.raises(TypeError, match=rf"{env_id} has no channel, so it takes no {option}; the comm ids"):
            build()


LAYOUT_CASES = [(env_id, layout, space) for env_id in ALL_IDS for layout in ("chw", "hwc", "flat")
                for space in (("multibinary", "multidiscrete") if "Comm" in env_id else (None,))]


def layout_kwargs(layout, space):
    return {"observation_layout": layout, **({} if space is None else {"message_space": space})}


@pytest.mark.parametrize(("env_id", "layout", "space"), LAYOUT_CASES,
                         ids=[f"{e[9:]}-{layout}-{s}" for e, layout, s in LAYOUT_CASES])
def test_every_id_passes_pettingzoo_checks_in_every_layout_and_message_space(env_id, layout, space):
    kwargs = {"size": 5, **layout_kwargs(layout, space)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pzt.parallel_api_test(commgrid.make_parallel(env_id, **kwargs), num_cycles=40)
        pzt.api_test(commgrid.make_aec(env_id, **kwargs), num_cycles=20)
    env, venv = faces(env_id, **kwargs)
    plane_space = env.observation_space("agent_0")
    if space is not None:
        message_type = spaces.MultiBinary if space == "multibinary" else spaces.MultiDiscrete
        assert isinstance(plane_space["messages"], message_type)
        assert isinstance(env.action_space("agent_0")["message"], message_type)
        assert venv.single_messages_space == plane_space["messages"]
        plane_space = plane_space["observation"]
    assert plane_space == venv.single_observation_space
    assert env.state_space == venv.state_space
    expected_shape = {"chw": (2, 5, 5), "hwc": (5, 5, 2), "flat": (50,)}[layout]
    if task_of(env_id) == "CoordinatedSearch":
        expected_shape = {"chw": (4, 5, 5), "hwc": (5, 5, 4), "flat": (100,)}[layout]
    assert plane_space.shape == expected_shape
    obs, _ = env.reset(seed=3)
    vobs, _ = venv.reset(seed=3)
    chw = commgrid.make_parallel(env_id, size=5)
    chw_obs, _ = chw.reset(seed=3)
    for i, agent in enumerate(env.possible_agents):
        own = obs[agent]["observation"] if space is not None else obs[agent]
        batched = vobs["observation"][0, i] if space is not None else vobs[0, i]
        reference = chw_obs[agent]["observation"] if space is not None else chw_obs[agent]
        np.testing.assert_array_equal(own, batched)
        np.testing.assert_array_equal(own, to_layout(reference, layout))
    assert env.state_space.contains(env.state())
    np.testing.assert_array_equal(env.state(), to_layout(chw.state(), layout))
    np.testing.assert_array_equal(venv.state()[0], env.state())


def test_batched_layout_transforms_the_final_observations_and_states():
    venv = commgrid.make_vector("commgrid/HiddenGoalNoisyComm-v0", 3, size=4, max_cycles=2, observation_layout="hwc")
    plain = commgrid.make_vector("commgrid/HiddenGoalNoisyComm-v0", 3, size=4, max_cycles=2)
    for env in (venv, plain):
        env.reset(seed=0)
    moves, bits = np.zeros((3, 2), dtype=np.int64), np.zeros((3, 2, 40), dtype=np.int8)
    for _ in range(2):
        info, plain_info = venv.step(moves, bits)[-1], plain.step(moves, bits)[-1]
    assert info["final_obs"].shape == (3, 2, 4, 4, 2) and info["final_state"].shape == (3, 4, 4, 4)
    np.testing.assert_array_equal(info["final_obs"], to_layout(plain_info["final_obs"], "hwc"))
    np.testing.assert_array_equal(info["final_state"], to_layout(plain_info["final_state"], "hwc"))
    np.testing.assert_array_equal(info["final_messages"], plain_info["final_messages"])


@pytest.mark.parametrize("layout", ["chw", "hwc", "flat"])
def test_gymnasium_joint_view_takes_the_layout_and_pickles(layout):
    env = gymnasium.make("commgrid:commgrid/HiddenGoal-v0", size=5, observation_layout=layout)
    obs, _ = env.reset(seed=0)
    clone = pickle.loads(pickle.dumps(env))
    env.action_space.seed(0)  # the same moves every run; on 5x5 an episode may still end within them
    for _ in range(5):
        action = env.action_space.sample()
        obs, reward, terminated, truncated, _ = env.step(action)
        clone_obs, clone_reward, clone_terminated, clone_truncated, _ = clone.step(action)
        assert (reward, terminated, truncated) == (clone_reward, clone_terminated, clone_truncated)
        for agent in obs:
            np.testing.assert_array_equal(obs[agent], clone_obs[agent])
        if terminated or truncated:  # both ended alike: start both again
            obs, _ = env.reset(seed=1)
            clone.reset(seed=1)
    assert obs["agent_0"].shape == {"chw": (2, 5, 5), "hwc": (5, 5, 2), "flat": (50,)}[layout]
    again = gymnasium.make(gymnasium.envs.registration.EnvSpec.from_json(env.spec.to_json()))
    assert again.observation_space == env.observation_space


@needs_registry
@pytest.mark.parametrize("env_id", ALL_IDS)
def test_registry_envs_pickle_on_both_pettingzoo_faces(env_id):
    for face in ("parallel", "aec"):
        env = pettingzoo.make(face, env_id, observation_layout="flat")
        env.reset(seed=1)
        assert pickle.loads(pickle.dumps(env)).possible_agents == env.possible_agents


def test_noise_given_to_the_registry_is_the_channels():
    noise = MessageDrop(0.5)
    env = commgrid.make_parallel("commgrid/CoordinatedSearchComm-v0", noise=noise)
    assert env.noise is noise
    assert commgrid.make_vector("commgrid/CoordinatedSearchComm-v0", 2, noise=noise).noise is noise


def test_unknown_ids_are_refused():
    with pytest.raises(ValueError, match="unknown commgrid id 'commgrid/Nope-v0'"):
        commgrid.make_parallel("commgrid/Nope-v0")
    with pytest.raises(TypeError, match="env_id must be a str"):
        commgrid.make_vector(3, 2)


@pytest.mark.skipif(not PETTINGZOO_REGISTRY, reason="pettingzoo < 1.27 has no pettingzoo.make")
@pytest.mark.parametrize("env_id", commgrid.ENV_IDS)
def test_registry_kwargs_pass_through(env_id):
    env = pettingzoo.make("parallel", env_id, size=7, num_agents=3, max_cycles=9)
    assert (env.world.size, env.world.num_agents, env.world.max_cycles) == (7, 3, 9)
    assert env.possible_agents == ["agent_0", "agent_1", "agent_2"]


@pytest.mark.skipif(not PETTINGZOO_REGISTRY, reason="pettingzoo < 1.27 has no pettingzoo.make")
def test_unknown_ids_raise():
    with pytest.raises(ValueError, match="HiddenGoal-v9"):
        commgrid.make_parallel("commgrid/HiddenGoal-v9")
    with pytest.raises(pettingzoo.env_registry.exceptions.PettingZooRegistryError):
        pettingzoo.make("parallel", "commgrid/Nope-v0")
    with pytest.raises(gymnasium.error.Error):
        gymnasium.make("commgrid:commgrid/Nope-v0")
