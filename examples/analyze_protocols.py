"""Train the models of the protocol analysis and regenerate its tables and plots (issue 17, points 1, 2 and 4).

    python examples/analyze_protocols.py --train        # train the missing models (one at a time, 1 torch thread)
    python examples/analyze_protocols.py                # sweep + protocol reports -> examples/results/analysis/
    python examples/analyze_protocols.py --stage sweep  # only the robustness sweep (sweep.md, sweep.png)

Every model uses the fastest hidden-goal configuration of the README ("Time to solve"): a GRU actor, 64 worlds,
learning rate 2e-3 and the original code's decay 1/sqrt(1 + 5e-5 · episodes), on 10×10 hidden goal, seed 0.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "analysis"
CLEAN = "commgrid/HiddenGoalComm-v0"
NOISY = "commgrid/HiddenGoalNoisyComm-v0"  # BitFlip(0.1, 0.05), the paper's

# name: (env id, estimator, message length, levels, env-steps of training)
MODELS = {
    "dither": (CLEAN, "dither", 10, 16, 3_000_000),
    "noisy_dither": (NOISY, "noisy_dither", 10, 16, 6_000_000),
    "real": (CLEAN, "real", 10, 16, 2_000_000),
    "none": (CLEAN, "none", 10, 16, 500_000),
    "reinforce": (CLEAN, "reinforce", 10, 16, 2_000_000),
    # figure 7: every message length × levels at one shorter budget
    "fig7_10x16": (CLEAN, "dither", 10, 16, 1_000_000),
    "fig7_10x8": (CLEAN, "dither", 10, 8, 1_000_000),
    "fig7_10x4": (CLEAN, "dither", 10, 4, 1_000_000),
    "fig7_10x2": (CLEAN, "dither", 10, 2, 1_000_000),
    "fig7_5x2": (CLEAN, "dither", 5, 2, 1_000_000),
    "fig7_2x2": (CLEAN, "dither", 2, 2, 1_000_000),
}
FIGURE7 = {"10×16 (the 3M-step figure-5 model)": "dither",
           "10×16": "fig7_10x16", "10×8": "fig7_10x8", "10×4": "fig7_10x4", "10×2": "fig7_10x2",
           "5×2": "fig7_5x2", "2×2": "fig7_2x2"}


def train(name: str, seed: int = 0) -> Path:
    """Train model ``name`` of :data:`MODELS` and save it as ``results/analysis/<name>.pt``."""
    from baselines import DiffComm

    env_id, estimator, length, levels, timesteps = MODELS[name]
    # reinforce credits a message one step later and drops the last step of each rollout: longer rollouts for it
    model = DiffComm(env_id, estimator=estimator, message_length=length, levels=levels, n_envs=64,
                     n_steps=32 if estimator == "reinforce" else 8, learning_rate=2e-3, lr_decay=5e-5, recurrent=True,
                     seed=seed)
    start = time.perf_counter()
    model.learn(timesteps)
    path = RESULTS / f"{name}.pt"
    model.save(path)  # atomic
    stats = model.episode_statistics()
    print(f"{name}: {model.num_timesteps:,} env-steps, {model.num_episodes:,} episodes in "
          f"{time.perf_counter() - start:.0f} s; last 100 training episodes {stats['rollout/ep_len_mean']:.2f} steps",
          flush=True)
    return path


def convert_legacy(path: Path) -> bool:
    """Rewrite a model saved by ``torch.save`` (before checkpoints) as a checkpoint; True if it was one."""
    import torch

    from baselines import DiffComm
    from baselines.checkpoint import CheckpointError, load_checkpoint

    try:
        load_checkpoint(path)
        return False
    except CheckpointError:
        pass
    legacy = torch.load(path, weights_only=True)
    config = dict(legacy["config"])
    env_id = config.pop("env_id")
    model = DiffComm(env_id, **config)
    model.actor.load_state_dict(legacy["actor"])
    model.critic.load_state_dict(legacy["critic"])
    model.num_timesteps, model.num_episodes = legacy["num_timesteps"], legacy.get("num_episodes", 0)
    model.save(path)
    return True


SWEEP = [None, 0.05, 0.1, 0.2, 0.3]  # symmetric flip probabilities (None: noise-free)
SWEEP_MODELS = {"dither": "dither (trained noise-free)", "noisy_dither": "noisy_dither (trained on BitFlip(0.1, 0.05))",
                "real": "real (analog link: bit noise does not apply)", "reinforce": "reinforce (RCL, noise-free)"}
# (the no-communication model sends nothing, so every channel gives its protocols.md length)
REPORT_MODELS = {"dither": CLEAN, "noisy_dither": NOISY, "real": CLEAN, "reinforce": CLEAN, "none": CLEAN}
EVAL_SEED = 12345


def _load(name: str):
    from baselines.experiment import load_model

    path = RESULTS / f"{name}.pt"
    return load_model(path) if path.exists() else None


def _write(path: Path, text: str) -> None:
    from commgrid._io import atomic_write_text

    atomic_write_text(path, text)
    print(f"wrote {path}")


def _swept(name: str, model, noises, episodes: int, force: bool):
    """The model's sweep, from ``sweep_<name>.json`` when it was already run with as many episodes."""
    import json

    import numpy as np

    from baselines.evaluation import EvaluationResult, SweepPoint, noise_sweep

    cache = RESULTS / f"sweep_{name}.json"
    if cache.exists() and not force:
        saved = json.loads(cache.read_text())
        if saved["episodes"] == episodes and len(saved["points"]) == len(noises):
            return [SweepPoint(noise, EvaluationResult(np.array(p["lengths"]), np.array(p["rewards"]),
                                                       np.array(p["successes"], dtype=bool)))
                    for noise, p in zip(noises, saved["points"])]
    start = time.perf_counter()
    points = noise_sweep(model, CLEAN, noises, n_episodes=episodes, seed=EVAL_SEED,
                         message_bits=model.env.message_bits)
    print(f"{name}: swept in {time.perf_counter() - start:.0f} s", flush=True)
    _write(cache, json.dumps({"episodes": episodes, "points": [
        {"channel": p.label, "lengths": p.result.lengths.tolist(), "rewards": p.result.rewards.tolist(),
         "successes": p.result.successes.tolist()} for p in points]}) + "\n")
    return points


