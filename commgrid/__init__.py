"""commgrid: multi-agent grid tasks with communication over realistic channels, as PettingZoo and gymnasium envs.

Importing the package registers every id (``commgrid/HiddenGoal-v0``, ``commgrid/CoordinatedSearch-v0`` and their
``Comm`` / ``NoisyComm`` variants) in PettingZoo's registry (pettingzoo >= 1.27; on older versions use
:func:`make_parallel`) and the task ids, as joint views, in gymnasium's. It needs only numpy, gymnasium and
pettingzoo: the trainers (package ``baselines``) come with the ``commgrid[baselines]`` extra.
"""

from commgrid._packages import check_own_packages

check_own_packages()  # before anything is imported from wrappers: an unrelated `wrappers` on sys.path says so here

from commgrid.core import GridWorld, RewardConfig  # noqa: E402
from commgrid.joint import JointEnv  # noqa: E402
from commgrid.layout import OBSERVATION_LAYOUTS, ObservationLayout, VectorObservationLayout  # noqa: E402
from commgrid.parallel import GridParallelEnv  # noqa: E402
from commgrid.registration import (  # noqa: E402
    ALL_COMM_IDS,
    ALL_IDS,
    COMM_ENV_IDS,
    ENV_IDS,
    PETTINGZOO_REGISTRY,
    TASK_IDS,
    VARIANT_COMM_ENV_IDS,
    VARIANT_ENV_IDS,
    VARIANTS,
    make_aec,
    make_joint,
    make_parallel,
    make_vector,
    register_all,
)
from commgrid.tasks import CoordinatedSearch, CoordinatedSearchWorld, HiddenGoal, HiddenGoalWorld  # noqa: E402
from commgrid.vector import GridVectorEnv  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "ALL_COMM_IDS",
    "ALL_IDS",
    "COMM_ENV_IDS",
    "ENV_IDS",
    "OBSERVATION_LAYOUTS",
    "PETTINGZOO_REGISTRY",
    "TASK_IDS",
    "VARIANTS",
    "VARIANT_COMM_ENV_IDS",
    "VARIANT_ENV_IDS",
    "CoordinatedSearch",
    "CoordinatedSearchWorld",
    "GridParallelEnv",
    "GridVectorEnv",
    "GridWorld",
    "HiddenGoal",
    "HiddenGoalWorld",
    "JointEnv",
    "ObservationLayout",
    "RewardConfig",
    "VectorObservationLayout",
    "make_aec",
    "make_joint",
    "make_parallel",
    "make_vector",
    "register_all",
]

register_all()
