"""The ``commgrid`` command: train, evaluate (over one channel or a sweep), analyze, plot, render and benchmark.

    commgrid train                                   # the paper's method on 10×10 hidden-goal, 2M env-steps
    commgrid train --estimator noisy_dither --env commgrid/HiddenGoalNoisyComm-v0 --size 5 --timesteps 300000
    commgrid evaluate runs/dither/model.pt --episodes 200
    commgrid evaluate runs/dither/model.pt --sweep bitflip:0,0.05,0.1,0.2,0.3
    commgrid analyze runs/dither/model.pt --episodes 1000
    commgrid plot runs/*/curve.csv --out curves.png
    commgrid gif runs/dither/model.pt --out episode.gif
    commgrid bench
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import dataclasses
import functools
import inspect
import itertools
import json
import re
import signal
import sys
import tempfile
import textwrap
import threading
import time
import typing
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

import commgrid
from commgrid._io import atomic_write_text

if typing.TYPE_CHECKING:
    from baselines.experiment import Run

T = TypeVar("T")


def _positive_int(text: str) -> int:
    try:
        value = int(float(text)) if "e" in text.lower() else int(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from error
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from error
    if not 0.0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return value


def _env_kwargs(args: argparse.Namespace) -> dict:
    kwargs = {}
    for name in ("size", "num_agents", "max_cycles", "sensor_range"):
        value = getattr(args, name, None)
        if value is not None:
            kwargs[name] = value
    return kwargs


# ---------------------------------------------------------------------------------------------------------------
# train / evaluate
# ---------------------------------------------------------------------------------------------------------------
RUN_FILES = ("summary.json", "checkpoint.json", "curve.csv", "model.pt", "model.zip")


def _used(log_dir: Path) -> bool:
    """Whether ``log_dir`` holds (part of) a run."""
    return any((log_dir / name).exists() for name in RUN_FILES) or any(log_dir.glob("model-*.*"))


def _prepare_log_dir(log_dir: Path, overwrite: bool) -> None:
    """Refuse a used log dir unless ``overwrite`` (then clear the old run's files first), and check it is writable
    before any training starts."""
    if log_dir.exists() and not log_dir.is_dir():
        raise ValueError(f"--log-dir {log_dir} is a file, not a folder")
    if log_dir.is_dir() and _used(log_dir):
        if not overwrite:
            raise ValueError(f"{log_dir} already holds a run; pass --resume {log_dir} to continue it, --overwrite to "
                             "replace it, or another --log-dir")
        for path in [log_dir / name for name in RUN_FILES] + list(log_dir.glob("model-*.*")):
            path.unlink(missing_ok=True)
    _check_writable(log_dir)


def _check_writable(log_dir: Path) -> None:
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=log_dir, prefix=".write-test-"):
            pass
    except OSError as error:
        raise ValueError(f"--log-dir {log_dir} is not writable ({error.strerror or error})") from None


def _check_method_estimator(method: str, estimator: str | None) -> str:
    if method == "rcl":
        if estimator not in (None, "none"):
            raise ValueError(f"--method rcl sends its bits as actions and takes no --estimator {estimator} (only "
                             "'none', the no-communication baseline); the paper's RCL in the differentiable trainer "
                             "is --method diffcomm --estimator reinforce")
        return estimator or "rcl"
    return estimator or "dither"


def _new_run(args: argparse.Namespace) -> Run:
    from baselines.experiment import Experiment, Run

    estimator = _check_method_estimator(args.method, args.estimator)
    model_kwargs = {"n_envs": args.n_envs}
    if args.method == "diffcomm":
        model_kwargs.update(network=args.network, learning_rate=args.learning_rate, n_steps=args.n_steps,
                            lr_decay=args.lr_decay, recurrent=args.recurrent)
    else:
        model_kwargs.update(algo=args.algo)
    experiment = Experiment(args.method, args.env, estimator=estimator, message_length=args.message_length,
                            levels=args.levels, noise=args.noise, env_kwargs=_env_kwargs(args),
                            timesteps=args.timesteps, episodes=args.episodes, seed=args.seed,
                            curve_points=args.curve_points, model_kwargs=model_kwargs)
    log_dir = Path(args.log_dir)
    _prepare_log_dir(log_dir, args.overwrite)
    return Run(experiment, log_dir, eval_episodes=args.eval_episodes, extra={"method": args.method,
                                                                               "estimator": estimator})


def _resumed_run(log_dir: Path) -> Run:
    from baselines.experiment import Experiment, Run

    record_path = log_dir / "checkpoint.json"
    try:
        record = json.loads(record_path.read_text())
        experiment = Experiment.from_config(record["config"], record["budget"])
    except FileNotFoundError:
        raise ValueError(f"{log_dir} holds no checkpoint to resume (no checkpoint.json)") from None
    except (ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{record_path}: not a checkpoint record this version can read ({error})") from None
    _check_writable(log_dir)
    extra = {key: record[key] for key in ("method", "estimator") if key in record}
    return Run(experiment, log_dir, eval_episodes=int(record.get("eval_episodes", 200)),
               extra={**extra, "eval_episodes": int(record.get("eval_episodes", 200))})


@contextlib.contextmanager
def _ctrl_c_stops() -> Iterator[threading.Event]:
    """Turn the first Ctrl-C into a request to stop between two updates (a second one interrupts at once)."""
    asked = threading.Event()

    def handler(signum: int, frame: Any) -> None:
        if asked.is_set():
            raise KeyboardInterrupt
        asked.set()
        print("\ncommgrid train: stopping after this update and saving a checkpoint (Ctrl-C again to abort)",
              file=sys.stderr, flush=True)

    previous = signal.signal(signal.SIGINT, handler) if threading.current_thread() is threading.main_thread() else None
    try:
        yield asked
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def cmd_train(args: argparse.Namespace) -> int:
    from baselines.experiment import Interrupted, model_suffix

    if args.resume:
        run = _resumed_run(Path(args.resume))
        if run.finished:
            print(f"{args.resume} is already finished; its summary is {run.summary_path}")
            return 0
    else:
        run = _new_run(args)
        run.extra["eval_episodes"] = args.eval_episodes
    log_dir, experiment = run.folder, run.experiment
    with _ctrl_c_stops() as asked:
        try:
            what, summary = run.execute(progress_bar=not args.no_progress, should_stop=asked.is_set)
        except Interrupted:
            print(f"interrupted after {run.experiment.env_steps:,} env-steps; checkpoint and a summary marked "
                  f"interrupted in {log_dir}/; continue with: commgrid train --resume {log_dir}")
            return 130
    model_path = log_dir / f"model{model_suffix(experiment.model)}"
    experiment.model.save(model_path)
    summary["model"] = str(model_path)
    atomic_write_text(run.summary_path, json.dumps(summary, indent=2) + "\n")
    print(f"{what} {experiment.method}[{experiment.estimator}] on {experiment.env_id}: "
          f"{summary['env_steps_trained']:,} env-steps ({summary['episodes_trained']:,} episodes) in "
          f"{summary['train_seconds']:.0f} s of training")
    print(f"evaluation over {summary['episodes']:.0f} episodes: mean length {summary['mean_length']:.1f} "
          f"± {summary['std_length']:.1f}, team reward {summary['mean_reward']:.1f}, "
          f"success {summary['success_rate']:.0%}")
    print(f"curve, model and summary in {log_dir}/")
    return 0


def _check_model_fits(model: Any, env_id: str, kwargs: dict) -> None:
    """Raise a one-line ValueError when the env ``env_id(**kwargs)`` is not one the model can act in."""
    from baselines.experiment import model_env

    trained_id, trained = model_env(model)
    target = commgrid.make_vector(env_id, 1, **kwargs)
    source = commgrid.make_vector(trained_id, 1, **trained) if trained_id else None
    if source is None:
        return
    mine = (source.venv.single_observation_space.shape, source.num_agents, source.message_bits)
    theirs = (target.venv.single_observation_space.shape, target.num_agents, target.message_bits)
    if mine != theirs:
        raise ValueError(f"the model was trained on {trained_id} (observation {mine[0]}, {mine[1]} agents, "
                         f"{mine[2]} message bits) and cannot act in {env_id} with {theirs[0]}, {theirs[1]} agents, "
                         f"{theirs[2]} bits; evaluate it on its own env or with matching --size/--num-agents")


def load_model_and_env(args: argparse.Namespace) -> tuple[Any, str, dict[str, Any]]:
    """Load ``args.model`` and resolve its env id and arguments from the file and the command's env options."""
    from baselines.experiment import load_model, model_env, parse_noise

    model = load_model(args.model)
    env_id, kwargs = model_env(model)
    env_id = args.env or env_id
    if env_id is None:
        raise ValueError("the model does not name its env; pass --env")
    kwargs.update(_env_kwargs(args))
    if getattr(args, "noise", "paper") != "paper":
        kwargs["noise"] = parse_noise(args.noise)
    _check_model_fits(model, env_id, kwargs)
    return model, env_id, kwargs


def cmd_evaluate(args: argparse.Namespace) -> int:
    from baselines.evaluation import evaluate, run_sweep

    if args.sweep:
        return run_sweep(args)
    model, env_id, kwargs = load_model_and_env(args)
    result = evaluate(model, env_id, n_episodes=args.episodes, deterministic=args.deterministic, seed=args.seed,
                      **kwargs)
    print(json.dumps({key: round(value, 3) for key, value in result.as_dict().items()}))
    return 0


# ---------------------------------------------------------------------------------------------------------------
# plot / gif
# ---------------------------------------------------------------------------------------------------------------
def cmd_plot(args: argparse.Namespace) -> int:
    from baselines.plotting import plot_curves

    groups: dict[str, list[Path]] = {}
    for path in map(Path, args.curves):
        groups.setdefault(_curve_label(path, args.label_from), []).append(path)
    out = plot_curves(groups, args.out, x=args.x, oracle_length=args.oracle, title=args.title)
    print(f"wrote {out}")
    return 0


def _curve_label(path: Path, label_from: str) -> str:
    """A curve's label: its folder (``dir``), the folder above (``parent``), or ``auto``: the folder above only for
    ``<label>/seed<k>/curve.csv``, so only the seeds of one run are averaged; otherwise the curve's own folder path."""
    if label_from == "dir":
        return path.parent.name
    if label_from == "parent":
        return path.parent.parent.name
    if re.fullmatch(r"seed\d+", path.parent.name):
        return str(path.parent.parent)
    return str(path.parent)


def cmd_gif(args: argparse.Namespace) -> int:
    from baselines.experiment import load_model
    from baselines.plotting import record_episode
    from commgrid.rendering import write_gif

    model = load_model(args.model)
    frames = record_episode(model, seed=args.seed, max_steps=args.max_steps, deterministic=args.deterministic)
    path = write_gif(frames, args.out, fps=args.fps)
    print(f"wrote {path} ({len(frames)} frames)")
    return 0


# ---------------------------------------------------------------------------------------------------------------
# bench
# ---------------------------------------------------------------------------------------------------------------
def cmd_bench(args: argparse.Namespace) -> int:
    from baselines import DiffComm
    from wrappers import BitFlip, VectorCommChannel

    rng = np.random.default_rng(0)
    n, steps = 1024, 100
    for name in ("HiddenGoal", "CoordinatedSearch"):
        task = getattr(commgrid, name)
        for label, venv in (("batched", commgrid.GridVectorEnv(task, n)),
                            ("batched + BitFlip(0.1, 0.05)",
                             VectorCommChannel(commgrid.GridVectorEnv(task, n), 40, noise=BitFlip(0.1, 0.05)))):
            venv.reset(seed=0)
            moves = rng.integers(0, 5, (steps, n, 2))
            bits = rng.random((n, 2, 40)) < 0.5
            start = time.perf_counter()
            for t in range(steps):
                venv.step(moves[t]) if label == "batched" else venv.step(moves[t], bits)
            print(f"{name:<18} {label:<30} {steps * n / (time.perf_counter() - start):>12,.0f} env-steps/s")
    model = DiffComm("commgrid/HiddenGoalComm-v0", estimator="dither", n_envs=32, n_steps=8, seed=0)
    model.learn(2048)
    start = time.perf_counter()
    model.learn(args.train_steps)
    print(f"{'DiffComm[dither] training':<49} {args.train_steps / (time.perf_counter() - start):>12,.0f} env-steps/s")
    return 0


# ---------------------------------------------------------------------------------------------------------------
# the example scripts' arguments
# ---------------------------------------------------------------------------------------------------------------
def _field_help(cls: type) -> dict[str, str]:
    """The docstring under each field of a dataclass (a string literal right after ``name: type = default``)."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError, SyntaxError):
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    helps = {}
    for node, after in itertools.pairwise(body):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
            helps[node.target.id] = after.value.value.strip()
    return helps


def _script_int(text: str) -> int:
    """An int, written plainly or in scientific notation when integral (``2.5e5``)."""
    try:
        value = float(text) if "e" in text.lower() else int(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from error
    if isinstance(value, float) and not value.is_integer():
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}")
    return int(value)


def parse_script_args(cls: type[T], description: str | None = None, argv: list[str] | None = None) -> T:
    """Parse the command line into the dataclass ``cls``: the one argument helper of the example scripts.

    Every field becomes ``--field-name`` (underscores as dashes), typed by its annotation (``int`` also takes
    ``2.5e5``; ``bool`` gives ``--x/--no-x``; ``list[...]`` takes several values; ``X | None`` takes ``none``), with
    the field's docstring as its help and its default shown.

    Args:
        cls: a dataclass whose fields all have defaults.
        description: the ``--help`` text (e.g. the script's docstring).
        argv: the arguments (default ``sys.argv[1:]``).

    Returns:
        An instance of ``cls``.

    Example:
        >>> @dataclasses.dataclass
        ... class Options:
        ...     steps: int = 10
        ...     names: list[str] = dataclasses.field(default_factory=list)
        >>> parse_script_args(Options, argv=["--steps", "2e3", "--names", "a", "b"])
        Options(steps=2000, names=['a', 'b'])
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"cls must be a dataclass, got {cls!r}")
    parser = argparse.ArgumentParser(description=description,
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    hints, helps = typing.get_type_hints(cls), _field_help(cls)
    for spec in dataclasses.fields(cls):
        option, hint = f"--{spec.name.replace('_', '-')}", hints[spec.name]
        default = spec.default if spec.default is not dataclasses.MISSING else spec.default_factory()
        arguments = typing.get_args(hint)
        optional = type(None) in arguments
        if optional:
            hint = next(a for a in arguments if a is not type(None))
        many = typing.get_origin(hint) is list
        element = typing.get_args(hint)[0] if many else hint
        convert = _script_int if element is int else element
        if optional:
            convert = functools.partial(_none_or, convert)
        kwargs: dict[str, Any] = {"default": default, "help": helps.get(spec.name, " ")}
        if element is bool and not many:
            kwargs["action"] = argparse.BooleanOptionalAction
        else:
            kwargs.update(type=convert, nargs="*" if many else None)
        parser.add_argument(option, dest=spec.name, **kwargs)
    return cls(**vars(parser.parse_args(argv)))


def _none_or(convert: Callable[[str], Any], text: str) -> Any:
    return None if text.lower() == "none" else convert(text)


# ---------------------------------------------------------------------------------------------------------------
# parser
# ---------------------------------------------------------------------------------------------------------------
def _add_env_options(parser: argparse.ArgumentParser, default_env: str | None) -> None:
    parser.add_argument("--env", default=default_env, choices=commgrid.ALL_COMM_IDS, metavar="ID",
                        help="a comm id of commgrid.ALL_COMM_IDS, e.g. commgrid/HiddenGoalNoisyComm-v0, "
                             "commgrid/CoordinatedSearchObstaclesComm-v0 (default: %(default)s)")
    parser.add_argument("--size", type=_positive_int, help="grid size (the id's default: 10)")
    parser.add_argument("--num-agents", type=_positive_int, help="agents K (default 2)")
    parser.add_argument("--max-cycles", type=_positive_int, help="episode step limit (default 256)")
    parser.add_argument("--sensor-range", type=int, help="search task: Chebyshev visibility radius (default 1)")
    parser.add_argument("--noise", default="paper",
                        help="channel noise: paper (the id's), none, bitflip:P01[,P10], drop:P, "
                             "gilbert:PGB,PBG[,FG,FB], distance:PNEAR,PFAR,R; join with + (default: %(default)s)")


def build_parser() -> argparse.ArgumentParser:
    """The ``commgrid`` argument parser."""
    from baselines.estimators import ESTIMATOR_NAMES
    parser = argparse.ArgumentParser(prog="commgrid", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    from baselines.analysis import add_analyze_parser
    from baselines.evaluation import add_sweep_arguments

    commands = parser.add_subparsers(dest="command", required=True)

    train = commands.add_parser("train", help="train a method and evaluate it")
    _add_env_options(train, "commgrid/HiddenGoalComm-v0")
    train.add_argument("--method", default="diffcomm", choices=("diffcomm", "rcl"),
                       help="diffcomm: backpropagate through the channel (the paper's); rcl: bits as actions (SB3)")
    train.add_argument("--estimator", default=None, choices=ESTIMATOR_NAMES,  # the estimators' one registry
                       help="diffcomm message estimator (default dither; reinforce is the paper's RCL); --method rcl "
                            "takes only 'none', the no-communication baseline")
    train.add_argument("--message-length", type=_positive_int, default=10, help="message elements L (default 10)")
    train.add_argument("--levels", type=_positive_int, default=16, help="symbols per element |M| (default 16)")
    budget = train.add_mutually_exclusive_group()
    budget.add_argument("--timesteps", type=_positive_int, default=2_000_000,
                        help="training budget in env-steps (default %(default)s)")
    budget.add_argument("--episodes", type=_positive_int,
                        help="training budget in finished episodes instead of env-steps")
    train.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    train.add_argument("--n-envs", type=_positive_int, default=32, help="worlds trained in parallel (default 32)")
    train.add_argument("--n-steps", type=_positive_int, default=8, help="diffcomm rollout length (default 8)")
    train.add_argument("--learning-rate", type=float, default=1e-3, help="diffcomm actor learning rate")
    train.add_argument("--lr-decay", type=_non_negative_float, default=0.0,
                       help="diffcomm: learning rates divided by sqrt(1 + LR_DECAY * episodes); the original code "
                            "used 5e-5 (default 0: constant)")
    train.add_argument("--recurrent", action=argparse.BooleanOptionalAction, default=None,
                       help="diffcomm: GRU actor (default: only for the search task)")
    train.add_argument("--network", default="default", choices=("default", "conv", "paper", "tiny"),
                       help="diffcomm network preset")
    train.add_argument("--algo", default="ppo", choices=("ppo", "a2c"), help="rcl's SB3 algorithm")
    train.add_argument("--curve-points", type=_positive_int, default=50, help="points on the learning curve")
    train.add_argument("--eval-episodes", type=_positive_int, default=200, help="evaluation episodes at the end")
    train.add_argument("--log-dir", default="runs/latest",
                       help="where the curve, checkpoints, model and summary go; a folder holding a run is refused "
                            "unless --overwrite or --resume (default: %(default)s)")
    train.add_argument("--overwrite", action="store_true", help="replace the run already in --log-dir")
    train.add_argument("--resume", metavar="DIR",
                       help="continue the interrupted run in DIR from its last checkpoint (its own settings; the "
                            "other options are ignored)")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.set_defaults(func=cmd_train)

    evaluate = commands.add_parser("evaluate", help="evaluate a saved model")
    evaluate.add_argument("model", help="a model.pt (diffcomm) or model.zip (rcl)")
    _add_env_options(evaluate, None)
    evaluate.add_argument("--episodes", type=_positive_int, default=200, help="episodes (default 200)")
    evaluate.add_argument("--seed", type=int, default=12345, help="evaluation seed")
    evaluate.add_argument("--deterministic", action="store_true", help="greedy actions")
    add_sweep_arguments(evaluate)
    evaluate.set_defaults(func=cmd_evaluate)
    add_analyze_parser(commands)

    plot = commands.add_parser("plot", help="plot learning curves (mean ± std over runs of the same label)")
    plot.add_argument("curves", nargs="+", help="curve.csv files")
    plot.add_argument("--out", default="curves.png", help="output PNG")
    plot.add_argument("--x", default="episodes", choices=("episodes", "env_steps", "wall_time"), help="x axis")
    plot.add_argument("--label-from", default="auto", choices=("auto", "dir", "parent"),
                      help="auto (default): average only the seed<k>/ folders of one run, every other curve on its "
                           "own; dir: label by the curve's folder name; parent: by the folder above it")
    plot.add_argument("--oracle", type=float, help="draw the oracle's mean episode length")
    plot.add_argument("--title", default="", help="figure title")
    plot.set_defaults(func=cmd_plot)

    gif = commands.add_parser("gif", help="render one episode of a trained model, with its messages, to a GIF")
    gif.add_argument("model", help="a model.pt or model.zip")
    gif.add_argument("--out", default="episode.gif", help="output GIF")
    gif.add_argument("--seed", type=int, default=0, help="episode seed")
    gif.add_argument("--max-steps", type=_positive_int, default=64, help="frames at most")
    gif.add_argument("--fps", type=_positive_int, default=4, help="frames per second")
    gif.add_argument("--deterministic", action="store_true", help="greedy actions")
    gif.set_defaults(func=cmd_gif)

    bench = commands.add_parser("bench", help="env and training throughput on this machine")
    bench.add_argument("--train-steps", type=_positive_int, default=20_480, help="training env-steps timed")
    bench.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the ``commgrid`` command."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, TypeError, OSError) as error:  # CheckpointError is a ValueError
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f"commgrid {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
