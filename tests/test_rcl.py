"""RCL on SB3: training on every comm id, metrics, the actor/critic split, predict, determinism, save/load."""

from __future__ import annotations

import base64
import json
import pathlib
import pickle
import random
import zipfile

import numpy as np
import pettingzoo
import pytest
import torch as th
from conftest import assert_frequency, binomial_tolerance
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import MultiCategoricalDistribution
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.utils import safe_mean

import commgrid
from baselines.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from baselines.experiment import training_statistics
from baselines.rcl import (
    RCL,
    GridCommExtractor,
    GroupedMultiCategoricalDistribution,
    RCLPolicy,
    RecurrentRCLPolicy,
    StateExtractor,
)
from baselines.sb3_vecenv import CommVecEnv

TINY = {
    "features_extractor_kwargs": {"conv_channels": 4, "message_dim": 8, "features_dim": 16},
    "critic_extractor_kwargs": {"conv_channels": 4, "message_dim": 8},
}
TINY_LSTM = {**TINY, "lstm_hidden_size": 8}
ENV_KWARGS = {"size": 5, "max_cycles": 16}
ROLLOUT = {"ppo": {"n_steps": 32, "batch_size": 128, "n_epochs": 2}, "a2c": {"n_steps": 8}}


class Capture(KVWriter):
    """Keep every dump of SB3's logger."""

    def __init__(self) -> None:
        self.rows: list[dict] = []

    def write(self, key_values: dict, key_excluded: dict, step: int = 0) -> None:
        self.rows.append(dict(key_values))

    def close(self) -> None:
        pass


def tiny_rcl(env_id="commgrid/HiddenGoalComm-v0", algo="ppo", recurrent=False, seed=0, **kwargs):
    kwargs = {"n_envs": 4, "env_kwargs": ENV_KWARGS, **ROLLOUT[algo], **kwargs}
    policy_kwargs = TINY_LSTM if recurrent else TINY
    return RCL(env_id, algo=algo, recurrent=recurrent, seed=seed, policy_kwargs=policy_kwargs, **kwargs)


def captured(model):
    capture = Capture()
    model.set_logger(Logger(folder=None, output_formats=[capture]))
    return capture


def parameters(model):
    return {name: value.clone() for name, value in model.policy.state_dict().items()}


def comm_obs(env_id="commgrid/HiddenGoalComm-v0", worlds=3, seed=1, **kwargs):
    venv = commgrid.make_vector(env_id, worlds, **{**ENV_KWARGS, **kwargs})
    obs, _ = venv.reset(seed=seed)
    rng = np.random.default_rng(seed)
    obs, *_ = venv.step(rng.integers(0, 5, (worlds, 2)), rng.integers(0, 2, (worlds, 2, venv.message_bits)))
    return {key: value.copy() for key, value in obs.items()}


def symbol_error_bounds(p01, p10):
    """Any bit distribution through BitFlip(p01, p10): each bit flips w.p. in [min, max], a 4-bit symbol errs within."""
    low, high = min(p01, p10), max(p01, p10)
    return 1 - (1 - low) ** 4, 1 - (1 - high) ** 4


RUNS = [
    ("commgrid/HiddenGoalComm-v0", "ppo", False),
    ("commgrid/HiddenGoalNoisyComm-v0", "ppo", False),
    ("commgrid/CoordinatedSearchComm-v0", "ppo", False),
    ("commgrid/CoordinatedSearchNoisyComm-v0", "ppo", False),
    ("commgrid/HiddenGoalNoisyComm-v0", "a2c", False),
    ("commgrid/CoordinatedSearchComm-v0", "a2c", False),
    ("commgrid/CoordinatedSearchComm-v0", "ppo", True),
]
NOISE = {"HiddenGoalNoisyComm": (0.1, 0.05), "CoordinatedSearchNoisyComm": (0.02, 0.01)}


@pytest.mark.slow
@pytest.mark.parametrize(("env_id", "algo", "recurrent"), RUNS)
def test_trains_on_every_comm_id_and_logs_the_metrics(env_id, algo, recurrent):
    model = tiny_rcl(env_id, algo, recurrent)
    capture = captured(model)
    model.learn(2048)
    k = model.num_agents
    assert model.model.num_timesteps == 2048 * k  # 2048 env-steps = 4096 SB3 steps, a whole number of rollouts
    last = capture.rows[-1]
    assert last["rollout/env_steps"] == 2048
    assert last["rollout/ep_rew_mean"] == pytest.approx(safe_mean([ep["r"] for ep in model.model.ep_info_buffer]))
    assert 1 <= last["rollout/ep_len_mean"] <= ENV_KWARGS["max_cycles"]
    assert 0.0 <= last["rollout/success_rate"] <= 1.0
    assert 0.5 < last["train/message_bit_entropy"] <= 1.0
    name = env_id.split("/")[1][:-3]
    env = model.env
    fraction_logged = last["train/corrupted_symbol_fraction"]
    fraction_total = env.symbols_corrupted / env.symbols_delivered
    if name not in NOISE:
        assert fraction_logged == 0.0 and env.symbols_corrupted == 0
    else:
        low, high = symbol_error_bounds(*NOISE[name])
        per_rollout = env.symbols_delivered // (2048 // (model.model.n_steps * 4))
        for fraction, n in ((fraction_logged, per_rollout), (fraction_total, env.symbols_delivered)):
            slack = binomial_tolerance(0.5, n)  # the widest tolerance, whatever the rate
            assert low - slack <= fraction <= high + slack


