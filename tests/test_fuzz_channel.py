"""Property-based checks of the channel faces: every input either works or raises TypeError/ValueError, and a
refused input leaves the run exactly as it was (hypothesis; fixed example budgets, derandomised)."""

from __future__ import annotations

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

import commgrid  # noqa: E402
from wrappers import BitFlip, CommChannel, VectorCommChannel  # noqa: E402

FUZZ = settings(max_examples=60, deadline=None, derandomize=True)
BITS = 6
DTYPES = st.sampled_from([np.int8, np.uint8, np.int16, np.int64, np.bool_, np.float32, np.float64, np.complex64])
ANY_VALUE = st.one_of(
    st.none(), st.booleans(), st.integers(-3, 3), st.floats(allow_nan=True), st.text(max_size=3),
    st.lists(st.integers(-1, 2), max_size=8),
    hnp.arrays(DTYPES, hnp.array_shapes(min_dims=0, max_dims=3, max_side=8)),
)


def message_arrays():
    """Arrays of any small shape and dtype, mostly near well-formed (BITS long, values around 0/1)."""
    shapes = st.one_of(st.just((BITS,)), hnp.array_shapes(min_dims=0, max_dims=2, max_side=BITS + 1))
    return st.one_of(
        hnp.arrays(st.sampled_from([np.int8, np.uint8, np.int16, np.int64, np.bool_]), shapes,
                   elements=st.integers(0, 1)),
        hnp.arrays(st.sampled_from([np.int8, np.int16, np.int64]), shapes, elements=st.integers(-2, 3)),
        hnp.arrays(st.sampled_from([np.float32, np.float64]), shapes, elements=st.sampled_from([0.0, 1.0, 0.5])),
    )


def actions_strategy():
    move = st.one_of(st.integers(-1, 5), st.sampled_from([0, 1, 2, 3, 4]))
    action = st.one_of(
        st.fixed_dictionaries({"action": move, "message": message_arrays()}),
        st.fixed_dictionaries({"action": move}),
        st.fixed_dictionaries({"action": move, "message": message_arrays(), "extra": st.just(1)}),
        ANY_VALUE,
    )
    valid = st.fixed_dictionaries({"action": st.integers(0, 4), "message": hnp.arrays(
        st.sampled_from([np.int8, np.int64, np.bool_]), (BITS,), elements=st.integers(0, 1))})
    agents = st.sampled_from(["agent_0", "agent_1", "agent_2"])
    return st.one_of(
        st.fixed_dictionaries({"agent_0": valid, "agent_1": st.one_of(valid, action)}),  # often well-formed
        st.dictionaries(agents, action, max_size=3),
        ANY_VALUE,
    )


def comm_env(noise):
    return CommChannel(commgrid.HiddenGoal(size=4, max_cycles=500), BITS, noise=noise)


def good_actions(rng):
    return {agent: {"action": int(rng.integers(5)), "message": rng.integers(0, 2, BITS).astype(np.int8)}
            for agent in ("agent_0", "agent_1")}


def trajectory(noise, bad=None):
    """Received messages and observations of 12 steps; ``bad`` is tried (and must be refused or work) at step 6."""
    env = comm_env(noise)
    env.reset(seed=2)
    rng = np.random.default_rng(5)
    out, worked = [], False
    for step in range(12):
        if step == 6 and bad is not None:
            try:
                env.step(bad)
                worked = True
            except (TypeError, ValueError):
                pass
        obs, *_ = env.step(good_actions(rng))
        out.append(np.concatenate([np.concatenate([obs[a]["observation"].ravel(), obs[a]["messages"]])
                                   for a in env.possible_agents]))
    return np.stack(out), worked


REFERENCE = {name: trajectory(noise)[0] for name, noise in (("clean", None), ("noisy", BitFlip(0.2, 0.1)))}


@pytest.mark.parametrize("name", ["clean", "noisy"])
@FUZZ
@given(bad=actions_strategy())
def test_pettingzoo_face_refuses_or_takes_every_action_and_a_refusal_changes_nothing(name, bad):
    got, worked = trajectory(None if name == "clean" else BitFlip(0.2, 0.1), bad)
    if not worked:
        np.testing.assert_array_equal(got, REFERENCE[name])


@FUZZ
@given(messages=message_arrays(), moves=hnp.arrays(st.sampled_from([np.int64, np.float64]), (2, 2),
                                                     elements=st.sampled_from([0, 1, 4, 5, -1])))
def test_batched_face_refuses_or_takes_every_input_and_a_refusal_changes_nothing(messages, moves):
    def run(bad):
        venv = VectorCommChannel(commgrid.make_vector("commgrid/HiddenGoal-v0", 2, size=4, max_cycles=500), BITS,
                                 noise=BitFlip(0.2, 0.1))
        venv.reset(seed=1)
        rng = np.random.default_rng(3)
        received = []
        for step in range(8):
            if step == 4 and bad:
                try:
                    venv.step(moves, np.broadcast_to(messages, (2, 2, BITS)) if messages.shape == (BITS,)
                              else messages)
                    return None  # it worked: the trajectory legitimately differs
                except (TypeError, ValueError):
                    pass
            obs, *_ = venv.step(rng.integers(0, 5, (2, 2)), rng.integers(0, 2, (2, 2, BITS)).astype(np.int8))
            received.append(obs["messages"].copy())
        return np.stack(received)

    got = run(bad=True)
    if got is not None:
        np.testing.assert_array_equal(got, run(bad=False))


@FUZZ
@given(option=st.sampled_from(["message_bits", "noise", "message_space", "observation_layout", "size"]),
       value=ANY_VALUE)
def test_registered_options_work_or_raise_type_or_value_errors_alike_on_both_faces(option, value):
    outcomes = []
    for build in (lambda: commgrid.make_parallel("commgrid/HiddenGoalComm-v0", **{option: value}),
                  lambda: commgrid.make_vector("commgrid/HiddenGoalComm-v0", 2, **{option: value})):
        try:
            build()
            outcomes.append("built")
        except (TypeError, ValueError) as error:
            outcomes.append(type(error).__name__)
    assert outcomes[0] == outcomes[1]