def sweep(episodes: int, force: bool = False) -> None:
    """Every model of :data:`SWEEP_MODELS` over the symmetric flips and the paper's asymmetric channel."""
    from baselines.evaluation import plot_sweep
    from commgrid.oracle import simulate_oracle
    from wrappers import BitFlip

    noises = [None if p is None else BitFlip(p) for p in SWEEP] + [BitFlip(0.1, 0.05)]
    header = ["model"] + ["noise-free" if p is None else f"p = {p:g}" for p in SWEEP] + ["BitFlip(0.1, 0.05)"]
    rows, curves = [], {}
    for name, label in SWEEP_MODELS.items():
        model = _load(name)
        if model is None:
            print(f"{name}: no model, skipped")
            continue
        points = _swept(name, model, noises, episodes, force)
        curves[label] = points[: len(SWEEP)]
        rows.append([label] + [f"{p.result.mean_length:.1f} ± {p.result.se_length:.1f} ({p.result.success_rate:.0%})"
                               for p in points])
    table = "\n".join(["| " + " | ".join(header) + " |", "|---" + "|---:" * (len(header) - 1) + "|"]
                      + ["| " + " | ".join(row) + " |" for row in rows])
    _write(RESULTS / "sweep.md", f"Mean episode length ± standard error (success) over {episodes} episodes, "
                                 f"seed {EVAL_SEED}, 10×10 hidden goal\n\n{table}\n")
    oracle = float(simulate_oracle(10, 2, episodes=2000, seed=0).mean())
    plot_sweep(curves, RESULTS / "sweep.png", title="10×10 hidden goal: trained on one channel, evaluated on others",
               oracle_length=oracle)
    print(table)


def _estimate(entry: dict) -> str:
    return f"{entry['value']:.2f} ± {entry['se']:.2f}"