def test_learn_counts_env_steps_and_continues():
    model = tiny_rcl()
    model.learn(256)
    assert model.model.num_timesteps == 512
    model.learn(256)
    assert model.model.num_timesteps == 1024


def test_predict_shapes_and_dtypes():
    model = tiny_rcl()
    obs = comm_obs(worlds=3)
    action, state = model.predict(obs)
    assert state is None
    assert action["action"].shape == (3, 2) and action["action"].dtype == np.int64
    assert action["message"].shape == (3, 2, 40) and action["message"].dtype == np.bool_
    assert ((action["action"] >= 0) & (action["action"] < 5)).all()
    venv = commgrid.make_vector("commgrid/HiddenGoalComm-v0", 3, **ENV_KWARGS)
    venv.reset(seed=0)
    venv.step(action["action"], action["message"])  # the comm face takes predict's output as it is


def test_recurrent_predict_carries_the_lstm_state():
    model = tiny_rcl("commgrid/CoordinatedSearchComm-v0", recurrent=True)
    obs = comm_obs("commgrid/CoordinatedSearchComm-v0", worlds=3)
    first, state = model.predict(obs, deterministic=True)
    assert [part.shape for part in state] == [(1, 6, 8), (1, 6, 8)]
    again, _ = model.predict(obs, state=state, episode_start=np.zeros(3, bool), deterministic=True)
    restart, _ = model.predict(obs, state=state, episode_start=np.ones(3, bool), deterministic=True)
    np.testing.assert_array_equal(restart["action"], first["action"])
    np.testing.assert_array_equal(restart["message"], first["message"])
    assert again["message"].shape == (3, 2, 40)
    with pytest.raises(ValueError, match=r"episode_start must have shape \(3,\)"):
        model.predict(obs, state=state, episode_start=np.zeros(6, bool))


@pytest.mark.slow
def test_same_seed_same_parameters_and_actions():
    obs = comm_obs()
    runs = []
    for seed in (3, 3, 4):
        model = tiny_rcl("commgrid/HiddenGoalNoisyComm-v0", seed=seed)
        model.learn(512)
        runs.append((parameters(model), model.predict(obs, deterministic=True)[0]))
    (first, act_first), (second, act_second), (other, _) = runs
    assert all(th.equal(first[name], second[name]) for name in first)
    assert not all(th.equal(first[name], other[name]) for name in first)
    for key in act_first:
        np.testing.assert_array_equal(act_first[key], act_second[key])


@pytest.mark.parametrize("recurrent", [False, True])
def test_save_load_round_trip(tmp_path, recurrent):
    env_id = "commgrid/CoordinatedSearchNoisyComm-v0"
    model = tiny_rcl(env_id, recurrent=recurrent)
    model.learn(256)
    path = tmp_path / "new" / "rcl.pt"
    assert model.save(path) == path
    loaded = RCL.load(path)
    assert loaded.config == model.config
    assert loaded.env.num_worlds == 4 and repr(loaded.env.venv.noise) == "BitFlip(p01=0.02, p10=0.01)"
    saved, restored = parameters(model), parameters(loaded)
    assert all(th.equal(saved[name], restored[name]) for name in saved)
    obs = comm_obs(env_id)
    expected, _ = model.predict(obs, deterministic=True)
    actual, _ = loaded.predict(obs, deterministic=True)
    for key in expected:
        np.testing.assert_array_equal(actual[key], expected[key])
    loaded.learn(256)
    assert loaded.model.num_timesteps == 1024


def test_a_model_trained_on_a_built_env_loads_without_one(tmp_path):
    venv = commgrid.make_vector("commgrid/HiddenGoalComm-v0", 2, **ENV_KWARGS)
    model = RCL(venv, seed=0, policy_kwargs=TINY, **{**ROLLOUT["ppo"], "batch_size": 64})
    model.learn(128)
    model.save(tmp_path / "built.pt")
    loaded = RCL.load(tmp_path / "built.pt")
    assert loaded.env is None
    obs = comm_obs()
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0]["action"], model.predict(obs, deterministic=True)[0]["action"]
    )
    with pytest.raises(ValueError, match="no env"):
        loaded.learn(64)
    again = RCL.load(tmp_path / "built.pt", env=commgrid.make_vector("commgrid/HiddenGoalComm-v0", 2, **ENV_KWARGS))
    again.learn(128)
    plain = PPO("MultiInputPolicy", CommVecEnv(venv), n_steps=8, batch_size=16, policy_kwargs={"net_arch": [8]})
    plain.save(tmp_path / "plain")
    with pytest.raises(CheckpointError, match=r"plain\.zip: a zip archive \(stable-baselines3's format"):
        RCL.load(tmp_path / "plain.zip")


def _policy_inputs(policy, env):
    obs = env.reset()
    env.step(np.random.default_rng(0).integers(0, env.action_space.nvec, (env.num_envs, env.action_space.nvec.size)))
    obs, *_ = env.step(np.zeros((env.num_envs, env.action_space.nvec.size), dtype=np.int64))
    tensors, _ = policy.obs_to_tensor(obs)
    changed = dict(tensors)
    changed["state"] = tensors["state"].flip(dims=(2,))  # every plane mirrored: another global state
    return tensors, changed


