"""The batched comm face, the comm ids, and one channel implementation behind both faces."""

from __future__ import annotations

import numpy as np
import pettingzoo
import pettingzoo.test as pzt
import pytest
from gymnasium import spaces

import commgrid
from commgrid import COMM_ENV_IDS, GridVectorEnv, HiddenGoal
from wrappers import BitFlip, CommChannel, GilbertElliott, MessageDrop, VectorCommChannel
from wrappers.comm import BLOCK_BITS


def make(face, env_id, **kwargs):
    """``pettingzoo.make`` where pettingzoo has a registry (>= 1.27), else commgrid's own builders of the id."""
    if commgrid.PETTINGZOO_REGISTRY:
        return pettingzoo.make(face, env_id, **kwargs)
    return (commgrid.make_parallel if face == "parallel" else commgrid.make_aec)(env_id, **kwargs)


@pytest.mark.parametrize("env_id", COMM_ENV_IDS)
def test_comm_ids_pass_pettingzoo_checks(env_id):
    pzt.parallel_api_test(make("parallel", env_id), num_cycles=200)
    pzt.api_test(make("aec", env_id), num_cycles=100)


@pytest.mark.parametrize(
    ("env_id", "noise"),
    [
        ("commgrid/HiddenGoalComm-v0", "None"),
        ("commgrid/HiddenGoalNoisyComm-v0", "BitFlip(p01=0.1, p10=0.05)"),
        ("commgrid/CoordinatedSearchComm-v0", "None"),
        ("commgrid/CoordinatedSearchNoisyComm-v0", "BitFlip(p01=0.02, p10=0.01)"),
    ],
)
def test_comm_ids_carry_the_paper_settings(env_id, noise):
    env = make("parallel", env_id)
    assert env.action_space("agent_0")["message"].n == 40
    assert repr(getattr(env, "noise", None)) == noise
    venv = commgrid.make_vector(env_id, 3)
    assert venv.message_bits == 40
    assert repr(venv.noise) == noise
    small = make("parallel", env_id, message_bits=8, size=6)
    assert small.observation_space("agent_1")["messages"].n == 8
    assert small.unwrapped.world.size == 6


@pytest.mark.parametrize(
    "noise_factory",
    [
        lambda: None,
        lambda: BitFlip(0.1, 0.05),
        lambda: GilbertElliott(0.1, 0.3, 0.01, 0.4),
        lambda: MessageDrop(0.2),
        lambda: MessageDrop(0.2) | BitFlip(0.1, 0.05),
    ],
    ids=["noise-free", "bitflip", "gilbert-elliott", "drop", "drop+bitflip"],
)
def test_both_faces_deliver_the_same_bits(noise_factory):
    """For the memoryless models, over three blocks of drawn-ahead masks (819 steps of 80 bits each)."""
    bits, seed = 40, 21
    steps_per_block = BLOCK_BITS // (2 * bits)
    kwargs = {"size": 5, "max_cycles": 20}
    env = CommChannel(HiddenGoal(**kwargs), message_bits=bits, noise=noise_factory())
    venv = VectorCommChannel(GridVectorEnv(HiddenGoal, 1, **kwargs), bits, noise=noise_factory())
    obs, _ = env.reset(seed=seed)
    vobs, _ = venv.reset(seed=seed)
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(2 * steps_per_block + 50):
        for i, agent in enumerate(env.possible_agents):
            np.testing.assert_array_equal(obs[agent]["messages"], vobs["messages"][0, i])
            np.testing.assert_array_equal(obs[agent]["observation"], vobs["observation"][0, i])
        moves = rng.integers(0, 5, (1, 2))
        sent = rng.random((1, 2, bits)) < 0.5
        obs, *_ = env.step({a: {"action": int(moves[0, i]), "message": sent[0, i].astype(np.int8)}
                            for i, a in enumerate(env.possible_agents)})
        vobs, _, _, _, info = venv.step(moves, sent)
        if not env.agents:
            episodes += 1
            for i, agent in enumerate(env.possible_agents):
                np.testing.assert_array_equal(obs[agent]["messages"], info["final_messages"][0, i])
            obs, _ = env.reset()
    assert episodes > 80


