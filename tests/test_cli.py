"""The ``commgrid`` command end to end on a tiny budget, and its errors."""

from __future__ import annotations

import json
import signal

import numpy as np
import pytest
from PIL import Image

from baselines import DiffComm
from baselines.cli import build_parser, main
from baselines.experiment import parse_noise, read_curve
from wrappers import BitFlip, Compose, GilbertElliott, MessageDrop

TINY = ["--size", "3", "--max-cycles", "12", "--n-envs", "4", "--n-steps", "4", "--network", "tiny",
        "--no-progress", "--eval-episodes", "8", "--curve-points", "4"]


def test_train_evaluate_plot_gif(tmp_path, capsys):
    run = tmp_path / "run" / "seed0"
    assert main(["train", "--timesteps", "256", "--log-dir", str(run), "--noise", "bitflip:0.1,0.05",
                 "--env", "commgrid/HiddenGoalNoisyComm-v0", "--estimator", "noisy_dither", "--lr-decay", "0.01",
                 *TINY]) == 0
    assert DiffComm.load(run / "model.pt").lr_decay == 0.01
    summary = json.loads((run / "summary.json").read_text())
    assert summary["episodes"] == 8 and 1 <= summary["mean_length"] <= 12
    curve = read_curve(run / "curve.csv")
    np.testing.assert_array_equal(curve["env_steps"], [64, 128, 192, 256])
    assert np.all(np.diff(curve["episodes"]) >= 0)

    assert main(["evaluate", str(run / "model.pt"), "--episodes", "6"]) == 0
    evaluation = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert evaluation["episodes"] == 6 and evaluation["mean_length"] <= 12

    assert main(["plot", str(run / "curve.csv"), "--out", str(tmp_path / "c.png"), "--oracle", "2.7"]) == 0
    assert Image.open(tmp_path / "c.png").size[0] > 300

    assert main(["gif", str(run / "model.pt"), "--out", str(tmp_path / "e.gif"), "--max-steps", "5"]) == 0
    gif = Image.open(tmp_path / "e.gif")
    assert 2 <= gif.n_frames <= 6


def test_train_by_episodes(tmp_path):
    run = tmp_path / "run"
    assert main(["train", "--episodes", "300", "--log-dir", str(run), "--recurrent", *TINY]) == 0
    assert DiffComm.load(run / "model.pt").recurrent  # a GRU actor on the hidden-goal task, on request
    curve = read_curve(run / "curve.csv")
    assert 300 <= curve["episodes"][-1] < 400 and curve["episodes"][-2] < 300
    assert json.loads((run / "summary.json").read_text())["episodes_trained"] == curve["episodes"][-1]
    with pytest.raises(SystemExit):
        main(["train", "--episodes", "5", "--timesteps", "64"])


def test_help_explains_every_option():
    parser = build_parser()
    for command in ("train", "evaluate", "plot", "gif", "bench"):
        sub = parser._subparsers._group_actions[0].choices[command]
        for action in sub._actions:
            assert action.help, f"{command} {action.option_strings} has no help"


def test_errors_say_what_to_fix(tmp_path, capsys):
    assert main(["train", "--noise", "thunder:0.3", "--log-dir", str(tmp_path), *TINY]) == 2
    assert "unknown noise model 'thunder'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--timesteps", "-5"])
    assert "positive integer" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--lr-decay", "-1"])
    assert "expected a finite number >= 0, got '-1'" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "missing.txt")]) == 2
    assert ".pt (DiffComm) or .zip (RCL)" in capsys.readouterr().err


def test_parse_noise():
    assert parse_noise("none") is None and parse_noise("paper") == "paper"
    assert repr(parse_noise("bitflip:0.1,0.05")) == repr(BitFlip(0.1, 0.05))
    composed = parse_noise("drop:0.2+gilbert:0.05,0.25,0,0.5")
    assert isinstance(composed, Compose)
    assert repr(composed) == repr(Compose(MessageDrop(0.2), GilbertElliott(0.05, 0.25, 0.0, 0.5)))
    with pytest.raises(ValueError, match="numbers"):
        parse_noise("bitflip:high")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    run = tmp_path_factory.mktemp("trained") / "run"
    assert main(["train", "--timesteps", "128", "--log-dir", str(run), *TINY]) == 0
    return run


def test_a_used_log_dir_is_refused_unless_overwrite_or_resume(trained, tmp_path, capsys):
    assert main(["train", "--timesteps", "64", "--log-dir", str(trained), *TINY]) == 2
    err = capsys.readouterr().err
    assert "already holds a run" in err and "--overwrite" in err and "--resume" in err and err.count("\n") == 1
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in ("summary.json", "curve.csv"):
        (copy / name).write_bytes((trained / name).read_bytes())
    assert main(["train", "--timesteps", "64", "--log-dir", str(copy), "--overwrite", *TINY]) == 0
    assert json.loads((copy / "summary.json").read_text())["budget"] == {"timesteps": 64}
    assert main(["train", "--resume", str(copy)]) == 0
    assert "already finished" in capsys.readouterr().out


def test_an_unwritable_log_dir_is_refused_before_training(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["train", "--timesteps", "100000000", "--log-dir", str(blocker / "run"), *TINY]) == 2
    assert "not writable" in capsys.readouterr().err