@pytest.mark.parametrize("recurrent", [False, True])
def test_actor_never_reads_the_global_state(recurrent):
    model = tiny_rcl("commgrid/HiddenGoalComm-v0", recurrent=recurrent)
    policy = model.policy
    assert isinstance(policy.pi_features_extractor, GridCommExtractor)
    assert isinstance(policy.vf_features_extractor, StateExtractor)
    assert policy.pi_features_extractor is not policy.vf_features_extractor
    env = CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 4, **ENV_KWARGS))
    obs, changed = _policy_inputs(policy, env)
    state = changed["state"].clone().requires_grad_(True)
    changed["state"] = state
    extra = ()
    if recurrent:
        zeros = th.zeros(1, env.num_envs, 8)
        extra = ((zeros, zeros), th.zeros(env.num_envs))
    with th.no_grad():
        dist = policy.get_distribution(obs, *extra)
        value = policy.predict_values(obs, *extra)
    dist_changed = policy.get_distribution(changed, *extra)
    value_changed = policy.predict_values(changed, *extra)
    logits = [lp for lp in (dist[0] if recurrent else dist).log_probs]
    logits_changed = [lp for lp in (dist_changed[0] if recurrent else dist_changed).log_probs]
    assert all(th.equal(a, b) for a, b in zip(logits, logits_changed, strict=True))
    assert not th.allclose(value, value_changed)
    sum(lp.sum() for lp in logits_changed).backward()
    assert state.grad is None  # no path from the state to the actor's outputs
    value_changed.sum().backward()
    assert state.grad is not None and state.grad.abs().sum() > 0


def test_decentralised_critic_reads_the_actor_inputs():
    model = tiny_rcl(centralised_critic=False)
    assert set(model.env.observation_space.spaces) == {"observation", "messages"}
    assert isinstance(model.policy.vf_features_extractor, GridCommExtractor)
    model.learn(256)
    assert model.model.num_timesteps == 512


def test_no_comm_ignores_messages_and_sends_none():
    model = tiny_rcl("commgrid/HiddenGoalNoisyComm-v0", no_comm=True)
    assert model.env.action_space == spaces.MultiDiscrete([5])
    capture = captured(model)
    model.learn(512)
    last = capture.rows[-1]
    assert "train/message_bit_entropy" not in last
    n = model.env.symbols_delivered
    expected = 1 - 0.9**4  # zeros flip to one w.p. 0.1
    assert_frequency(model.env.symbols_corrupted, n, expected)
    obs = comm_obs("commgrid/HiddenGoalNoisyComm-v0")
    silent = {**obs, "messages": np.zeros_like(obs["messages"])}
    loud = {**obs, "messages": np.ones_like(obs["messages"])}
    quiet_action, _ = model.predict(silent, deterministic=True)
    loud_action, _ = model.predict(loud, deterministic=True)
    np.testing.assert_array_equal(quiet_action["action"], loud_action["action"])
    assert not loud_action["message"].any() and loud_action["message"].shape == (3, 2, 40)


def test_threads_are_set_inside_learn_and_restored():
    seen = []

    class Threads(BaseCallback):
        def _on_step(self) -> bool:
            seen.append(th.get_num_threads())
            return True

    before = th.get_num_threads()
    model = tiny_rcl(num_threads=1)
    model.learn(128, callback=Threads())
    assert set(seen) == {1}
    assert th.get_num_threads() == before
    calls = []
    model.learn(128, callback=lambda local_vars, global_vars: calls.append(1) or True)
    assert len(calls) == 128 * 2 // model.env.num_envs


def test_grouped_distribution_matches_sb3():
    dims = [5] + [2] * 40
    generator = th.Generator().manual_seed(0)
    logits = 3 * th.randn(256, sum(dims), generator=generator)
    reference = MultiCategoricalDistribution(dims).proba_distribution(logits)
    grouped = GroupedMultiCategoricalDistribution(dims, [1, 40]).proba_distribution(logits)
    th.manual_seed(1)
    actions = reference.sample()
    th.testing.assert_close(grouped.log_prob(actions), reference.log_prob(actions), atol=1e-4, rtol=0)
    th.testing.assert_close(grouped.entropy(), reference.entropy(), atol=1e-4, rtol=0)
    assert th.equal(grouped.mode(), reference.mode())
    with pytest.raises(ValueError, match="one size"):
        GroupedMultiCategoricalDistribution([5, 2], [2])
    with pytest.raises(ValueError, match="tile"):
        GroupedMultiCategoricalDistribution([5, 2], [1])


def test_grouped_distribution_samples_its_probabilities():
    probs = th.tensor([[0.1, 0.2, 0.3, 0.25, 0.15, 0.8, 0.2, 0.35, 0.65]])
    n = 20000
    dist = GroupedMultiCategoricalDistribution([5, 2, 2], [1, 2]).proba_distribution(probs.log().expand(n, -1))
    th.manual_seed(0)
    samples = dist.sample().numpy()
    expected = [probs[0, :5].numpy(), probs[0, 5:7].numpy(), probs[0, 7:].numpy()]
    for column, p in enumerate(expected):
        frequency = np.bincount(samples[:, column], minlength=len(p)) / n
        for count, probability in zip(frequency * n, p, strict=True):
            assert_frequency(count, n, probability)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"algo": "sac"}, ValueError, "'sac'"),
        ({"algo": "a2c", "recurrent": True}, ValueError, "RecurrentPPO"),
        ({"n_envs": 0}, ValueError, "n_envs"),
        ({"num_threads": 0}, ValueError, "num_threads"),
        ({"policy_kwargs": {"share_features_extractor": True}}, ValueError, "share_features_extractor"),
        ({"policy_kwargs": {"critic_extractor_kwargs": {"features_dim": 8}}}, ValueError, "features_dim"),
    ],
)
def test_bad_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        RCL("commgrid/HiddenGoalComm-v0", **kwargs)


