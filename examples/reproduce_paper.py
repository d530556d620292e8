"""Reproduce the paper's figures 5–7 at the paper's budgets: learning curves over seeds, plots, results tables.

    python examples/reproduce_paper.py --figures 5 7 6               # every run, in this order (resumable)
    python examples/reproduce_paper.py --figures 5 --only RCL         # the curves whose label contains "RCL"
    python examples/reproduce_paper.py --figures 5 --episodes 20000 --seeds 0 --out /tmp/quick   # a quick look
    python examples/reproduce_paper.py --figures 5 6 7 --report-only  # redraw figures and tables from what exists

Budgets are in training episodes, as the paper's x-axes: 2.5·10⁵ (figure 5), 3·10⁵ (figure 6), 4·10⁵ (figure 7),
3 seeds each. An RCL run whose curve is flat over its last 5·10⁴ episodes stops at 10⁵ episodes (issue 12.2); its
summary and the table say so. RCL is DiffComm's ``reinforce`` estimator: the same actor-critic and optimiser as the
differentiable curves, the message 40 Bernoulli bits trained by REINFORCE with the receiver's advantage.

Every run lives in ``<out>/fig<N>/<method>/seed<k>/``: ``curve.csv`` (the curve so far), ``checkpoint.json`` and
``model-<steps>.pt`` (written every ``--checkpoint-minutes`` of training, atomically) and, when it is done,
``summary.json``. A killed run resumes from its last checkpoint; a run counts as done only when its summary records
this configuration's hash and budget, so changing either retrains it. Several processes may work on the same figures
at once: a run being trained holds a lock on its folder and the others skip it. A worker whose parent has died
writes nothing more. The figure is ``<out>/fig<N>.png`` and the table ``<out>/fig<N>.md``; runs still in progress
appear in both, marked as partial.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import json
import multiprocessing
import os
import signal
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.cli import parse_script_args
from baselines.experiment import Experiment, ParentGone, Run, StopWhenFlat, read_curve
from baselines.plotting import plot_curves
from commgrid._io import atomic_write_text
from commgrid.oracle import simulate_oracle
from commgrid.reference import search_reference


@dataclass
class Args:
    figures: list[int] = field(default_factory=lambda: [5])
    """figures to reproduce, in this order: 5 (path-finding), 6 (search), 7 (message length × levels)"""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    """seeds per curve"""
    episodes: int = 0
    """training episodes per run (0: the paper's budget of each figure)"""
    workers: int = 1
    """runs trained at once by this process (one torch thread each)"""
    out: str = "examples/results"
    """results folder"""
    eval_episodes: int = 500
    """episodes of each run's final decentralised evaluation"""
    only: list[str] = field(default_factory=list)
    """train only the curves whose label contains one of these words"""
    checkpoint_minutes: float = 3.0
    """training minutes between checkpoints"""
    report_only: bool = False
    """train nothing: redraw the figures and tables from the runs on disk"""


PAPER_EPISODES = {5: 250_000, 6: 300_000, 7: 400_000}
"""The paper's x-axes: training episodes per run."""

PATH = "commgrid/HiddenGoal{}-v0"
SEARCH = "commgrid/CoordinatedSearch{}-v0"

# chosen by measurement (README "Choosing the figure runs' configuration"): path-finding solves fastest with a GRU
# actor, 64 worlds, lr 2e-3 and the original code's decay; search gets rollouts long enough to carry memory and talk
PATH_CONFIG = {"n_envs": 64, "n_steps": 8, "recurrent": True, "learning_rate": 2e-3, "lr_decay": 5e-5}
SEARCH_CONFIG = {"n_envs": 128, "n_steps": 32, "recurrent": True, "learning_rate": 2e-3, "lr_decay": 5e-5}
RCL_STOP = StopWhenFlat(min_episodes=100_000, window=50_000)


@dataclass(frozen=True)
class Method:
    """One curve of a figure: a DiffComm estimator on an env, with its channel."""

    label: str
    estimator: str
    env_id: str
    noise: str = "paper"
    message_length: int = 10
    levels: int = 16

    @property
    def slug(self) -> str:
        text = "".join(c if c.isalnum() else "-" for c in self.label.lower())
        while "--" in text:
            text = text.replace("--", "-")
        return text.strip("-")

    @property
    def is_rcl(self) -> bool:
        return self.estimator == "reinforce"


def figure_methods(figure: int) -> list[Method]:
    """The curves of a figure, labelled as in the paper, fastest first (the order they are trained in)."""
    if figure == 5:
        return [
            Method("diff discrete, noise-free (ours)", "dither", PATH.format("Comm")),
            Method("diff discrete, noisy (ours)", "noisy_dither", PATH.format("NoisyComm")),
            Method("real-valued message", "real", PATH.format("Comm")),
            Method("RCL, noise-free", "reinforce", PATH.format("Comm")),
            Method("RCL, noisy", "reinforce", PATH.format("NoisyComm")),
        ]
    if figure == 6:
        return [
            Method("diff discrete, noise-free (ours)", "dither", SEARCH.format("Comm")),
            Method("no comms", "none", SEARCH.format("Comm")),
            Method("real-valued message", "real", SEARCH.format("Comm")),
            Method("diff discrete, noisy 0.02/0.01 (ours, paper text)", "noisy_dither", SEARCH.format("NoisyComm"),
                   "bitflip:0.02,0.01"),
            Method("diff discrete, noisy 0.1/0.05 (ours, original code)", "noisy_dither", SEARCH.format("NoisyComm"),
                   "bitflip:0.1,0.05"),
            Method("RCL, noise-free", "reinforce", SEARCH.format("Comm")),
            Method("RCL, noisy 0.02/0.01", "reinforce", SEARCH.format("NoisyComm"), "bitflip:0.02,0.01"),
        ]
    if figure == 7:
        shapes = [(10, 16), (10, 8), (10, 4), (10, 2), (5, 2), (2, 2)]
        return [Method(f"length {length}, {levels} intervals", "dither", PATH.format("Comm"), "paper", length, levels)
                for length, levels in shapes] + [Method("length 10, real-valued", "real", PATH.format("Comm"))]
    raise ValueError(f"figure must be 5, 6 or 7, got {figure!r}")


def experiment_for(figure: int, method: Method, seed: int, episodes: int) -> Experiment:
    """The experiment of one (figure, curve, seed) at a budget of ``episodes``."""
    return Experiment("diffcomm", method.env_id, estimator=method.estimator, message_length=method.message_length,
                      levels=method.levels, noise=method.noise, episodes=episodes, seed=seed, curve_points=100,
                      model_kwargs=dict(SEARCH_CONFIG if figure == 6 else PATH_CONFIG),
                      stop_when_flat=RCL_STOP if method.is_rcl else None)


def curve_folder(args: Args, figure: int, method: Method) -> Path:
    return Path(args.out) / f"fig{figure}" / method.slug


def run_folder(args: Args, figure: int, method: Method, seed: int) -> Path:
    return curve_folder(args, figure, method) / f"seed{seed}"


def budget(args: Args, figure: int) -> int:
    return args.episodes or PAPER_EPISODES[figure]


# ---------------------------------------------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------------------------------------------
@contextlib.contextmanager
def folder_lock(folder: Path) -> Iterator[bool]:
    """Hold an exclusive lock on ``folder`` (yields False when another process holds it); released on exit or
    death."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def die_with_parent() -> None:
    """Ask Linux to SIGTERM this process when its parent dies (prctl PR_SET_PDEATHSIG); elsewhere a no-op."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)


def run_one(job: tuple[Args, int, Method, int, int]) -> str:
    """Train (or resume) and evaluate one (figure, curve, seed); returns a one-line report."""
    args, figure, method, seed, parent = job
    if parent != os.getpid():  # a pool worker: stop with the parent, and never write once it is gone
        die_with_parent()
    folder = run_folder(args, figure, method, seed)
    experiment = experiment_for(figure, method, seed, budget(args, figure))
    run = Run(experiment, folder, eval_episodes=args.eval_episodes, checkpoint_seconds=60 * args.checkpoint_minutes,
              alive=lambda: os.getppid() == parent or os.getpid() == parent,
              extra={"label": method.label, "figure": figure, "paper_episodes": PAPER_EPISODES[figure]})
    name = f"fig{figure} {method.label} seed {seed}"
    if run.finished:
        return f"kept     {name}"
    with folder_lock(folder) as locked:
        if not locked:
            return f"skipped  {name} (another process is training it)"
        try:
            what, summary = run.execute()
        except ParentGone:
            return f"stopped  {name}: the parent process died"
        except Exception as error:  # one broken run must not stop the queue
            return f"FAILED   {name}: {type(error).__name__}: {error}"
    early = f", stopped early: {summary['stopped_early']}" if summary["stopped_early"] else ""
    return (f"{what:<8} {name}: length {summary['mean_length']:.1f}, success {summary['success_rate']:.0%} after "
            f"{summary['episodes_trained']:,} episodes in {summary['train_seconds'] / 60:.1f} min{early}")


def train(args: Args) -> None:
    jobs = [(args, figure, method, seed, os.getpid()) for figure in args.figures for method in figure_methods(figure)
            if not args.only or any(word in method.label for word in args.only) for seed in args.seeds]
    print(f"{len(jobs)} runs, {args.workers} at a time, budgets "
          + ", ".join(f"figure {f}: {budget(args, f):,} episodes" for f in args.figures), flush=True)
    if args.workers == 1:
        for job in jobs:
            print(run_one(job), flush=True)
        return
    with multiprocessing.get_context("fork").Pool(args.workers, maxtasksperchild=1) as pool:
        for report in pool.imap(run_one, jobs):
            print(report, flush=True)


# ---------------------------------------------------------------------------------------------------------------
# figures and tables from what exists
# ---------------------------------------------------------------------------------------------------------------
@dataclass
class RunRecord:
    """One run on disk: its summary if finished with this configuration, else its progress so far."""

    folder: Path
    summary: dict | None
    curve: Path | None
    last: dict | None  # the last curve row of an unfinished run
    cpu_seconds: float = 0.0  # training CPU time so far

    @property
    def cpu_minutes(self) -> float:
        return self.cpu_seconds / 60

    @property
    def finished(self) -> bool:
        return self.summary is not None


def collect(args: Args, figure: int, method: Method) -> list[RunRecord]:
    """The runs of one curve on disk that have at least a curve: every seed of ``args.seeds`` and every other seed
    folder there, so that a process training some seeds still reports them all."""
    records = []
    folders = curve_folder(args, figure, method).glob("seed*")
    on_disk = {int(path.name[4:]) for path in folders if path.name[4:].isdigit()}
    for seed in sorted(set(args.seeds) | on_disk):
        folder = run_folder(args, figure, method, seed)
        run = Run(experiment_for(figure, method, seed, budget(args, figure)), folder)
        summary = run.finished_summary()
        progress = _read_json(run.checkpoint_path)
        current = progress is not None and progress.get("config_hash") == run.experiment.config_hash()
        if summary is None and not current:
            continue
        curve = folder / "curve.csv"
        last = progress["state"]["curve"][-1] if summary is None and progress["state"]["curve"] else None
        if summary is None and last is None:
            continue
        state = summary if summary is not None else progress["state"]
        cpu = state.get("train_cpu_seconds") or state.get("train_seconds", 0.0)
        records.append(RunRecord(folder, summary, curve if curve.exists() else None, last, float(cpu)))
    return records


def _read_json(path: Path) -> dict | None:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def spread(values: list[float], digits: int = 1) -> str:
    """``mean ± std`` over seeds (just the value for one seed)."""
    array = np.asarray(values, dtype=float)
    if len(array) == 1:
        return f"{array[0]:.{digits}f}"
    return f"{array.mean():.{digits}f} ± {array.std():.{digits}f}"


def reference_levels(figure: int) -> dict[str, float]:
    """The dashed lines of a figure: the shortest-path oracle (path-finding) or the hand-coded searchers."""
    if figure == 6:
        levels = search_reference(episodes=10_000, seed=0)
        return {"hand-coded search, split and tell (perfect messages)": levels["split"].mean,
                "hand-coded search, sweeping alone (no messages)": levels["sweep"].mean}
    return {"oracle (shortest paths, centralised)": float(simulate_oracle(10, 2, episodes=10_000, seed=0).mean())}


TABLE_HEAD = ("| method | seeds | mean episode length | mean team reward | success | episodes trained | "
              "the paper's episodes | training (CPU-min) |\n|---|---|---|---|---|---|---|---|")


def table_rows(figure: int, method: Method, records: list[RunRecord]) -> list[str]:
    """One row for the finished seeds (final evaluations) and one for the seeds in progress (training curve)."""
    rows, paper = [], f"{PAPER_EPISODES[figure]:,}"
    finished = [r.summary for r in records if r.finished]
    if finished:
        early = sum(bool(s["stopped_early"]) for s in finished)
        note = f" (stopped early, flat: {early} of {len(finished)})" if early else ""
        episodes = np.mean([s["episodes_trained"] for s in finished])
        rows.append(f"| {method.label} | {len(finished)} | {spread([s['mean_length'] for s in finished])} | "
                    f"{spread([s['mean_reward'] for s in finished])} | "
                    f"{np.mean([s['success_rate'] for s in finished]):.0%} | {episodes:,.0f}{note} | {paper} | "
                    f"{np.mean([r.cpu_minutes for r in records if r.finished]):.1f} |")
    partial = [r.last for r in records if not r.finished]
    if partial:
        rows.append(f"| {method.label} — *in progress* | {len(partial)} | "
                    f"*{spread([p['ep_len_mean'] for p in partial])}* (training) | "
                    f"*{spread([p['ep_rew_mean'] for p in partial])}* | "
                    f"*{np.mean([p['success_rate'] for p in partial]):.0%}* | "
                    f"{np.mean([p['episodes'] for p in partial]):,.0f} so far | {paper} | "
                    f"{np.mean([r.cpu_minutes for r in records if not r.finished]):.1f} so far |")
    return rows


def report(args: Args, figure: int) -> tuple[Path, Path]:
    """Draw ``fig<N>.png`` and write ``fig<N>.md`` from the runs on disk; returns their paths."""
    methods = figure_methods(figure)
    references = reference_levels(figure)
    lines = [TABLE_HEAD]
    groups: dict[str, list[Path]] = {}
    for method in methods:
        records = collect(args, figure, method)
        lines += table_rows(figure, method, records)
        curves = [r.curve for r in records if r.curve is not None and _has_points(r.curve)]
        if curves:
            in_progress = sum(not r.finished for r in records if r.curve is not None)
            runs = f"{len(curves)} {'run' if len(curves) == 1 else 'runs'}"
            label = f"{method.label} ({runs}" + (f", {in_progress} in progress: partial)" if in_progress else ")")
            groups[label] = curves
    for name, value in references.items():
        lines.append(f"| {name} | – | {value:.2f} | – | 100% | – | – | – |")
    lines.append("")
    lines.append("Finished runs: final decentralised evaluation on fresh episodes (mean ± std over seeds). Runs in "
                 "progress (*italic*): the mean of their last 100 training episodes so far.")
    table = Path(args.out) / f"fig{figure}.md"
    table.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(table, "\n".join(lines) + "\n")
    titles = {5: "Hidden-goal path-finding", 6: "Coordinated search", 7: "Message length × quantisation levels"}
    note = "" if groups else ", no runs yet"
    figure_path = plot_curves(groups, Path(args.out) / f"fig{figure}.png", references=references, count_runs=False,
                              title=f"{titles[figure]} ({budget(args, figure):,} episodes per run{note})")
    return figure_path, table


def _has_points(path: Path) -> bool:
    try:
        return len(read_curve(path)["episodes"]) > 0
    except (OSError, ValueError):
        return False


def main(args: Args) -> None:
    if not args.report_only:
        train(args)
    for figure in args.figures:
        figure_path, table = report(args, figure)
        print(f"figure {figure}: wrote {table} and {figure_path}", flush=True)


if __name__ == "__main__":
    main(parse_script_args(Args, __doc__.split("\n\n")[0], sys.argv[1:]))
