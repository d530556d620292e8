"""Figure runs: resumed bit for bit from their checkpoints, finished only with the same config and budget."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from baselines.experiment import Experiment, Interrupted, ParentGone, Run, StopWhenFlat, read_curve

TINY = {"n_envs": 4, "n_steps": 4, "network": "tiny"}


def tiny(episodes: int = 120, **kwargs) -> Experiment:
    return Experiment("diffcomm", "commgrid/HiddenGoalComm-v0", episodes=episodes, curve_points=4, seed=3,
                      env_kwargs={"size": 3, "max_cycles": 12}, model_kwargs=dict(TINY), **kwargs)


def curve_without_time(folder):
    curve = read_curve(folder / "curve.csv")
    return {key: value for key, value in curve.items() if key != "wall_time"}


def test_an_interrupted_run_resumes_bit_for_bit(tmp_path):
    whole = Run(tiny(), tmp_path / "whole", eval_episodes=8)
    assert whole.execute()[0] == "trained"

    polls = iter(range(1000))
    broken = Run(tiny(), tmp_path / "broken", eval_episodes=8, checkpoint_seconds=0.0)
    with pytest.raises(Interrupted):
        broken.execute(should_stop=lambda: next(polls) == 9)
    interrupted = json.loads((tmp_path / "broken" / "summary.json").read_text())
    assert interrupted["status"] == "interrupted" and 0 < interrupted["episodes_trained"] < 120
    assert not Run(tiny(), tmp_path / "broken").finished

    what, summary = Run(tiny(), tmp_path / "broken", eval_episodes=8).execute()
    assert what == "resumed" and summary["status"] == "finished"
    expected = json.loads((tmp_path / "whole" / "summary.json").read_text())
    for key in ("episodes_trained", "env_steps_trained", "mean_length", "mean_reward", "config_hash"):
        assert summary[key] == expected[key], key
    for key, column in curve_without_time(tmp_path / "whole").items():
        np.testing.assert_array_equal(curve_without_time(tmp_path / "broken")[key], column, err_msg=key)
    resumed, straight = (Run(tiny(), tmp_path / name) for name in ("broken", "whole"))
    for run in (resumed, straight):
        assert run.resume()
    for a, b in zip(resumed.experiment.model.actor.parameters(), straight.experiment.model.actor.parameters(),
                    strict=True):
        assert torch.equal(a, b)
    assert len(list((tmp_path / "broken").glob("model-*.pt"))) == 1


def test_finished_only_with_the_same_config_and_budget(tmp_path):
    run = Run(tiny(episodes=40), tmp_path, eval_episodes=4)
    run.execute()
    assert run.finished and Run(tiny(episodes=40), tmp_path).execute()[0] == "kept"
    assert not Run(tiny(episodes=60), tmp_path).finished  # another budget
    assert not Run(tiny(episodes=40, levels=8), tmp_path).finished  # another config
    summary = tmp_path / "summary.json"
    text = summary.read_text()
    summary.write_text(text[: len(text) // 2])  # truncated
    assert not Run(tiny(episodes=40), tmp_path).finished
    summary.write_text(json.dumps({**json.loads(text), "status": "interrupted"}))
    assert not Run(tiny(episodes=40), tmp_path).finished
    # a different budget retrains from scratch and leaves nothing of the old run behind
    what, record = Run(tiny(episodes=60), tmp_path, eval_episodes=4).execute()
    assert what == "trained" and record["budget"] == {"episodes": 60}
    assert read_curve(tmp_path / "curve.csv")["episodes"][-1] >= 60


def test_the_summary_records_the_channel_and_every_env_argument(tmp_path):
    experiment = Experiment("diffcomm", "commgrid/HiddenGoalNoisyComm-v0", estimator="noisy_dither", episodes=20,
                            curve_points=2, noise="bitflip:0.2,0.1", env_kwargs={"size": 3}, model_kwargs=TINY)
    _, summary = Run(experiment, tmp_path, eval_episodes=4).execute()
    assert summary["channel"] == {"message_bits": 40, "noise": {"type": "BitFlip", "p01": 0.2, "p10": 0.1}}
    assert summary["env_arguments"]["size"] == 3 and summary["env_arguments"]["max_cycles"] == 256
    assert "idle_penalty" in summary["env_arguments"]


def test_a_worker_whose_parent_died_writes_nothing(tmp_path):
    run = Run(tiny(episodes=40), tmp_path / "run", alive=lambda: False)
    with pytest.raises(ParentGone):
        run.execute()
    assert not (tmp_path / "run" / "summary.json").exists()
    assert not (tmp_path / "run" / "curve.csv").exists()


def test_stop_when_flat():
    rule = StopWhenFlat(min_episodes=100, window=50, tolerance=0.02)
    flat = [{"episodes": e, "ep_len_mean": 250.0 - 0.01 * e} for e in range(0, 201, 10)]
    falling = [{"episodes": e, "ep_len_mean": 250.0 - e} for e in range(0, 201, 10)]
    assert rule.is_flat(flat) and not rule.is_flat(falling)
    assert not rule.is_flat(flat[:9])  # before min_episodes
    run = tiny(episodes=400, stop_when_flat=StopWhenFlat(min_episodes=40, window=20, tolerance=10.0))
    run.train()
    assert run.stopped_early and run.finished and run.curve[-1]["episodes"] < 400


def test_a_checkpoint_whose_env_state_no_longer_loads_continues_from_its_weights(tmp_path, monkeypatch):
    from baselines import experiment as module

    polls = iter(range(10_000))
    with pytest.raises(Interrupted):
        Run(tiny(episodes=60), tmp_path, eval_episodes=4).execute(should_stop=lambda: next(polls) >= 30)

    def broken_load(path, env=None):
        raise ValueError("the env's saved state does not fit")

    monkeypatch.setattr(module, "load_model", broken_load)
    with pytest.warns(UserWarning, match="fresh env"):
        what, summary = Run(tiny(episodes=60), tmp_path, eval_episodes=4).execute()
    assert what == "resumed" and "fresh env" in summary["resume_note"] and summary["episodes_trained"] >= 60