def test_ctrl_c_saves_and_resume_finishes(tmp_path, monkeypatch, capsys):
    from baselines import experiment

    learn, calls = experiment.Experiment._learn_more, []

    def learn_then_ctrl_c(self, amount):
        learn(self, amount)
        calls.append(amount)
        if len(calls) == 2:
            signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(experiment.Experiment, "_learn_more", learn_then_ctrl_c)
    run = tmp_path / "run"
    assert main(["train", "--episodes", "200", "--log-dir", str(run), *TINY]) == 130
    assert f"commgrid train --resume {run}" in capsys.readouterr().out
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "interrupted" and 0 < summary["episodes_trained"] < 200
    assert (run / "checkpoint.json").exists() and not (run / "model.pt").exists()
    monkeypatch.setattr(experiment.Experiment, "_learn_more", learn)
    assert main(["train", "--resume", str(run)]) == 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "finished" and summary["episodes_trained"] >= 200
    assert DiffComm.load(run / "model.pt").num_episodes == summary["episodes_trained"]


def test_the_summary_records_the_channel_and_every_env_argument(trained):
    summary = json.loads((trained / "summary.json").read_text())
    assert summary["channel"] == {"message_bits": 40, "noise": None}
    assert summary["env_arguments"]["size"] == 3 and summary["env_arguments"]["max_cycles"] == 12
    assert summary["env_arguments"]["num_agents"] == 2 and "move_penalty" in summary["env_arguments"]
    assert summary["config"]["noise"] == "paper" and summary["env_id"] == "commgrid/HiddenGoalComm-v0"


def test_evaluate_on_another_env_says_so_in_one_line(trained, capsys):
    for extra in (["--size", "4"], ["--env", "commgrid/CoordinatedSearchComm-v0", "--size", "3"]):
        assert main(["evaluate", str(trained / "model.pt"), "--episodes", "2", *extra]) == 2
        err = capsys.readouterr().err
        assert "cannot act in" in err and err.count("\n") == 1


def test_damaged_or_foreign_checkpoints_give_one_line(trained, tmp_path, capsys):
    damaged = tmp_path / "model.pt"
    data = bytearray((trained / "model.pt").read_bytes())
    data[-100] ^= 0xFF
    damaged.write_bytes(bytes(data))
    foreign = tmp_path / "foreign.pt"
    foreign.write_bytes(b"\x80\x04K\x01.")
    for path, words in ((damaged, "checksum"), (foreign, "not a commgrid checkpoint")):
        for command in (["evaluate", str(path)], ["gif", str(path), "--out", str(tmp_path / "e.gif")]):
            assert main(command) == 2
            err = capsys.readouterr().err
            assert words in err and err.count("\n") == 1


def test_rcl_takes_no_estimator(tmp_path, capsys):
    assert main(["train", "--method", "rcl", "--estimator", "gumbel", "--log-dir", str(tmp_path / "r"), *TINY]) == 2
    assert "--method rcl" in capsys.readouterr().err and not (tmp_path / "r").exists()
    assert "reinforce" in build_parser()._subparsers._group_actions[0].choices["train"]._option_string_actions[
        "--estimator"].choices


def test_plot_averages_only_the_seeds_of_one_run(tmp_path):
    from baselines.cli import _curve_label

    assert _curve_label(tmp_path / "runs" / "a" / "curve.csv", "auto") != _curve_label(
        tmp_path / "runs" / "b" / "curve.csv", "auto")
    assert _curve_label(tmp_path / "m" / "seed0" / "curve.csv", "auto") == _curve_label(
        tmp_path / "m" / "seed1" / "curve.csv", "auto")


def test_the_scripts_argument_helper():
    import dataclasses

    from baselines.cli import parse_script_args

    @dataclasses.dataclass
    class Options:
        count: int = 3
        """how many"""
        rate: float | None = None
        flag: bool = False
        words: list[str] = dataclasses.field(default_factory=list)

    assert parse_script_args(Options, argv=[]) == Options()
    assert parse_script_args(Options, argv=["--count", "2.5e5", "--rate", "0.1", "--flag", "--words", "a"]) == \
        Options(250_000, 0.1, True, ["a"])
    assert parse_script_args(Options, argv=["--rate", "none"]).rate is None
    with pytest.raises(SystemExit):
        parse_script_args(Options, argv=["--count", "1.5"])


def test_evaluate_sweep_and_analyze_are_wired_into_the_command(trained, tmp_path, capsys):
    model = str(trained / "model.pt")
    assert main(["evaluate", model, "--sweep", "bitflip:0,0.3", "--episodes", "10", "--sweep-out",
                 str(tmp_path / "sweep.png")]) == 0
    table = capsys.readouterr().out
    assert "| none |" in table and "| bitflip:0.3 |" in table
    assert (tmp_path / "sweep.png").exists() and (tmp_path / "sweep.md").read_text().startswith("| channel")
    assert main(["analyze", model, "--episodes", "10", "--out", str(tmp_path / "protocol.png"), "--json",
                 str(tmp_path / "protocol.json")]) == 0
    report = json.loads((tmp_path / "protocol.json").read_text())
    assert report["bits_available"] == 40 and "mutual_information_bits" in report
    assert Image.open(tmp_path / "protocol.png").size[0] > 0
