"""The differentiable trainer: gradients through the channel, real bits on the wire, learning, determinism, I/O."""

from __future__ import annotations

import inspect
import json
import re
import subprocess
import sys

import numpy as np
import pytest
import torch
from gymnasium import spaces

import commgrid
from baselines import DiffComm, evaluate
from baselines.checkpoint import CheckpointError
from baselines.estimators import ESTIMATOR_NAMES, ReinforceEstimator
from wrappers import BitFlip, GilbertElliott, VectorCommChannel

SMALL = {"size": 3, "max_cycles": 24}
TINY = {"size": 4, "max_cycles": 16}


def small_model(estimator="dither", env="commgrid/HiddenGoalComm-v0", **kwargs):
    options = {"n_envs": 8, "n_steps": 4, "network": "tiny", "seed": 0, "env_kwargs": TINY}
    options.update(kwargs)
    return DiffComm(env, estimator=estimator, **options)


def sender_gradient(model: DiffComm) -> float:
    """|∂ policy loss / ∂ message head| after one rollout: only the messages connect it to the loss."""
    rollout = model.collect_rollouts()
    values = model._values(rollout.states, rollout.other_actions)
    advantages = model._advantages(values, rollout)
    model.optimizer.zero_grad()
    (-(rollout.log_probs * advantages).mean()).backward()
    grad = model.actor.message_head.weight.grad
    return 0.0 if grad is None else float(grad.abs().sum())


@pytest.mark.parametrize("estimator", ["real", "dither", "noisy_dither", "gumbel", "dru"])
def test_policy_loss_reaches_the_sender_through_the_messages(estimator):
    assert sender_gradient(small_model(estimator)) > 0


def test_no_gradient_without_communication():
    assert sender_gradient(small_model("none")) == 0


@pytest.mark.parametrize("estimator", ["dither", "noisy_dither", "gumbel"])
def test_bits_really_cross_the_channel(estimator, monkeypatch):
    model = small_model(estimator, env="commgrid/HiddenGoalNoisyComm-v0")
    sent_and_received = []
    original_step = VectorCommChannel.step

    def spy(self, actions, messages):
        out = original_step(self, actions, messages)
        sent_and_received.append((messages.copy(), out[0]["messages"].copy()))
        return out

    monkeypatch.setattr(VectorCommChannel, "step", spy)
    rollout = model.collect_rollouts()
    assert rollout.sent_bits.shape == (4, 8, 2, 40)
    sent = np.stack([s for s, _ in sent_and_received])
    np.testing.assert_array_equal(sent, rollout.sent_bits)
    assert (np.stack([r for _, r in sent_and_received]) != sent[:, :, ::-1]).any()  # the channel flipped some


def test_encrypted_symbols_are_corrupted_at_the_channel_rate():
    """Through BitFlip(0.1, 0.05), encrypted 4-bit symbols arrive wrong with probability 1 − 0.925⁴ = 0.268."""
    model = small_model("noisy_dither", env="commgrid/HiddenGoalNoisyComm-v0", n_envs=64, n_steps=16)
    fraction = np.mean([model._message_stats(model.collect_rollouts())["train/corrupted_symbol_fraction"]
                        for _ in range(4)])
    n = 4 * 16 * 64 * 2 * 10
    expected = 1 - 0.925**4
    assert abs(fraction - expected) < 5 * np.sqrt(expected * (1 - expected) / n)