def test_bad_envs_and_inputs():
    with pytest.raises(ValueError, match="commgrid/HiddenGoal-v0"):
        RCL("commgrid/HiddenGoal-v0")
    with pytest.raises(TypeError, match="comm env id"):
        RCL(42)
    venv = commgrid.make_vector("commgrid/HiddenGoalComm-v0", 2, size=5)
    with pytest.raises(ValueError, match="n_envs=3"):
        RCL(venv, n_envs=3)
    with pytest.raises(ValueError, match="env_kwargs"):
        RCL(venv, env_kwargs={"size": 5})
    model = tiny_rcl()
    with pytest.raises(ValueError, match="total_timesteps"):
        model.learn(0)
    obs = comm_obs()
    with pytest.raises(ValueError, match="'observation' and 'messages'"):
        model.predict({"observation": obs["observation"]})
    with pytest.raises(ValueError, match=r"obs\['messages'\] must have shape"):
        model.predict({**obs, "messages": obs["messages"][:, :, :8]})
    with pytest.raises(ValueError, match="disagree on N"):
        model.predict({**obs, "messages": obs["messages"][:2]})


def test_policy_classes_build_from_spaces():
    env = CommVecEnv(commgrid.make_vector("commgrid/CoordinatedSearchComm-v0", 1, size=5, message_bits=4))
    for policy_class, extra in ((RCLPolicy, {}), (RecurrentRCLPolicy, {"lstm_hidden_size": 8})):
        policy = policy_class(
            env.observation_space, env.action_space, lambda _: 1e-3, features_extractor_class=GridCommExtractor,
            features_extractor_kwargs={"features_dim": 16}, **extra,
        )
        assert policy.vf_features_extractor.features_dim == 16
        assert isinstance(policy.action_dist, GroupedMultiCategoricalDistribution)
        assert policy.num_message_bits == 4


def test_counts_finished_episodes():
    model = RCL("commgrid/HiddenGoalComm-v0", algo="a2c", n_envs=4, seed=0, env_kwargs={"size": 3, "max_cycles": 5},
                n_steps=5)
    model.learn(100)
    stats = training_statistics(model)
    assert stats["episodes"] == model.num_episodes >= 100 // 5 * 4 // 4
    assert 1 <= stats["ep_len_mean"] <= 5


# -- argument checks (wrappers._checks: name first, TypeError for types, ValueError for values) --------------------


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"algo": 3}, TypeError, "algo"),
        ({"n_envs": "3"}, TypeError, "n_envs"),
        ({"n_envs": 2.0}, TypeError, "n_envs"),
        ({"num_threads": True}, TypeError, "num_threads"),
        ({"seed": 1.5}, TypeError, "seed"),
        ({"seed": True}, TypeError, "seed"),
        ({"seed": "3"}, TypeError, "seed"),
        ({"seed": -1}, ValueError, "seed"),
        ({"seed": 2**64}, ValueError, "seed"),
        ({"ent_coef": -0.1}, ValueError, "ent_coef"),
        ({"ent_coef": float("nan")}, ValueError, "ent_coef"),
        ({"message_ent_coef": float("inf")}, ValueError, "message_ent_coef"),
        ({"message_ent_coef": "0.1"}, TypeError, "message_ent_coef"),
        ({"policy_kwargs": {"message_entropy_weight": 1.0}}, ValueError, "message_ent_coef"),
    ],
)
def test_bad_values_are_refused_with_their_names(kwargs, error, match):
    with pytest.raises(error, match=match):
        RCL("commgrid/HiddenGoalComm-v0", n_envs=kwargs.pop("n_envs", 1), **kwargs)


def test_bad_budgets_are_refused_with_their_names():
    model = tiny_rcl(n_envs=1, batch_size=64)
    with pytest.raises(TypeError, match="total_timesteps"):
        model.learn(10.0)
    with pytest.raises(ValueError, match="log_interval"):
        model.learn(10, log_interval=0)


def test_the_largest_seed_works():
    model = tiny_rcl(n_envs=1, seed=2**64 - 1, batch_size=64)
    model.learn(4)
    assert model.num_timesteps == 4


# -- entropy bonus: the move's and the bits' coefficients apart (issue 12.1) --------------------------------------


def _evaluated_entropy(model):
    """The entropy the policy hands the loss, and the move's and the bits' entropies, on a fresh batch."""
    env = model.env
    tensors, _ = model.policy.obs_to_tensor(env.reset())
    actions = th.zeros(env.num_envs, env.action_space.nvec.size, dtype=th.long)
    with th.no_grad():
        _, _, entropy = model.policy.evaluate_actions(tensors, actions)
    return entropy, model.policy.action_dist.group_entropies()


@pytest.mark.parametrize(("ent_coef", "message_ent_coef"), [(0.01, 0.0), (0.0, 0.05), (0.02, 0.001)])
def test_the_loss_entropy_weighs_the_move_and_the_bits_apart(ent_coef, message_ent_coef):
    model = tiny_rcl(n_envs=2, ent_coef=ent_coef, message_ent_coef=message_ent_coef)
    assert model.model.ent_coef == 1.0  # SB3 multiplies the policy's weighted entropy by 1
    assert (model.config["ent_coef"], model.config["message_ent_coef"]) == (ent_coef, message_ent_coef)
    entropy, (move, bits) = _evaluated_entropy(model)
    assert bits.min() > 0.5 * 40 * np.log(2)  # an untrained policy: the bits are near fair coins
    th.testing.assert_close(entropy, ent_coef * move + message_ent_coef * bits)