@pytest.mark.parametrize("num_agents", [2, 3])
def test_the_batched_face_delivers_what_deliver_does_through_the_same_noise(num_agents):
    """The face routes, corrupts and lays the links out itself (through ``DrawnAhead.flip_in_place`` while a block
    of positions serves its calls): the bits of ``wrappers.routing.deliver`` with the same drawn-ahead model and
    generator, over two blocks of positions and the resets of finished worlds."""
    from wrappers.comm import channel_noise
    from wrappers.noise import SPARSE_BLOCK_BITS
    from wrappers.routing import channel_generator, deliver

    num_envs, bits, seed = 1024, 40, 5
    venv = VectorCommChannel(GridVectorEnv(HiddenGoal, num_envs, num_agents=num_agents, max_cycles=30), bits,
                             noise=BitFlip(0.1, 0.05))
    noise, rng = channel_noise(BitFlip(0.1, 0.05)), channel_generator(seed)
    venv.reset(seed=seed)
    links_bits = num_envs * num_agents * (num_agents - 1) * bits
    steps = SPARSE_BLOCK_BITS // links_bits + 10
    sampler = np.random.default_rng(6)
    for step in range(steps):
        sent = sampler.random((num_envs, num_agents, bits)) < 0.5
        obs, _, _, _, info = venv.step(np.zeros((num_envs, num_agents), int), sent)
        want = deliver(sent, noise, rng).view(np.int8)
        if "final_index" in info:
            np.testing.assert_array_equal(info["final_messages"], want[info["final_index"]])
            want[info["final_index"]] = 0
        np.testing.assert_array_equal(obs["messages"], want, err_msg=f"step {step}")
    assert noise.calls_left == venv._noise.calls_left < SPARSE_BLOCK_BITS // links_bits - 5  # in the second block


def test_batched_timing_routing_and_reset():
    venv = VectorCommChannel(GridVectorEnv(HiddenGoal, 8, num_agents=3, size=5, max_cycles=4), 5)
    obs, _ = venv.reset(seed=0)
    assert not obs["messages"].any()
    rng = np.random.default_rng(1)
    for step in range(1, 9):
        sent = rng.random((8, 3, 5)) < 0.5
        obs, _, _, truncated, info = venv.step(np.zeros((8, 3), dtype=np.int64), sent)
        received = obs["messages"].reshape(8, 3, 2, 5)
        delivered = info["final_messages"].reshape(-1, 3, 2, 5) if step % 4 == 0 else received
        # receiver 0 hears 1 then 2; receiver 1 hears 0 then 2; receiver 2 hears 0 then 1
        for receiver, senders in enumerate([(1, 2), (0, 2), (0, 1)]):
            for slot, sender in enumerate(senders):
                np.testing.assert_array_equal(delivered[:, receiver, slot], sent[:, sender])
        if step % 4 == 0:
            assert truncated.all() and not obs["messages"].any()


def test_batched_noise_rates_match_bitflip():
    venv = VectorCommChannel(GridVectorEnv(HiddenGoal, 256), 40, noise=BitFlip(0.1, 0.05))
    venv.reset(seed=3)
    rng = np.random.default_rng(2)
    flips01 = zeros = flips10 = ones = 0
    for _ in range(20):
        sent = rng.random((256, 2, 40)) < 0.5
        obs, *_ = venv.step(np.zeros((256, 2), dtype=np.int64), sent)
        expected = sent[:, ::-1]  # with two agents each receives the other's message
        got = obs["messages"].astype(bool)
        flips01 += np.count_nonzero(~expected & got)
        zeros += np.count_nonzero(~expected)
        flips10 += np.count_nonzero(expected & ~got)
        ones += np.count_nonzero(expected)
    for count, total, p in ((flips01, zeros, 0.1), (flips10, ones, 0.05)):
        assert abs(count / total - p) < 5 * np.sqrt(p * (1 - p) / total)


