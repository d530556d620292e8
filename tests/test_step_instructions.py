"""examples/step_instructions.py: the loop it counts runs every face, and the count is read from valgrind's report."""

import importlib.util
import sys
from pathlib import Path

import pytest

PATH = Path(__file__).resolve().parent.parent / "examples" / "step_instructions.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("step_instructions", PATH)
    module = importlib.util.module_from_spec(spec)
    sys.modules["step_instructions"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_every_face_is_the_env_it_names(script):
    from wrappers import CommChannel

    for face in script.FACES:
        env, bits = script.make_face(face)
        assert type(env.unwrapped).__name__ == ("CoordinatedSearch" if "search" in face else "HiddenGoal")
        assert isinstance(env, CommChannel) == (bits == 40) == face.endswith(("-comm", "-noisy"))
        assert (getattr(env, "noise", None) is not None) == face.endswith("-noisy")
    with pytest.raises(ValueError, match="face must be one of"):
        script.make_face("hidden-goal-loud")


def test_the_counted_loop_runs_and_refuses_more_steps_than_it_samples(script):
    script.run_face("hidden-goal-noisy", 300)  # through at least one reset (episodes end by 256 steps)
    with pytest.raises(ValueError, match="steps must be in"):
        script.run_face("hidden-goal", script.MAX_STEPS + 1)


def test_the_count_is_read_from_the_report(script):
    report = "==7== Command: python\n==7== \n==7== I   refs:      1,497,124,341\n"
    assert script.instructions_of(report) == 1_497_124_341
    with pytest.raises(ValueError, match="no 'I refs' line"):
        script.instructions_of("valgrind: command not found")