def test_by_default_no_entropy_bonus_reaches_the_bits():
    model = tiny_rcl(n_envs=2)
    env = model.env
    tensors, _ = model.policy.obs_to_tensor(env.reset())
    actions = th.zeros(env.num_envs, env.action_space.nvec.size, dtype=th.long)
    _, _, entropy = model.policy.evaluate_actions(tensors, actions)
    model.policy.zero_grad()
    entropy.sum().backward()
    bit_logits = model.policy.action_net.weight.grad[5:]
    move_logits = model.policy.action_net.weight.grad[:5]
    assert bit_logits.abs().max() == 0 and move_logits.abs().max() > 0


def test_no_comm_weighs_only_the_move():
    model = tiny_rcl(n_envs=2, no_comm=True, message_ent_coef=0.5)
    entropy, (move,) = _evaluated_entropy(model)
    th.testing.assert_close(entropy, 0.01 * move)


# -- budgets honoured exactly (issue 12.1) -------------------------------------------------------------------------


class RolloutLengths(BaseCallback):
    def __init__(self):
        super().__init__()
        self.lengths = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.lengths.append(self.model.rollout_buffer.buffer_size)


@pytest.mark.parametrize(("algo", "recurrent"), [("ppo", False), ("a2c", False), ("ppo", True)])
def test_learn_trains_exactly_the_budget_with_a_short_last_rollout(algo, recurrent):
    model = tiny_rcl("commgrid/CoordinatedSearchComm-v0", algo, recurrent)  # 4 worlds
    n_steps = model.model.n_steps
    lengths = RolloutLengths()
    model.learn(4 * 5, callback=lengths)  # below one rollout: one rollout of 5 steps, not n_steps
    assert model.num_timesteps == 20 and model.model.num_timesteps == 40
    model.learn(4 * (n_steps + 3), callback=lengths)
    assert model.num_timesteps == 20 + 4 * (n_steps + 3)
    assert lengths.lengths == [5, n_steps, 3]
    assert model.model._n_updates > 0


def test_a_budget_below_a_step_of_every_world_is_carried_to_the_next_call():
    model = tiny_rcl(n_envs=4)
    assert model.learn(3).num_timesteps == 0  # nothing trained yet, but the statistics exist
    assert training_statistics(model)["episodes"] == 0 and list(model.model.ep_info_buffer) == []
    assert model.learn(4).num_timesteps == 4  # 3 env-steps owed
    assert model.learn(1).num_timesteps == 8
    assert model.learn(2).num_timesteps == 8  # 2 owed, not yet a step of the 4 worlds
    assert model.learn(2).num_timesteps == 12


class EpisodesPerRollout(BaseCallback):
    def __init__(self, env):
        super().__init__()
        self.env, self.episodes = env, []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.episodes.append(self.env.episodes_finished)


def test_an_episode_budget_stops_at_the_first_update_that_reaches_it():
    model = tiny_rcl(n_envs=4)  # episodes of at most 16 steps, rollouts of 32
    model.learn(4 * 40)
    before = model.num_episodes
    seen = EpisodesPerRollout(model.env)
    model.learn(total_episodes=25, callback=seen)
    assert model.num_episodes >= before + 25 > seen.episodes[-2]
    assert model.num_episodes == seen.episodes[-1]
    steps = model.num_timesteps
    model.learn(4 * 3, total_episodes=10**6)  # whichever comes first: the steps
    assert model.num_timesteps == steps + 12
    with pytest.raises(ValueError, match="needs a budget"):
        model.learn()
    with pytest.raises(ValueError, match="total_episodes"):
        model.learn(total_episodes=0)


@pytest.mark.slow
def test_chunked_budgets_add_up_exactly():
    model = tiny_rcl(n_envs=16)
    chunks = np.diff(np.ceil(2000 * np.arange(51) / 50)).astype(int)  # as Experiment splits 2000 in 50 points
    for chunk in chunks:
        model.learn(int(chunk))
    assert chunks.sum() == 2000 and model.num_timesteps == 2000


@pytest.mark.slow
def test_an_rcl_experiment_trains_its_budget_exactly():
    from baselines.experiment import Experiment

    run = Experiment("rcl", "commgrid/HiddenGoalComm-v0", timesteps=2000, curve_points=5, env_kwargs=ENV_KWARGS,
                     model_kwargs={"policy_kwargs": TINY})
    curve = run.train()
    assert run.model.num_timesteps == 2000  # 125 steps of 16 worlds; was 5 whole rollouts of 2048
    assert [row["env_steps"] for row in curve] == [400, 800, 1200, 1600, 2000]


# -- checkpoints that carry data, not code (issue 14.1) ------------------------------------------------------------


