"""Every commgrid id, in PettingZoo's registry (parallel and AEC) and, as a joint view, in gymnasium's.

One rule for every face of every id (:func:`make_parallel`, ``pettingzoo.make``, :func:`make_aec`,
:func:`make_vector`, ``gymnasium.make``), because all of them read their options through :func:`split_options`:

- ``message_bits``, ``noise`` and ``message_space`` are channel options: the comm ids take them; the task ids,
  which have no channel, refuse them with a TypeError.
- ``noise``: a :class:`wrappers.noise.ChannelNoise`, a config dict (:func:`wrappers.noise.noise_from_config`),
  ``"paper"`` (the paper's BitFlip for the task) or None (noise-free). The default is the id's own: None for
  ``...Comm-v0``, ``"paper"`` for ``...NoisyComm-v0``. So ``noise=None`` is noise-free on every comm id and face.
- ``observation_layout`` in ``{"chw", "hwc", "flat"}`` (:mod:`commgrid.layout`), on every id.
- everything else goes to the task.

PettingZoo's registry exists from pettingzoo 1.27; on older versions (e.g. the < 1.27 that AgileRL pins) the
PettingZoo registration is skipped (:data:`PETTINGZOO_REGISTRY` is False) and every face is still built by the
functions here. The registered entry points are module-level objects, so the envs they make pickle.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import pettingzoo
from pettingzoo.utils import parallel_to_aec

from commgrid.layout import ObservationLayout, VectorObservationLayout, check_layout

__all__ = [
    "ALL_COMM_IDS",
    "ALL_IDS",
    "CHANNEL_OPTIONS",
    "COMM_ENV_IDS",
    "ENV_IDS",
    "PETTINGZOO_REGISTRY",
    "TASK_IDS",
    "VARIANTS",
    "VARIANT_COMM_ENV_IDS",
    "VARIANT_ENV_IDS",
    "make_aec",
    "make_joint",
    "make_parallel",
    "make_vector",
    "register_all",
    "resolve_noise",
    "split_options",
]

TASKS = {"HiddenGoal": "commgrid.tasks.hidden_goal:HiddenGoal",
         "CoordinatedSearch": "commgrid.tasks.coordinated_search:CoordinatedSearch"}
# paper §4.3-4.4: 40 bits per agent; path-finding flips 0→1 w.p. 0.1 and 1→0 w.p. 0.05, search 0.02 / 0.01
PAPER_NOISE = {"HiddenGoal": (0.1, 0.05), "CoordinatedSearch": (0.02, 0.01)}
PAPER_MESSAGE_BITS = 40
KINDS = ("", "Comm", "NoisyComm")
CHANNEL_OPTIONS = ("message_bits", "noise", "message_space")
# settings beyond the paper's, each registered for both tasks and every kind: "commgrid/HiddenGoalObstaclesComm-v0"
VARIANTS = {"": {}, "Obstacles": {"obstacle_density": 0.1}, "3Agents": {"num_agents": 3}, "4Agents": {"num_agents": 4}}


def _ids(variants: tuple[str, ...], kinds: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(f"commgrid/{name}{variant}{kind}-v0" for variant in variants for name in TASKS for kind in kinds)


ENV_IDS = _ids(("",), ("",))  # the paper's two tasks
COMM_ENV_IDS = _ids(("",), ("Comm", "NoisyComm"))
VARIANT_ENV_IDS = _ids(tuple(VARIANTS)[1:], ("",))
VARIANT_COMM_ENV_IDS = _ids(tuple(VARIANTS)[1:], ("Comm", "NoisyComm"))
TASK_IDS = (*ENV_IDS, *VARIANT_ENV_IDS)  # every id without a channel (the gymnasium joint view serves them)
ALL_COMM_IDS = (*COMM_ENV_IDS, *VARIANT_COMM_ENV_IDS)  # every id with a channel (the trainers take them)
ALL_IDS = (*TASK_IDS, *ALL_COMM_IDS)
PETTINGZOO_REGISTRY = hasattr(pettingzoo, "parallel_registry") and callable(getattr(pettingzoo, "register", None))


def _task_class(name: str) -> type:
    module, attr = TASKS[name].split(":")
    return getattr(__import__(module, fromlist=[attr]), attr)


def _split_id(env_id: object) -> tuple[str, str, str]:
    """``"commgrid/HiddenGoalObstaclesNoisyComm-v0"`` → ``("HiddenGoal", "Obstacles", "NoisyComm")``, checked."""
    if not isinstance(env_id, str):
        raise TypeError(f"env_id must be a str, got {env_id!r}")
    if env_id not in ALL_IDS:
        raise ValueError(f"unknown commgrid id {env_id!r}; registered ids are {sorted(ALL_IDS)}")
    name = env_id[len("commgrid/"):-len("-v0")]
    kind = next((kind for kind in ("NoisyComm", "Comm") if name.endswith(kind)), "")
    name = name[: len(name) - len(kind)]
    task = next(task for task in TASKS if name.startswith(task))
    return task, name[len(task):], kind


def resolve_noise(task: str, noise: Any) -> Any:
    """The noise model that ``noise`` names for ``task``: a model as is, a config dict rebuilt, ``"paper"`` the
    paper's BitFlip, None noise-free.

    Raises:
        TypeError: for anything else (e.g. a float).
        ValueError: for another string or a bad config.

    Example:
        >>> resolve_noise("HiddenGoal", "paper")
        BitFlip(p01=0.1, p10=0.05)
        >>> resolve_noise("CoordinatedSearch", {"type": "MessageDrop", "p": 0.2})
        MessageDrop(p=0.2)
    """
    from wrappers.comm import check_noise
    from wrappers.noise import BitFlip, noise_from_config

    if isinstance(noise, str):
        if noise != "paper":
            raise ValueError(f"noise must be a ChannelNoise, a noise config dict, 'paper' or None, got {noise!r}")
        return BitFlip(*PAPER_NOISE[task])
    if isinstance(noise, dict):
        return noise_from_config(noise)
    return check_noise(noise)


def split_options(env_id: str, kwargs: dict[str, Any]) -> tuple[str, dict[str, Any] | None, str, dict[str, Any]]:
    """Split an id's keyword arguments into ``(task, channel, layout, task_kwargs)``: the one rule of every face.

    Args:
        env_id: a registered id.
        kwargs: the keyword arguments given for it (not modified).

    Returns:
        The task's name, the channel's arguments for :class:`wrappers.CommChannel` / :class:`wrappers.VectorCommChannel`
        (None for a task id), the observation layout and the task's own arguments.

    Raises:
        TypeError: for channel options given to a task id, or an option of the wrong type.
        ValueError: for an unknown id or a bad option value.

    Example:
        >>> task, channel, layout, rest = split_options("commgrid/HiddenGoalNoisyComm-v0", {"noise": None, "size": 5})
        >>> task, channel, layout, rest
        ('HiddenGoal', {'message_bits': 40, 'noise': None, 'message_space': 'multibinary'}, 'chw', {'size': 5})
    """
    task, variant, kind = _split_id(env_id)
    rest = {**VARIANTS[variant], **kwargs}
    layout = check_layout(rest.pop("observation_layout", "chw"))
    if not kind:
        given = [name for name in CHANNEL_OPTIONS if name in rest]
        if given:
            raise TypeError(
                f"{env_id} has no channel, so it takes no {', '.join(given)}; the comm ids "
                f"commgrid/{task}{variant}Comm-v0 and commgrid/{task}{variant}NoisyComm-v0 do"
            )
        return task, None, layout, rest
    channel = {
        "message_bits": rest.pop("message_bits", PAPER_MESSAGE_BITS),
        "noise": resolve_noise(task, rest.pop("noise", "paper" if kind == "NoisyComm" else None)),
        "message_space": rest.pop("message_space", "multibinary"),
    }
    return task, channel, layout, rest


def make_parallel(env_id: str, **kwargs: Any) -> pettingzoo.ParallelEnv:
    """Build a registered id as a PettingZoo ParallelEnv (what ``pettingzoo.make("parallel", id)`` gives).

    Args:
        env_id: e.g. ``"commgrid/HiddenGoal-v0"``.
        **kwargs: the env's arguments and the options of the module docstring.

    Example:
        >>> make_parallel("commgrid/HiddenGoal-v0", size=5).possible_agents
        ['agent_0', 'agent_1']
        >>> flat = make_parallel("commgrid/HiddenGoalComm-v0", observation_layout="flat")
        >>> flat.observation_space("agent_0")["observation"]
        Box(0.0, 1.0, (200,), float32)
    """
    task, channel, layout, task_kwargs = split_options(env_id, kwargs)
    env = _task_class(task)(**task_kwargs)
    if layout != "chw":
        env = ObservationLayout(env, layout)
    if channel is None:
        return env
    from wrappers.comm import CommChannel

    return CommChannel(env, **channel)


def make_aec(env_id: str, **kwargs: Any) -> pettingzoo.AECEnv:
    """Build a registered id as a PettingZoo AEC env (through ``parallel_to_aec``)."""
    return parallel_to_aec(make_parallel(env_id, **kwargs))


def make_joint(env_id: str, **kwargs: Any) -> gymnasium.Env:
    """Build a task id as the gymnasium joint view (:class:`commgrid.joint.JointEnv`)."""
    from commgrid.joint import JointEnv

    if env_id not in TASK_IDS:
        raise ValueError(f"the joint view serves the task ids {list(TASK_IDS)}, got {env_id!r}")
    return JointEnv(make_parallel(env_id, **kwargs))


def make_vector(env_id: str, num_envs: int, **kwargs: Any):
    """Build the batched face of an id with ``num_envs`` worlds.

    A task id gives a :class:`commgrid.vector.GridVectorEnv`; a comm id gives a :class:`wrappers.VectorCommChannel`
    over it, with the same channel (bits, noise, message space) as the id's PettingZoo face for the same arguments;
    a layout other than ``"chw"`` adds a :class:`commgrid.layout.VectorObservationLayout` under the channel.

    Args:
        env_id: a registered id.
        num_envs: N, the number of worlds.
        **kwargs: the env's arguments and the options of the module docstring.

    Example:
        >>> make_vector("commgrid/CoordinatedSearch-v0", num_envs=4, size=5).num_envs
        4
        >>> make_vector("commgrid/HiddenGoalNoisyComm-v0", num_envs=4).noise
        BitFlip(p01=0.1, p10=0.05)
    """
    from commgrid.vector import GridVectorEnv

    task, channel, layout, task_kwargs = split_options(env_id, kwargs)
    venv = GridVectorEnv(_task_class(task), num_envs, **task_kwargs)
    if layout != "chw":
        venv = VectorObservationLayout(venv, layout)
    if channel is None:
        return venv
    from wrappers.vector import VectorCommChannel

    return VectorCommChannel(venv, **channel)


_FACES = {"parallel": make_parallel, "aec": make_aec, "joint": make_joint}


class EntryPoint:
    """A registry entry point: builds ``env_id`` on one face. A module-level class, so made envs pickle.

    Args:
        env_id: a registered id.
        face: ``"parallel"``, ``"aec"`` or ``"joint"``.

    Example:
        >>> EntryPoint("commgrid/HiddenGoal-v0", "joint")(size=4).action_space
        MultiDiscrete([5 5])
    """

    def __init__(self, env_id: str, face: str) -> None:
        if face not in _FACES:
            raise ValueError(f"face must be one of {sorted(_FACES)}, got {face!r}")
        self.env_id = env_id
        self.face = face

    def __call__(self, **kwargs: Any) -> Any:
        return _FACES[self.face](self.env_id, **kwargs)

    def __repr__(self) -> str:
        return f"EntryPoint({self.env_id!r}, {self.face!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, EntryPoint) and (self.env_id, self.face) == (other.env_id, other.face)

    def __hash__(self) -> int:
        return hash((self.env_id, self.face))


def register_all() -> None:
    """Register every id in PettingZoo's parallel and AEC registries (where pettingzoo has them) and the task ids,
    as joint views, in gymnasium's."""
    if PETTINGZOO_REGISTRY:
        for env_id in ALL_IDS:
            if env_id not in pettingzoo.parallel_registry:
                pettingzoo.register("parallel", env_id, entry_point=EntryPoint(env_id, "parallel"))
                pettingzoo.register("aec", env_id, entry_point=EntryPoint(env_id, "aec"))
    for env_id in TASK_IDS:
        if env_id not in gymnasium.registry:
            # a "module:function" entry point with the id in its kwargs: the spec serialises to JSON and the env pickles
            gymnasium.register(id=env_id, entry_point="commgrid.registration:make_joint", kwargs={"env_id": env_id},
                               disable_env_checker=False)
