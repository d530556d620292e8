"""examples/reproduce_paper.py: its runs resume and are kept, and its tables show finished and partial runs."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from baselines.experiment import Interrupted, Run

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "reproduce_paper.py"


@pytest.fixture
def script(monkeypatch):
    spec = importlib.util.spec_from_file_location("reproduce_paper", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "reproduce_paper", module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    monkeypatch.setattr(module, "PATH_CONFIG", {"n_envs": 4, "n_steps": 4, "network": "tiny"})
    return module


def test_a_figure_trains_keeps_and_reports(script, tmp_path, capsys):
    args = script.Args(figures=[5], seeds=[0, 1], episodes=12, out=str(tmp_path), eval_episodes=4,
                       only=["noise-free (ours)"])
    script.main(args)
    out = capsys.readouterr().out
    assert out.count("trained  fig5 diff discrete, noise-free (ours)") == 2
    summary = json.loads((tmp_path / "fig5" / "diff-discrete-noise-free-ours" / "seed0" / "summary.json").read_text())
    assert summary["paper_episodes"] == 250_000 and summary["budget"] == {"episodes": 12}
    assert summary["episodes_trained"] >= 12 and summary["channel"]["noise"] is None

    # a third seed interrupted half way shows as in progress beside the two finished ones
    method = script.figure_methods(5)[0]
    partial = Run(script.experiment_for(5, method, 2, 12), script.run_folder(args, 5, method, 2), eval_episodes=4)
    polls = iter(range(10_000))
    with pytest.raises(Interrupted):
        partial.execute(should_stop=lambda: next(polls) >= 100)
    args.seeds = [0, 1, 2]
    script.main(script.Args(**{**vars(args), "report_only": True}))
    table = (tmp_path / "fig5.md").read_text()
    assert "| diff discrete, noise-free (ours) | 2 |" in table and "| 250,000 |" in table
    assert "noise-free (ours) — *in progress* | 1 |" in table and "oracle" in table
    assert (tmp_path / "fig5.png").stat().st_size > 10_000

    script.main(script.Args(**{**vars(args), "seeds": [0]}))
    assert "kept     fig5 diff discrete, noise-free (ours) seed 0" in capsys.readouterr().out
    # a process that trained one seed still reports every seed on disk
    assert (tmp_path / "fig5.md").read_text() == table


def test_figure_methods_follow_the_paper(script):
    labels = {figure: [m.label for m in script.figure_methods(figure)] for figure in (5, 6, 7)}
    assert sum("RCL" in label for label in labels[5]) == 2 and len(labels[7]) == 7
    assert any("0.02/0.01" in label for label in labels[6]) and any("0.1/0.05" in label for label in labels[6])
    assert all(m.estimator == "reinforce" for m in script.figure_methods(6) if "RCL" in m.label)
    rcl = script.experiment_for(5, script.figure_methods(5)[3], 0, 1000)
    assert rcl.stop_when_flat is not None and rcl.estimator == "reinforce"
    with pytest.raises(ValueError, match="figure"):
        script.figure_methods(8)
