"""Other MARL libraries' own PettingZoo adapters, run unmodified on every registered id (TorchRL here)."""

from __future__ import annotations

import warnings

import pytest
import torch

import commgrid

torchrl_envs = pytest.importorskip("torchrl.envs")
from torchrl.envs.utils import check_env_specs  # noqa: E402


def torchrl_env(env_id: str, **options):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        return torchrl_envs.PettingZooWrapper(env=commgrid.make_parallel(env_id, **options), return_state=True,
                                              use_mask=False, seed=0)


@pytest.mark.parametrize("env_id", [*commgrid.ENV_IDS, *commgrid.COMM_ENV_IDS])
def test_torchrl_specs_and_rollout(env_id):
    env = torchrl_env(env_id)
    check_env_specs(env, seed=0)
    rollout = env.rollout(64, break_when_any_done=False)
    assert rollout.batch_size == torch.Size([64])
    assert rollout["next", "state"].shape[1:] == (4, 10, 10)


@pytest.mark.parametrize("env_id", ["commgrid/HiddenGoalComm-v0", "commgrid/CoordinatedSearchComm-v0"])
def test_torchrl_sees_the_messages_of_the_same_step(env_id):
    rollout = torchrl_env(env_id).rollout(64, break_when_any_done=False)
    sent = rollout["agent", "action", "message"]  # (T, K, bits), random bits from the action spec
    received = rollout["next", "agent", "observation", "messages"]
    assert sent.shape == received.shape == (64, 2, 40)
    assert sent.float().mean().item() == pytest.approx(0.5, abs=0.035)  # 5 standard errors of 5120 fair bits
    torch.testing.assert_close(received[:, 1], sent[:, 0])
    torch.testing.assert_close(received[:, 0], sent[:, 1])


@pytest.mark.parametrize("env_id", commgrid.COMM_ENV_IDS)
def test_torchrl_takes_the_library_friendly_options(env_id):
    env = torchrl_env(env_id, message_space="multidiscrete", observation_layout="hwc")
    check_env_specs(env, seed=0)
    rollout = env.rollout(16, break_when_any_done=False)
    assert rollout["next", "state"].shape[1:] == (10, 10, 4)
    assert rollout["next", "agent", "observation", "observation"].shape[-3:] == (10, 10, 2 if "Hidden" in env_id else 4)
    messages = rollout["next", "agent", "observation", "messages"]  # TorchRL one-hot encodes MultiDiscrete: (..., 2)
    assert messages.shape[:3] == (16, 2, 40) and set(messages.unique().tolist()) <= {0, 1}