def _report_row(label: str, report: dict) -> str:
    """A table row from a report's ``as_dict()`` (plus ``mean_length``)."""
    mi, h = report["mutual_information_bits"], report["message_entropy_bits"]
    available = report["bits_available"]
    finite = 0 < available < float("inf")
    received = mi.get("decoder_received")
    return (f"| {label} | {report['mean_length']:.1f} | {'∞' if available == float('inf') else f'{available:g}'} | "
            f"{_estimate(h['per_message'])} | {sum(e['value'] for e in h['per_element']):.1f} | "
            f"{_estimate(mi['decoder'])} | {'–' if received is None else _estimate(received)} | "
            f"{_estimate(mi['message_plugin'])} | {_estimate(report['bits_used'])} | "
            f"{format(report['fraction_used'], '.0%') if finite else '–'} |")


REPORT_HEADER = ("| model | mean length | bits available | H(message) | Σ H(element) | I(goal; message) decoder | "
                 "I(goal; received) decoder | I(goal; message) plug-in | bits used | used / available |\n"
                 "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")


def _reported(name: str, env_id: str, episodes: int, force: bool) -> dict | None:
    """The model's protocol report as plain values, from ``report_<name>.json`` when it was already run."""
    import json

    from baselines import evaluate
    from baselines.analysis import plot_protocol_report, protocol_report

    cache = RESULTS / f"report_{name}.json"
    if cache.exists() and not force:
        saved = json.loads(cache.read_text())
        if saved["episodes_requested"] == episodes:
            return saved
    model = _load(name)
    if model is None:
        print(f"{name}: no model, skipped")
        return None
    start = time.perf_counter()
    bits = model.env.message_bits
    report = protocol_report(model, env_id, n_episodes=episodes, seed=EVAL_SEED, message_bits=bits)
    length = evaluate(model, env_id, n_episodes=episodes, seed=EVAL_SEED, message_bits=bits).mean_length
    print(f"{name}: reported in {time.perf_counter() - start:.0f} s\n{report.format()}", flush=True)
    plot_protocol_report(report, RESULTS / f"protocol_{name}.png", title=f"{name} on {env_id}")
    saved = {"env_id": env_id, "episodes_requested": episodes, "mean_length": length, **report.as_dict()}
    _write(cache, json.dumps(saved, indent=1) + "\n")
    return saved


def reports(episodes: int, figure7_episodes: int, force: bool = False) -> None:
    """Protocol reports of the figure-5 models and of figure 7's message length × levels."""
    for title, models, count in (
        ("protocols", {name: (name, env) for name, env in REPORT_MODELS.items()}, episodes),
        ("figure7", {label: (name, CLEAN) for label, name in FIGURE7.items()}, figure7_episodes),
    ):
        rows = []
        for label, (name, env_id) in models.items():
            report = _reported(name, env_id, count, force)
            if report is not None:
                rows.append(_report_row(label, report))
        _write(RESULTS / f"{title}.md", f"10×10 hidden goal, {count} episodes, seed {EVAL_SEED}; bits, ± standard "
                                        f"error over episodes\n\n{REPORT_HEADER}\n" + "\n".join(rows) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--train", nargs="*", metavar="NAME",
                        help="train these models (none named: every missing one), then stop")
    parser.add_argument("--stage", default="all", choices=("all", "sweep", "reports"), help="what to regenerate")
    parser.add_argument("--episodes", type=int, default=500, help="evaluation episodes per model and channel")
    parser.add_argument("--report-episodes", type=int, default=1000,
                        help="episodes recorded per protocol report (the decoder wants ~10 per goal cell per half)")
    parser.add_argument("--figure7-episodes", type=int, default=1000, help="episodes per figure-7 protocol report")
    parser.add_argument("--force", action="store_true", help="re-run sweeps and reports saved as JSON")
    parser.add_argument("--convert", action="store_true", help="rewrite models saved by torch.save as checkpoints")
    args = parser.parse_args()
    if args.convert:
        for path in sorted(RESULTS.glob("*.pt")):
            print(f"{path.name}: {'converted' if convert_legacy(path) else 'already a checkpoint'}")
        return
    if args.train is not None:
        RESULTS.mkdir(parents=True, exist_ok=True)
        for name in args.train or [name for name in MODELS if not (RESULTS / f"{name}.pt").exists()]:
            train(name)
        return
    if args.stage in ("all", "sweep"):
        sweep(args.episodes, args.force)
    if args.stage in ("all", "reports"):
        reports(args.report_episodes, args.figure7_episodes, args.force)


if __name__ == "__main__":
    main()