def test_batched_bad_input():
    venv = VectorCommChannel(GridVectorEnv(HiddenGoal, 2), 4)
    with pytest.raises(ValueError, match="reset"):
        venv.step(np.zeros((2, 2), dtype=np.int64), np.zeros((2, 2, 4), dtype=bool))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(2, 2, 4\)"):
        venv.step(np.zeros((2, 2), dtype=np.int64), np.zeros((2, 2, 5), dtype=bool))
    with pytest.raises(ValueError, match=r"only 0 and 1, got values \[2\]"):
        venv.step(np.zeros((2, 2), dtype=np.int64), np.full((2, 2, 4), 2))
    with pytest.raises(TypeError, match="float"):
        venv.step(np.zeros((2, 2), dtype=np.int64), np.zeros((2, 2, 4)))
    with pytest.raises(ValueError, match="message_bits"):
        VectorCommChannel(GridVectorEnv(HiddenGoal, 2), 0)
    with pytest.raises(TypeError, match=r"message_bits must be an int, got 4\.0"):
        VectorCommChannel(GridVectorEnv(HiddenGoal, 2), 4.0)
    with pytest.raises(TypeError, match="noise"):
        VectorCommChannel(GridVectorEnv(HiddenGoal, 2), 4, noise=0.1)
    with pytest.raises(ValueError, match="distance_metric"):
        VectorCommChannel(GridVectorEnv(HiddenGoal, 2), 4, distance_metric="euclid")
    with pytest.raises(ValueError, match="message_space"):
        VectorCommChannel(GridVectorEnv(HiddenGoal, 2), 4, message_space="bits")
    for seed, error in ((-1, ValueError), (1.5, TypeError), (True, TypeError), (2**64, ValueError)):
        with pytest.raises(error, match="seed"):
            venv.reset(seed=seed)


@pytest.mark.parametrize("not_an_env", [HiddenGoal(), "commgrid/HiddenGoal-v0", None, GridVectorEnv],
                         ids=["parallel-env", "str", "none", "class"])
def test_vector_comm_channel_refuses_what_is_not_a_batched_env(not_an_env):
    with pytest.raises(TypeError, match=f"venv must be a batched env.*got {type(not_an_env).__name__}"):
        VectorCommChannel(not_an_env)


def test_batched_message_spaces_follow_the_option():
    binary = VectorCommChannel(GridVectorEnv(HiddenGoal, 2, num_agents=3), 4)
    assert binary.single_message_space == spaces.MultiBinary(4)
    assert binary.single_messages_space == spaces.MultiBinary(8)
    discrete = VectorCommChannel(GridVectorEnv(HiddenGoal, 2, num_agents=3), 4, message_space="multidiscrete")
    assert discrete.single_message_space == spaces.MultiDiscrete([2] * 4, dtype=np.int8)
    obs, _ = discrete.reset(seed=0)
    obs, *_ = discrete.step(np.zeros((2, 3), dtype=np.int64), np.ones((2, 3, 4), dtype=np.int8))
    assert all(discrete.single_messages_space.contains(row) for row in obs["messages"].reshape(-1, 8))


@pytest.mark.parametrize("env_id", ["commgrid/HiddenGoalNoisyComm-v0", "commgrid/CoordinatedSearchNoisyComm-v0"])
def test_pickled_and_copied_noisy_envs_continue_identically_mid_block(env_id):
    import copy
    import pickle

    env = commgrid.make_parallel(env_id, size=6)
    env.reset(seed=5)
    rng = np.random.default_rng(1)

    def random_actions():
        message = {a: rng.integers(0, 2, 40).astype(np.int8) for a in env.agents}
        return {a: {"action": int(rng.integers(5)), "message": message[a]} for a in env.agents}

    steps_per_block = BLOCK_BITS // (2 * 40)
    for _ in range(30):  # part-way through the first block of drawn-ahead masks
        if not env.agents:
            env.reset()
        env.step(random_actions())
    clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    for _ in range(2 * steps_per_block):  # and across the next block boundaries
        if not env.agents:
            for e in (env, *clones):
                e.reset()
        actions = random_actions()
        expected, *_ = env.step(actions)
        for clone in clones:
            got, *_ = clone.step(actions)
            for agent in expected:
                np.testing.assert_array_equal(got[agent]["messages"], expected[agent]["messages"])


@pytest.mark.parametrize("noise", [None, BitFlip(0.1, 0.05)], ids=["clean", "noisy"])
def test_batched_messages_are_new_arrays_that_later_steps_leave_alone(noise):
    venv = VectorCommChannel(GridVectorEnv(HiddenGoal, 4, size=5, max_cycles=3), 6, noise=noise)
    obs, _ = venv.reset(seed=0)
    rng = np.random.default_rng(0)
    kept = [(obs["messages"], obs["messages"].copy())]
    for _ in range(7):  # past two episode ends, where finished worlds' messages are zeroed
        sent = rng.random((4, 2, 6)) < 0.5
        obs, _, _, truncated, info = venv.step(np.zeros((4, 2), dtype=np.int64), sent)
        assert obs["messages"].dtype == np.int8 and obs["messages"].flags.writeable
        if truncated.any():
            assert not obs["messages"][info["final_index"]].any()
        kept.append((obs["messages"], obs["messages"].copy()))
    for messages, copy in kept:
        np.testing.assert_array_equal(messages, copy)