class _Touch:
    """A pickle payload that creates a file when unpickled (what a crafted SB3 zip can do to its loader)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (pathlib.Path.touch, (pathlib.Path(self.path),))


def _crafted_sb3_zip(path, marker):
    payload = base64.b64encode(pickle.dumps(_Touch(marker))).decode()
    data = {
        "policy_class": {":type:": "<class 'type'>", ":serialized:": payload},
        "rcl_config": {"algo": "ppo"},
    }
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", json.dumps(data))
        archive.writestr("policy.pth", b"")
        archive.writestr("_stable_baselines3_version", "2.9.2")
    return payload


def test_a_stable_baselines3_zip_with_a_pickled_payload_is_refused_unread(tmp_path):
    control, marker = tmp_path / "control", tmp_path / "marker"
    pickle.loads(base64.b64decode(_crafted_sb3_zip(tmp_path / "evil.zip", control)))
    assert control.exists()  # the payload does run when unpickled
    _crafted_sb3_zip(tmp_path / "evil.zip", marker)
    with pytest.raises(CheckpointError, match=r"evil\.zip: a zip archive.*can run code"):
        RCL.load(tmp_path / "evil.zip")
    assert not marker.exists()


@pytest.fixture(scope="module")
def saved_rcl(tmp_path_factory):
    model = tiny_rcl("commgrid/HiddenGoalNoisyComm-v0", n_envs=2, batch_size=64)
    model.learn(64)
    path = tmp_path_factory.mktemp("saved") / "rcl.pt"
    model.save(path)
    return model, path


def _damaged(path, tmp_path, name, change):
    data = bytearray(path.read_bytes())
    target = tmp_path / name
    target.write_bytes(bytes(change(data)))
    return target


def _flip(data, index):
    data[index] ^= 0x01
    return data


@pytest.mark.parametrize(
    ("name", "change", "match"),
    [
        ("flipped_payload.pt", lambda data: _flip(data, len(data) - 40), "checksum mismatch"),
        ("flipped_header.pt", lambda data: _flip(data, 40), "damaged|checksum"),
        ("truncated.pt", lambda data: data[: len(data) // 2], "truncated"),
        ("empty.pt", lambda data: b"", "not a commgrid checkpoint"),
        ("foreign.pt", lambda data: np.random.default_rng(0).bytes(4096), "not a commgrid checkpoint"),
    ],
    ids=["flipped-payload", "flipped-header", "truncated", "empty", "foreign"],
)
def test_damaged_truncated_and_foreign_files_are_refused_naming_the_file(saved_rcl, tmp_path, name, change, match):
    _, path = saved_rcl
    target = _damaged(path, tmp_path, name, change)
    with pytest.raises(CheckpointError, match=match) as error:
        RCL.load(target)
    assert str(target) in str(error.value)


def test_another_kind_or_meaningless_data_is_refused_naming_the_file(tmp_path):
    other = save_checkpoint(tmp_path / "diffcomm.pt", "DiffComm", {"config": {}}, {})
    with pytest.raises(CheckpointError, match=r"diffcomm\.pt: a 'DiffComm' checkpoint, expected a 'RCL' one"):
        RCL.load(other)
    empty = save_checkpoint(tmp_path / "empty_rcl.pt", "RCL", {"format": 1}, {})
    with pytest.raises(CheckpointError, match=r"empty_rcl\.pt: not a loadable RCL checkpoint"):
        RCL.load(empty)


def test_classes_load_from_fixed_tables_only(saved_rcl, tmp_path):
    _, path = saved_rcl
    checkpoint = load_checkpoint(path, "RCL")
    meta = json.loads(json.dumps(checkpoint.meta))
    assert meta["policy_kwargs"]["features_extractor_class"] == {"class": "GridCommExtractor"}
    meta["policy_kwargs"]["features_extractor_class"] = {"class": "os.system"}
    forged = save_checkpoint(tmp_path / "forged.pt", "RCL", meta, checkpoint.tensors)
    with pytest.raises(CheckpointError, match=r"forged\.pt: .*unknown class 'os\.system'"):
        RCL.load(forged)


def test_the_checkpoint_holds_weights_optimiser_counters_and_generators(saved_rcl):
    model, path = saved_rcl
    loaded = RCL.load(path)
    assert loaded.num_timesteps == model.num_timesteps == 64
    assert loaded.num_episodes == model.num_episodes and loaded.model._n_updates == model.model._n_updates
    assert list(loaded.model.ep_info_buffer) == list(model.model.ep_info_buffer) != []
    assert list(loaded.model.ep_success_buffer) == list(model.model.ep_success_buffer)
    saved_state, restored_state = model.policy.optimizer.state_dict(), loaded.policy.optimizer.state_dict()
    assert saved_state["param_groups"] == restored_state["param_groups"]
    for index, moments in saved_state["state"].items():
        for key, value in moments.items():
            assert th.equal(value, restored_state["state"][index][key])
    obs = comm_obs("commgrid/HiddenGoalNoisyComm-v0")
    for _ in range(3):  # the sampled predictions continue the saved generator
        expected, actual = model.predict(obs)[0], loaded.predict(obs)[0]
        for key in expected:
            np.testing.assert_array_equal(actual[key], expected[key])


def test_settings_that_are_not_data_cannot_be_saved(tmp_path):
    model = tiny_rcl(n_envs=1, batch_size=64, learning_rate=lambda progress: 1e-3 * progress)
    with pytest.raises(TypeError, match="learning_rate"):
        model.save(tmp_path / "schedule.pt")
    assert not (tmp_path / "schedule.pt").exists()


def test_a_model_loads_onto_another_number_of_worlds_but_not_another_env(saved_rcl):
    _, path = saved_rcl
    more = RCL.load(path, env=commgrid.make_vector("commgrid/HiddenGoalNoisyComm-v0", 3, **ENV_KWARGS))
    assert more.env.num_worlds == 3
    more.learn(6)
    with pytest.raises(ValueError, match="env does not fit the model"):
        RCL.load(path, env=commgrid.make_vector("commgrid/HiddenGoalNoisyComm-v0", 2, size=6))


# -- no global generator touched; predict samples from its own (issue 14.5) ----------------------------------------


def _global_generators():
    numpy_state = np.random.get_state()
    return random.getstate(), numpy_state[1].copy(), numpy_state[2:], th.get_rng_state().clone()


def _assert_same_generators(before, after):
    assert before[0] == after[0]
    np.testing.assert_array_equal(before[1], after[1])
    assert before[2] == after[2]
    assert th.equal(before[3], after[3])


def test_rcl_leaves_the_global_generators_as_they_were(tmp_path):
    random.seed(11)
    np.random.seed(11)
    th.manual_seed(11)
    before = _global_generators()
    model = tiny_rcl(n_envs=2, seed=0, batch_size=64)
    _assert_same_generators(before, _global_generators())
    model.learn(64)
    _assert_same_generators(before, _global_generators())
    obs = comm_obs()
    model.predict(obs)
    model.predict(obs, deterministic=True)
    model.save(tmp_path / "rcl.pt")
    RCL.load(tmp_path / "rcl.pt").predict(obs)
    _assert_same_generators(before, _global_generators())
    unseeded = tiny_rcl(n_envs=2, seed=None, batch_size=64)
    unseeded.learn(16)
    _assert_same_generators(before, _global_generators())


def test_the_global_generators_do_not_change_an_rcl():
    obs = comm_obs()
    runs = []
    for global_seed in (1, 2):
        random.seed(global_seed)
        np.random.seed(global_seed)
        th.manual_seed(global_seed)
        model = tiny_rcl(n_envs=2, seed=5, batch_size=64)
        th.manual_seed(global_seed + 10)
        model.learn(64)
        np.random.seed(global_seed + 20)
        runs.append((parameters(model), [model.predict(obs)[0] for _ in range(3)]))
    (first, first_actions), (second, second_actions) = runs
    assert all(th.equal(first[name], second[name]) for name in first)
    for a, b in zip(first_actions, second_actions, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])


def test_sampled_predictions_repeat_for_a_seed_and_are_samples():
    obs = comm_obs(worlds=8)
    first, second, other = (tiny_rcl(n_envs=2, seed=seed, batch_size=64) for seed in (7, 7, 8))
    modes = first.predict(obs, deterministic=True)[0]["message"]
    calls = [[model.predict(obs)[0]["message"] for _ in range(2)] for model in (first, second, other)]
    for a, b in zip(calls[0], calls[1], strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(calls[0][0], calls[0][1])  # the generator moves on
    assert not np.array_equal(calls[0][0], calls[2][0])
    assert 0.3 < np.mean(calls[0][0] != modes) < 0.7  # near-fair coins: samples, not the modes


# -- a trained RCL in a PettingZoo loop (issue 15.5) ---------------------------------------------------------------


def _parallel_episodes(policy, env, seeds):
    trace = []
    for seed in seeds:
        observations, _ = env.reset(seed=seed)
        policy.reset()
        while env.agents:
            actions = policy.act(observations)
            assert set(actions) == set(env.agents)
            for agent, action in actions.items():
                assert env.action_space(agent).contains(action)
            trace.append({agent: (action["action"], action["message"].copy()) for agent, action in actions.items()})
            observations, *_ = env.step(actions)
    return trace


def _same_trace(first, second):
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        assert a.keys() == b.keys()
        for agent in a:
            assert a[agent][0] == b[agent][0]
            np.testing.assert_array_equal(a[agent][1], b[agent][1])


@pytest.fixture(scope="module", params=[False, True], ids=["mlp", "lstm"])
def trained_for_parallel(request):
    recurrent = request.param
    kwargs = {"size": 3, "max_cycles": 12}
    policy_kwargs = {**(TINY_LSTM if recurrent else TINY)}
    model = RCL("commgrid/HiddenGoalComm-v0", recurrent=recurrent, n_envs=4, seed=0, env_kwargs=kwargs,
                policy_kwargs=policy_kwargs, n_steps=16, batch_size=64, n_epochs=2)
    model.learn(1024)
    return model, kwargs


@pytest.mark.slow
@pytest.mark.parametrize("deterministic", [True, False], ids=["mode", "sampled"])
def test_a_trained_rcl_acts_in_a_pettingzoo_parallel_loop(trained_for_parallel, deterministic):
    model, kwargs = trained_for_parallel
    env = pettingzoo.make("parallel", "commgrid/HiddenGoalComm-v0", **kwargs)
    traces = []
    for _ in range(2):
        policy = model.policy_for_parallel(env.possible_agents, deterministic=deterministic, seed=3)
        traces.append(_parallel_episodes(policy, env, seeds=range(4)))
    _same_trace(*traces)  # the same env seeds and policy seed: the same actions
    assert len(traces[0]) >= 4


@pytest.mark.slow
def test_the_parallel_policy_acts_as_predict_on_the_batched_face(trained_for_parallel):
    model, kwargs = trained_for_parallel
    env = pettingzoo.make("parallel", "commgrid/HiddenGoalComm-v0", **kwargs)
    observations, _ = env.reset(seed=0)
    policy = model.policy_for_parallel(env.possible_agents)
    policy.reset()
    batch = {key: np.stack([observations[agent][key] for agent in env.possible_agents])[None]
             for key in ("observation", "messages")}
    expected, _ = model.predict(batch, episode_start=np.ones(1, bool), deterministic=True)
    actions = policy.act(observations)
    for i, agent in enumerate(env.possible_agents):
        assert actions[agent]["action"] == expected["action"][0, i]
        np.testing.assert_array_equal(actions[agent]["message"], expected["message"][0, i])


def test_the_parallel_policy_refuses_what_does_not_fit():
    model = tiny_rcl(n_envs=1, batch_size=64)
    with pytest.raises(ValueError, match="2 distinct names"):
        model.policy_for_parallel(["a", "a"])
    policy = model.policy_for_parallel()
    obs = {"observation": np.zeros((2, 5, 5), np.float32), "messages": np.zeros(40, np.int8)}
    with pytest.raises(ValueError, match="unknown agents"):
        policy.act({"agent_0": obs, "agent_7": obs})
    with pytest.raises(ValueError, match="'observation' and 'messages'"):
        policy.act({"agent_0": {"observation": obs["observation"]}})
    with pytest.raises(TypeError, match="seed"):
        policy.reset(seed=1.5)
    assert set(policy.act({"agent_1": obs})) == {"agent_1"}  # an absent agent reads zeros, gets no action


# -- a saved and loaded RCL trains on as if it had never stopped ---------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    ("env_id", "algo", "recurrent"),
    [
        ("commgrid/HiddenGoalNoisyComm-v0", "ppo", False),
        ("commgrid/CoordinatedSearchNoisyComm-v0", "a2c", False),
        ("commgrid/CoordinatedSearchComm-v0", "ppo", True),
    ],
)
def test_a_resumed_run_equals_the_uninterrupted_one_bit_for_bit(tmp_path, env_id, algo, recurrent):
    def run(interrupt):
        model = tiny_rcl(env_id, algo, recurrent, n_envs=3, **({"batch_size": 48} if algo == "ppo" else {}))
        model.learn(3 * 45 + 2)  # 45 steps of the 3 worlds: mid-episode, a short last rollout, 2 steps carried
        if interrupt:
            model.save(tmp_path / "run.pt")
            model = RCL.load(tmp_path / "run.pt")
        model.learn(3 * 50 + 1)
        episodes = [(info["r"], info["l"]) for info in model.model.ep_info_buffer]
        return parameters(model), episodes, model.num_timesteps, model.num_episodes, model.env.symbols_corrupted

    straight, straight_episodes, *straight_counts = run(False)
    resumed, resumed_episodes, *resumed_counts = run(True)
    assert all(th.equal(straight[name], resumed[name]) for name in straight)
    assert straight_episodes == resumed_episodes and straight_counts == resumed_counts
    assert straight_counts[0] == 3 * 96  # (137 + 151) env-steps, a multiple of the 3 worlds


def test_a_fresh_env_when_asked_or_given(saved_rcl):
    _, path = saved_rcl
    checkpoint = load_checkpoint(path, "RCL")
    assert checkpoint.meta["run"] is not None
    resumed = RCL.load(path)
    fresh = RCL.load(path, resume=False)
    assert resumed.model._last_obs is not None and fresh.model._last_obs is None
    given = RCL.load(path, env=commgrid.make_vector("commgrid/HiddenGoalNoisyComm-v0", 2, **ENV_KWARGS))
    assert given.model._last_obs is None


def test_other_env_options_train_or_are_refused_by_name():
    model = RCL("commgrid/HiddenGoalComm-v0", n_envs=2, env_kwargs={"size": 3, "message_space": "multidiscrete"},
                policy_kwargs=TINY, n_steps=4, batch_size=16)
    assert model.learn(8).num_timesteps == 8
    with pytest.raises(ValueError, match="observation_layout='hwc'"):
        RCL("commgrid/HiddenGoalComm-v0", n_envs=2, env_kwargs={"size": 3, "observation_layout": "hwc"})


class StopAfter:
    """A trainer-style callback: called once per update, False on the ``updates``-th call."""

    def __init__(self, updates):
        self.updates, self.calls, self.model = updates, 0, None

    def init_callback(self, model):
        self.model = model

    def on_step(self):
        self.calls += 1
        return self.calls < self.updates


@pytest.mark.slow
@pytest.mark.parametrize("recurrent", [False, True])
def test_a_run_killed_after_a_periodic_checkpoint_resumes_exactly(tmp_path, recurrent):
    from baselines.callbacks import PeriodicCheckpoint

    budget = 3 * 100 + 2  # 100 steps of the 3 worlds (rollouts of 32, 32, 32, 4), 2 env-steps carried
    env_id = "commgrid/CoordinatedSearchNoisyComm-v0"
    straight = tiny_rcl(env_id, recurrent=recurrent, n_envs=3, batch_size=48).learn(budget)
    saver, stopper = PeriodicCheckpoint(tmp_path / "run.pt", every_seconds=0), StopAfter(2)
    killed = tiny_rcl(env_id, recurrent=recurrent, n_envs=3, batch_size=48)
    killed.learn(budget, callback=[saver, stopper])
    assert saver.saves == 2 and stopper.model is killed and killed.num_timesteps == 3 * 64
    resumed = RCL.load(tmp_path / "run.pt")
    assert resumed.num_timesteps == 3 * 64
    resumed.learn(budget - resumed.num_timesteps)
    expected, actual = parameters(straight), parameters(resumed)
    assert all(th.equal(expected[name], actual[name]) for name in expected)
    assert resumed.num_timesteps == straight.num_timesteps == 3 * 100
    assert [(i["r"], i["l"]) for i in resumed.model.ep_info_buffer] == [
        (i["r"], i["l"]) for i in straight.model.ep_info_buffer
    ]
    assert resumed.learn(1).num_timesteps == straight.learn(1).num_timesteps == 3 * 101  # the same carry


def test_a_callback_of_another_kind_is_refused():
    model = tiny_rcl(n_envs=1, batch_size=64)
    with pytest.raises(TypeError, match="callback must be"):
        model.learn(4, callback=42)