def test_training_is_deterministic_for_a_seed():
    first = small_model(seed=3).learn(256)
    second = small_model(seed=3).learn(256)
    third = small_model(seed=4).learn(256)
    for a, b in zip(first.actor.parameters(), second.actor.parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert any(not torch.equal(a, c) for a, c in zip(first.actor.parameters(), third.actor.parameters()))


def test_save_load_reproduces_actions(tmp_path):
    model = small_model("noisy_dither", env="commgrid/HiddenGoalNoisyComm-v0").learn(128)
    path = model.save(tmp_path / "model.pt")
    loaded = DiffComm.load(path)
    env_a, env_b = (commgrid.make_vector("commgrid/HiddenGoalNoisyComm-v0", 6, **TINY) for _ in range(2))
    obs_a, _ = env_a.reset(seed=1)
    obs_b, _ = env_b.reset(seed=1)
    state_a = state_b = None
    for _ in range(20):
        act_a, state_a = model.predict(obs_a, state_a, deterministic=True)
        act_b, state_b = loaded.predict(obs_b, state_b, deterministic=True)
        np.testing.assert_array_equal(act_a["action"], act_b["action"])
        np.testing.assert_array_equal(act_a["message"], act_b["message"])
        obs_a, *_ = env_a.step(act_a["action"], act_a["message"])
        obs_b, *_ = env_b.step(act_b["action"], act_b["message"])


@pytest.mark.parametrize("lr_decay", [0.0, 0.01])
def test_learning_rates_decay_with_the_episode_count(lr_decay):
    model = small_model(learning_rate=1e-3, critic_learning_rate=3e-3, lr_decay=lr_decay).learn(2048)
    assert model.num_episodes > 50
    scale = 1 / np.sqrt(1 + lr_decay * model.num_episodes)  # set before the last update, after its rollout
    actor, critic = model.optimizer.param_groups
    assert actor["lr"] == pytest.approx(1e-3 * scale, rel=1e-12)
    assert critic["lr"] == pytest.approx(3e-3 * scale, rel=1e-12)


def test_save_load_keeps_the_schedule(tmp_path):
    model = small_model(lr_decay=0.01).learn(512)
    loaded = DiffComm.load(model.save(tmp_path / "model.pt"))
    assert (loaded.lr_decay, loaded.num_episodes) == (0.01, model.num_episodes)


@pytest.mark.parametrize("value, error", [(-1e-3, ValueError), (float("inf"), ValueError), ("5e-5", TypeError)])
def test_bad_lr_decay_is_refused(value, error):
    with pytest.raises(error, match=rf"lr_decay.*{re.escape(repr(value))}"):
        small_model(lr_decay=value)


def test_evaluating_between_updates_leaves_training_unchanged():
    plain, evaluated = small_model(), small_model()
    plain.learn(256).learn(256, reset_num_timesteps=False)
    evaluated.learn(256)
    evaluate(evaluated, "commgrid/HiddenGoalComm-v0", n_episodes=8, **TINY)
    evaluated.learn(256, reset_num_timesteps=False)
    for a, b in zip(plain.actor.parameters(), evaluated.actor.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_actor_is_decentralised():
    """An agent's action depends on its own observation and received bits only, not on the other's observation."""
    model = small_model("dither")
    env = commgrid.make_vector("commgrid/HiddenGoalComm-v0", 4, **TINY)
    obs, _ = env.reset(seed=0)
    act, _ = model.predict(obs, deterministic=True)
    changed = {k: v.copy() for k, v in obs.items()}
    changed["observation"][:, 1] = np.roll(changed["observation"][:, 1], 1, axis=-1)
    act_changed, _ = model.predict(changed, deterministic=True)
    np.testing.assert_array_equal(act["action"][:, 0], act_changed["action"][:, 0])
    np.testing.assert_array_equal(act["message"][:, 0], act_changed["message"][:, 0])


def test_every_estimator_trains_and_predicts():
    for estimator in ESTIMATOR_NAMES:
        model = small_model(estimator).learn(64)
        env = commgrid.make_vector("commgrid/HiddenGoalComm-v0", 3, message_bits=model.env.message_bits, **TINY)
        result = evaluate(model, env, n_episodes=3)
        assert len(result.lengths) == 3 and np.all(result.lengths <= 16)


def test_recurrent_actor_for_search():
    model = small_model("dither", env="commgrid/CoordinatedSearchComm-v0")
    assert model.recurrent and model.actor.cell is not None
    model.learn(64)
    assert np.isfinite(list(model.episode_statistics().values())).all() or model.num_episodes == 0


def test_bad_arguments():
    with pytest.raises(ValueError, match="'telepathy'"):
        small_model("telepathy")
    with pytest.raises(ValueError, match="commgrid/HiddenGoal-v0"):
        DiffComm("commgrid/HiddenGoal-v0")
    channel = VectorCommChannel(commgrid.GridVectorEnv(commgrid.HiddenGoal, 2), 8, noise=BitFlip(0.1))
    with pytest.raises(ValueError, match="message_bits=40"):
        DiffComm(channel, estimator="dither")
    with pytest.raises(ValueError, match="total_timesteps"):
        small_model().learn(0)
    with pytest.raises(ValueError, match="budget"):
        small_model().learn()
    with pytest.raises(ValueError, match="total_episodes"):
        small_model().learn(total_episodes=-1)
    with pytest.raises(ValueError, match="gamma"):
        small_model(gamma=1.5)


@pytest.mark.parametrize("name", ["learning_rate", "critic_learning_rate", "ent_coef", "vf_coef", "max_grad_norm",
                                  "lr_decay", "gamma", "gae_lambda"])
@pytest.mark.parametrize("value, error", [(-0.5, ValueError), (float("nan"), ValueError), (float("inf"), ValueError),
                                          ("0.1", TypeError), (True, TypeError)],
                         ids=["negative", "nan", "inf", "str", "bool"])
def test_bad_optimiser_values_are_refused_where_they_enter(name, value, error):
    with pytest.raises(error, match=name):
        small_model(**{name: value})


@pytest.mark.parametrize("name", ["learning_rate", "critic_learning_rate", "max_grad_norm"])
def test_zero_step_sizes_are_refused(name):
    with pytest.raises(ValueError, match=name):
        small_model(**{name: 0.0})


@pytest.mark.parametrize("seed, error", [(True, TypeError), (1.5, TypeError), ("3", TypeError), (-1, ValueError),
                                         (2**64, ValueError), (2**70, ValueError), (np.array(3), TypeError)])
def test_bad_seeds_are_refused(seed, error):
    with pytest.raises(error, match="seed"):
        small_model(seed=seed)


@pytest.mark.parametrize("seed", [2**64 - 1, np.uint64(2**63 + 5), 0])
def test_seeds_up_to_two_to_the_64_train(seed):
    model = small_model(seed=seed).learn(64)
    assert model.seed == int(seed) and model.num_timesteps == 64


# ---------------------------------------------------------------------------------------------------------------
# learning: on a 3×3 hidden-goal world the agents can only find their goals if they learn to talk
# ---------------------------------------------------------------------------------------------------------------
LEARN = {"n_envs": 32, "n_steps": 8, "learning_rate": 2e-3, "seed": 0, "env_kwargs": SMALL}


@pytest.fixture(scope="module")
def trained_models():
    return {estimator: DiffComm("commgrid/HiddenGoalComm-v0", estimator=estimator, **LEARN).learn(100_000)
            for estimator in ("none", "dither", "real")}


@pytest.fixture(scope="module")
def trained_lengths(trained_models):
    return {estimator: evaluate(model, "commgrid/HiddenGoalComm-v0", n_episodes=256, seed=1,
                                message_bits=model.env.message_bits, **SMALL).lengths
            for estimator, model in trained_models.items()}


@pytest.mark.slow
@pytest.mark.parametrize("estimator", ["dither", "real"])
def test_communication_beats_silence(trained_lengths, estimator):
    talk, silent = trained_lengths[estimator], trained_lengths["none"]
    standard_error = np.sqrt(talk.var() / len(talk) + silent.var() / len(silent))
    assert talk.mean() < 0.6 * silent.mean()
    assert silent.mean() - talk.mean() > 5 * standard_error


def pettingzoo_episodes(model: DiffComm, env_id: str, n_episodes: int, seed: int, deterministic: bool = True,
                        **env_kwargs) -> tuple[np.ndarray, np.ndarray]:
    """(lengths, solved) of episodes played through ``pettingzoo.make("parallel", ...)`` with ``model.policy()``."""
    pettingzoo = pytest.importorskip("pettingzoo")
    env = pettingzoo.make("parallel", env_id, **env_kwargs)
    policy = model.policy(deterministic=deterministic)
    lengths, solved = [], []
    for episode in range(n_episodes):
        observations, _ = env.reset(seed=seed if episode == 0 else None)
        policy.reset()
        steps, terminated = 0, False
        while env.agents:
            observations, _, terminations, _, _ = env.step(policy.act(observations))
            steps, terminated = steps + 1, any(terminations.values())
        lengths.append(steps)
        solved.append(terminated)
    return np.array(lengths), np.array(solved)


@pytest.mark.slow
def test_a_trained_model_solves_episodes_in_a_pettingzoo_loop(trained_models):
    """Sampled actions, as :func:`baselines.evaluation.evaluate` plays by default: greedy play of a policy trained
    this briefly can repeat a blocked move until the episode ends (on an AVX2 machine, whose float rounding trains
    a slightly different model, greedy play solved 62% of these episodes and sampled play 97%)."""
    lengths, solved = pettingzoo_episodes(trained_models["dither"], "commgrid/HiddenGoalComm-v0", 128, seed=3,
                                          deterministic=False, **SMALL)
    silent_lengths, _ = pettingzoo_episodes(trained_models["none"], "commgrid/HiddenGoalComm-v0", 128, seed=3,
                                            deterministic=False, **SMALL)
    assert solved.mean() > 0.8
    assert lengths.mean() < 0.6 * silent_lengths.mean()


@pytest.mark.parametrize("deterministic", [True, False])
def test_the_pettingzoo_policy_acts_as_predict_on_the_batched_face(deterministic):
    """Same seed, same key counters, same channel noise: the PettingZoo loop replays the one-world batched run."""
    kwargs = {"size": 3, "max_cycles": 6}
    env_id = "commgrid/HiddenGoalNoisyComm-v0"
    played, replayed = (small_model("noisy_dither", env_id, n_envs=2, env_kwargs=kwargs) for _ in range(2))
    pettingzoo = pytest.importorskip("pettingzoo")
    env = pettingzoo.make("parallel", env_id, **kwargs)
    policy = played.policy(deterministic=deterministic)
    loop_actions = []
    for episode in range(4):
        observations, _ = env.reset(seed=7 if episode == 0 else None)
        policy.reset()
        while env.agents:
            actions = policy.act(observations)
            loop_actions.append([(actions[a]["action"], actions[a]["message"].tolist()) for a in env.possible_agents])
            observations, *_ = env.step(actions)
    venv = commgrid.make_vector(env_id, 1, **kwargs)
    obs, _ = venv.reset(seed=7)
    state, start, batched_actions = None, np.array([True]), []
    while len(batched_actions) < len(loop_actions):
        act, state = replayed.predict(obs, state, start, deterministic=deterministic)
        batched_actions.append([(act["action"][0, i], act["message"][0, i].tolist()) for i in range(2)])
        obs, _, terminated, truncated, _ = venv.step(act["action"], act["message"])
        start = terminated | truncated
    assert loop_actions == batched_actions


def test_logs_the_fixed_keys(tmp_path):
    model = small_model("noisy_dither", env="commgrid/HiddenGoalNoisyComm-v0", tensorboard_log=str(tmp_path))
    model.learn(256, log_interval=2)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for key in ("rollout/ep_len_mean", "rollout/ep_rew_mean", "rollout/success_rate", "train/policy_loss",
                "train/value_loss", "train/entropy", "train/message_bit_entropy", "train/corrupted_symbol_fraction",
                "time/fps", "time/episodes", "time/total_timesteps"):
        assert key in header
    assert any(path.name.startswith("events.out.tfevents") for path in tmp_path.iterdir())


# ---------------------------------------------------------------------------------------------------------------
# reinforce: the paper's RCL in the same actor-critic
# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("entropy_coef, num_agents", [(0.0, 2), (0.1, 2), (0.0, 3)])
def test_reinforce_gradient_on_the_message_head_is_the_reinforce_formula(entropy_coef, num_agents, monkeypatch):
    """∂loss/∂(message-head bias) = −Σ (b − p)·Σ_{j≠i} A_j(t+1) / (T·N·K) − c·Σ p(1−p)·log((1−p)/p) / (T·N·K)."""
    probabilities = []
    original_encode = ReinforceEstimator.encode

    def spy(self, z, ctx):
        probabilities.append(z.detach().clone())
        return original_encode(self, z, ctx)

    monkeypatch.setattr(ReinforceEstimator, "encode", spy)
    model = small_model("reinforce", n_envs=3, n_steps=5, message_length=2, levels=4,
                        estimator_kwargs={"entropy_coef": entropy_coef},
                        env_kwargs={"size": 3, "max_cycles": 3, "num_agents": num_agents})
    rollout = model.collect_rollouts()
    assert rollout.dones.any()  # episode ends inside the rollout: their bits are never received
    loss, _ = model.loss(rollout)
    model.optimizer.zero_grad()
    loss.backward()
    advantages = model._advantages(model._values(rollout.states, rollout.other_actions), rollout).numpy()
    p = torch.stack(probabilities).double().numpy()  # (T, N, K, bits)
    b = rollout.sent_bits.astype(np.float64)
    steps, worlds, agents = advantages.shape
    expected = np.zeros(p.shape[-1])
    for t in range(steps - 1):  # the last step's bits have no receiver step in the rollout
        for n in range(worlds):
            if rollout.dones[t, n]:
                continue
            for i in range(agents):
                credit = sum(advantages[t + 1, n, j] for j in range(agents) if j != i)
                expected -= (b[t, n, i] - p[t, n, i]) * credit
    expected -= entropy_coef * (p * (1 - p) * np.log((1 - p) / p)).sum(axis=(0, 1, 2))
    expected /= steps * worlds * agents
    np.testing.assert_allclose(model.actor.message_head.bias.grad.double().numpy(), expected, rtol=1e-4, atol=1e-9)


def test_reinforce_sends_sampled_bits_through_the_noisy_channel_without_a_gradient_path():
    model = small_model("reinforce", env="commgrid/HiddenGoalNoisyComm-v0")
    rollout = model.collect_rollouts()
    assert rollout.sent_bits.shape == (4, 8, 2, 40) and 0.2 < rollout.sent_bits.mean() < 0.8
    assert (route_bits(rollout.sent_bits) != rollout.received_bits).any()  # the channel flipped some
    assert sender_gradient(model) == 0  # the policy loss does not reach the sender: only the REINFORCE term does


def route_bits(sent: np.ndarray) -> np.ndarray:
    return sent[:, :, ::-1].reshape(*sent.shape[:2], 2, -1)


class SignalGame:
    """Two steps an episode: agent 0 sees a coin c at step 0; at step 1 both earn 1 if agent 1's action is c.

    Without a message agent 1 can do no better than 1/2; with the sender's bit, 1.
    """

    num_agents = 2
    world = None

    def __init__(self, num_envs: int) -> None:
        self.num_envs = num_envs
        self.single_observation_space = spaces.Box(0.0, 1.0, (2, 1, 1), np.float32)
        self.state_space = spaces.Box(0.0, 1.0, (4, 1, 1), np.float32)

    def _obs(self) -> np.ndarray:
        obs = np.zeros((self.num_envs, 2, 2, 1, 1), np.float32)
        obs[:, 0, 0, 0, 0] = self.coin
        obs[:, :, 1, 0, 0] = self.t[:, None]
        return obs

    def state(self) -> np.ndarray:
        return np.stack([self.coin, self.t, self.coin, self.t], axis=1)[:, :, None, None].astype(np.float32)

    def reset(self, seed=None):
        self.rng = np.random.default_rng(seed)
        self.coin = self.rng.integers(0, 2, self.num_envs).astype(np.float32)
        self.t = np.zeros(self.num_envs, np.float32)
        return self._obs(), {}

    def step(self, actions):
        done = self.t == 1
        reward = np.where(done, (actions[:, 1] == self.coin).astype(np.float32), 0.0).astype(np.float32)
        self.t = self.t + 1
        info = {}
        index = np.flatnonzero(done)
        if index.size:
            info = {"final_index": index, "final_obs": self._obs()[index], "final_state": self.state()[index],
                    "episode": {"length": np.full(index.size, 2), "team_return": 2 * reward[index],
                                "success": reward[index] > 0}}
            self.coin[index] = self.rng.integers(0, 2, index.size)
            self.t[index] = 0
        return self._obs(), np.repeat(reward[:, None], 2, axis=1), done, np.zeros(self.num_envs, bool), info


@pytest.mark.slow
def test_reinforce_learns_to_signal_a_coin():
    """~3 s: REINFORCE on the bit, credited by the receiver's next advantage, beats the no-message ceiling of 1/2."""
    model = DiffComm(VectorCommChannel(SignalGame(256), message_bits=1), estimator="reinforce", message_length=1,
                     levels=2, n_steps=2, network="tiny", learning_rate=1e-2, seed=0)
    model.learn(160_000)
    assert model.episode_statistics()["rollout/success_rate"] > 0.9  # of the last 100 episodes; 1/2 without


# ---------------------------------------------------------------------------------------------------------------
# budgets, checkpoints and resume
# ---------------------------------------------------------------------------------------------------------------
def test_episode_budget_stops_at_the_first_update_that_reaches_it():
    model = small_model()
    model.learn(total_episodes=30)
    per_update = 8 * 4  # at most one episode per world-step: N·T
    assert 30 <= model.num_episodes < 30 + per_update
    before = model.num_episodes
    model.learn(total_episodes=10, reset_num_timesteps=False)
    assert before + 10 <= model.num_episodes < before + 10 + per_update
    assert small_model().learn(total_timesteps=64, total_episodes=10**6).num_timesteps == 64


def same_run(first: DiffComm, second: DiffComm) -> bool:
    modules = [(first.actor, second.actor), (first.critic, second.critic)]
    weights = all(torch.equal(a, b) for x, y in modules for a, b in zip(x.parameters(), y.parameters(), strict=True))
    return weights and first.episode_statistics() == second.episode_statistics() and (
        (first.num_timesteps, first.num_episodes) == (second.num_timesteps, second.num_episodes))


@pytest.mark.parametrize("estimator, env, kwargs", [
    ("dither", "commgrid/HiddenGoalComm-v0", {"lr_decay": 0.01}),
    ("noisy_dither", "commgrid/HiddenGoalNoisyComm-v0", {}),
    ("reinforce", "commgrid/HiddenGoalNoisyComm-v0", {}),
    ("dru", "commgrid/CoordinatedSearchComm-v0", {}),  # GRU: the hidden state is carried over
    ("gumbel", "commgrid/CoordinatedSearchComm-v0", {"env_kwargs": {**TINY, "noise": GilbertElliott(0.1, 0.5)}}),
])
def test_resumed_run_equals_the_uninterrupted_one_bit_for_bit(tmp_path, estimator, env, kwargs):
    uninterrupted = small_model(estimator, env, **kwargs).learn(288)
    small_model(estimator, env, **kwargs).learn(160).save(tmp_path / "model.pt")
    resumed = DiffComm.load(tmp_path / "model.pt").learn(128, reset_num_timesteps=False)
    assert resumed.num_episodes > 0 and same_run(uninterrupted, resumed)


def test_resume_with_an_episode_budget(tmp_path):
    uninterrupted = small_model().learn(total_episodes=40)
    interrupted = small_model().learn(total_episodes=20)
    interrupted.save(tmp_path / "model.pt")
    resumed = DiffComm.load(tmp_path / "model.pt").learn(total_episodes=40 - interrupted.num_episodes,
                                                         reset_num_timesteps=False)
    assert same_run(uninterrupted, resumed)


def test_a_run_killed_after_a_periodic_checkpoint_resumes_exactly(tmp_path):
    from baselines.callbacks import PeriodicCheckpoint

    uninterrupted = small_model().learn(total_episodes=40)

    class Killed(Exception):
        pass

    def kill_after_third_update(model):
        if model.num_timesteps == 3 * 32:
            raise Killed

    with pytest.raises(Killed):
        small_model().learn(total_episodes=40, callback=[PeriodicCheckpoint(tmp_path / "model.pt", 0),
                                                         kill_after_third_update])
    resumed = DiffComm.load(tmp_path / "model.pt")
    assert resumed.num_timesteps == 3 * 32
    resumed.learn(total_episodes=40 - resumed.num_episodes, reset_num_timesteps=False)
    assert same_run(uninterrupted, resumed)


def test_a_fresh_model_round_trips_and_trains_like_the_original(tmp_path):
    loaded = DiffComm.load(small_model(seed=5).save(tmp_path / "model.pt"))
    assert same_run(small_model(seed=5).learn(64), loaded.learn(64))


def test_overrides_that_change_the_env_start_it_afresh(tmp_path):
    path = small_model().learn(64).save(tmp_path / "model.pt")
    assert DiffComm.load(path)._last_obs is not None
    assert DiffComm.load(path, verbose=0)._last_obs is not None
    fresh = DiffComm.load(path, n_envs=4)
    assert fresh._last_obs is None and fresh.n_envs == 4 and fresh.num_timesteps == 64


def test_the_config_is_every_constructor_argument(tmp_path):
    model = small_model("gumbel", estimator_kwargs={"temperature": 0.5}, lr_decay=1e-4, normalize_advantage=True,
                        env_kwargs={**TINY, "noise": BitFlip(0.1, 0.05), "idle_penalty": -0.5})
    config = model._config()
    assert set(config) == set(inspect.signature(DiffComm.__init__).parameters) - {"self", "env"}
    json.dumps(config)
    loaded = DiffComm.load(model.save(tmp_path / "model.pt"))
    assert loaded._config() == config
    assert loaded.estimator.temperature == 0.5 and loaded.env.noise.p10 == 0.05
    assert loaded.env.venv.world.rewards.idle_penalty == -0.5


def damage_flip(data: bytes) -> bytes:
    middle = len(data) // 2
    return data[:middle] + bytes([data[middle] ^ 0x01]) + data[middle + 1 :]


@pytest.mark.parametrize("damage", [damage_flip, lambda data: data[: len(data) // 2], lambda data: b"",
                                    lambda data: b"PK\x03\x04 not a checkpoint" + data[:100]],
                         ids=["flipped-byte", "truncated", "empty", "foreign"])
def test_damaged_checkpoints_are_refused(tmp_path, damage):
    path = small_model().learn(64).save(tmp_path / "model.pt")
    path.write_bytes(damage(path.read_bytes()))
    with pytest.raises(CheckpointError, match=r"model\.pt"):
        DiffComm.load(path)


def test_torch_pickles_are_refused(tmp_path):
    path = tmp_path / "old.pt"
    torch.save({"config": {}, "actor": {}}, path)
    with pytest.raises(CheckpointError, match="not a commgrid checkpoint"):
        DiffComm.load(path)


# ---------------------------------------------------------------------------------------------------------------
# callbacks and imports
# ---------------------------------------------------------------------------------------------------------------
def test_callables_and_on_step_objects_stop_training():
    class Stopper:
        def __init__(self):
            self.calls = 0

        def on_step(self):
            self.calls += 1
            return self.calls < 3

    stopper = Stopper()
    assert small_model().learn(10_000, callback=stopper).num_timesteps == 3 * 32
    assert small_model().learn(10_000, callback=lambda model: model.num_timesteps < 64).num_timesteps == 64
    assert small_model().learn(10_000, callback=[lambda model: None, Stopper()]).num_timesteps == 3 * 32


def test_stable_baselines3_callbacks_are_driven_as_sb3_drives_them():
    base = pytest.importorskip("stable_baselines3.common.callbacks")

    class Recorder(base.BaseCallback):
        def __init__(self):
            super().__init__()
            self.events = []

        def _on_training_start(self):
            self.events.append("start")

        def _on_step(self):
            self.events.append(self.num_timesteps)
            return self.n_calls < 2

        def _on_training_end(self):
            self.events.append("end")

    recorder = Recorder()
    model = small_model().learn(10_000, callback=recorder)
    assert recorder.model is model and recorder.events == ["start", 32, 64, "end"]


def run_python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=str(ROOT), timeout=120)


ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_import_baselines_loads_no_stable_baselines3():
    result = run_python("import sys, baselines; baselines.DiffComm; "
                        "print(sorted(m for m in sys.modules if m.split('.')[0] in "
                        "('stable_baselines3', 'sb3_contrib', 'supersuit')))")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_import_baselines_without_torch_names_the_extra():
    result = run_python("import sys; sys.modules['torch'] = None; import baselines")
    assert result.returncode != 0
    assert 'pip install "commgrid[baselines]"' in result.stderr


def test_trains_on_obstacle_worlds_with_the_obstacle_map_last_in_every_vantage():
    model = DiffComm("commgrid/HiddenGoalObstaclesComm-v0", n_envs=4, n_steps=4, network="tiny", seed=0,
                     env_kwargs={"size": 5})
    k = model.num_agents
    assert model._vantage_planes.tolist() == [[0, 1, 2, 3, 4], [2, 3, 0, 1, 4]]
    first_layer = model.critic.state_dict()["body.0.weight"]  # the tiny critic: flat state planes + others' actions
    assert first_layer.shape[1] == (2 * k + 1) * 5 * 5 + (k - 1) * 5
    model.learn(total_timesteps=64)
    assert model.num_timesteps == 64
