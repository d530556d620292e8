"""The ``commgrid`` command end to end on a tiny budget, and its errors."""

from __future__ import annotations

import json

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
