"""The differentiable trainer: gradients through the channel, real bits on the wire, learning, determinism, I/O."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

import commgrid
from baselines import DiffComm, evaluate
from baselines.estimators import ESTIMATOR_NAMES
from wrappers import BitFlip, VectorCommChannel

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
    with pytest.raises(ValueError, match="gamma"):
        small_model(gamma=1.5)


# ---------------------------------------------------------------------------------------------------------------
# learning: on a 3×3 hidden-goal world the agents can only find their goals if they learn to talk
# ---------------------------------------------------------------------------------------------------------------
LEARN = {"n_envs": 32, "n_steps": 8, "learning_rate": 2e-3, "seed": 0, "env_kwargs": SMALL}


@pytest.fixture(scope="module")
def trained_lengths():
    lengths = {}
    for estimator in ("none", "dither", "real"):
        model = DiffComm("commgrid/HiddenGoalComm-v0", estimator=estimator, **LEARN).learn(100_000)
        lengths[estimator] = evaluate(model, "commgrid/HiddenGoalComm-v0", n_episodes=256, seed=1,
                                      message_bits=model.env.message_bits, **SMALL).lengths
    return lengths


@pytest.mark.parametrize("estimator", ["dither", "real"])
def test_communication_beats_silence(trained_lengths, estimator):
    talk, silent = trained_lengths[estimator], trained_lengths["none"]
    standard_error = np.sqrt(talk.var() / len(talk) + silent.var() / len(silent))
    assert talk.mean() < 0.6 * silent.mean()
    assert silent.mean() - talk.mean() > 5 * standard_error


def test_logs_the_fixed_keys(tmp_path):
    model = small_model("noisy_dither", env="commgrid/HiddenGoalNoisyComm-v0", tensorboard_log=str(tmp_path))
    model.learn(256, log_interval=2)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for key in ("rollout/ep_len_mean", "rollout/ep_rew_mean", "rollout/success_rate", "train/policy_loss",
                "train/value_loss", "train/entropy", "train/message_bit_entropy", "train/corrupted_symbol_fraction",
                "time/fps", "time/episodes", "time/total_timesteps"):
        assert key in header
    assert any(path.name.startswith("events.out.tfevents") for path in tmp_path.iterdir())
