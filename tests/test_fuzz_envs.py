"""Property-based checks of the task faces, the joint view and the noise models: every input either works or raises
TypeError/ValueError, and a refused step leaves the run exactly as it was (hypothesis; derandomised)."""

from __future__ import annotations

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

import commgrid  # noqa: E402
from wrappers import BitFlip, GilbertElliott, MessageDrop  # noqa: E402

FUZZ = settings(max_examples=60, deadline=None, derandomize=True)
DTYPES = st.sampled_from([np.int8, np.int64, np.uint8, np.bool_, np.float32, np.float64])
ANY_VALUE = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 40), st.integers(2**62, 2**70), st.floats(allow_nan=True),
    st.text(max_size=3), st.lists(st.integers(-1, 6), max_size=4),
    hnp.arrays(DTYPES, hnp.array_shapes(min_dims=0, max_dims=2, max_side=4)),
)
TASK_ARGUMENTS = ["size", "num_agents", "max_cycles", "sensor_range", "obstacle_density", "obs_dtype",
                  "shared_reward", "idle_penalty", "render_mode", "observation_layout"]


def refuses_or_works(build) -> object:
    """Call ``build``; a TypeError or ValueError is a refusal (returned as None), anything else escapes the test."""
    try:
        return build()
    except (TypeError, ValueError):
        return None


@FUZZ
@given(argument=st.sampled_from(TASK_ARGUMENTS), value=ANY_VALUE,
       env_id=st.sampled_from(commgrid.TASK_IDS))
def test_task_arguments_work_or_raise_type_or_value_errors_on_both_faces(argument, value, env_id):
    kwargs = {"size": 5, argument: value} if argument != "size" else {argument: value}
    if isinstance(value, int) and not isinstance(value, bool) and argument == "size" and value > 64:
        return  # a valid but large grid: covered by the memory check's own test
    env = refuses_or_works(lambda: commgrid.make_parallel(env_id, **kwargs))
    venv = refuses_or_works(lambda: commgrid.make_vector(env_id, 2, **kwargs))
    assert (env is None) == (venv is None), f"{argument}={value!r}: the faces disagree"
    if env is not None:
        observations, _ = env.reset(seed=0)
        assert set(observations) == set(env.possible_agents)
        env.step({agent: 0 for agent in env.agents})


@FUZZ
@given(seed=ANY_VALUE)
def test_reset_seeds_work_or_are_refused_before_anything_changes(seed):
    env = commgrid.make_parallel("commgrid/HiddenGoal-v0", size=5)
    env.reset(seed=1)
    before = env.state().copy()
    if refuses_or_works(lambda: env.reset(seed=seed)) is None:
        np.testing.assert_array_equal(env.state(), before)


def joint_trajectory(bad=None):
    env = commgrid.make_joint("commgrid/CoordinatedSearch-v0", size=5, max_cycles=500)
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    out, worked = [], False
    for step in range(10):
        if step == 5 and bad is not None:
            worked = refuses_or_works(lambda: env.step(bad)) is not None
        observation, reward, *_ = env.step(rng.integers(0, 5, 2))
        out.append(np.concatenate([*(plane.ravel() for plane in observation.values()), [reward]]))
    return np.stack(out), worked


JOINT_REFERENCE = joint_trajectory()[0]


@FUZZ
@given(action=st.one_of(ANY_VALUE, hnp.arrays(st.sampled_from([np.int8, np.int64, np.float32, np.float64]), (2,),
                                             elements=st.sampled_from([-1, 0, 3, 4, 5, 1.5]))))
def test_joint_view_refuses_or_takes_every_action_and_a_refusal_changes_nothing(action):
    states, worked = joint_trajectory(action)
    if not worked:
        np.testing.assert_array_equal(states, JOINT_REFERENCE)


@FUZZ
@given(model=st.sampled_from([BitFlip, MessageDrop, GilbertElliott]),
       values=st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.booleans(), st.text(max_size=2),
                                 st.integers(-2, 2)), min_size=1, max_size=4))
def test_noise_models_take_probabilities_or_raise_type_or_value_errors(model, values):
    noise = refuses_or_works(lambda: model(*values))
    if noise is not None:
        bits = np.zeros((3, 2, 8), dtype=bool)
        received = noise(bits, np.random.default_rng(0))
        assert received.shape == bits.shape and received.dtype == bool
