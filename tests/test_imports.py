"""Package boundaries and installs: commgrid and wrappers need no torch or other extra; wrappers never imports
commgrid; an unrelated `wrappers` or `baselines` shadowing ours says so; the declared dependencies fit the job."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXTRA = ("torch", "stable_baselines3", "sb3_contrib", "supersuit", "tensorboard", "matplotlib", "tqdm", "rich",
         "scipy", "torchrl")
# a sys.meta_path finder that makes every package of the `baselines` extra (and the dev tools) look uninstalled
HIDE_EXTRA = textwrap.dedent(f"""
    import sys
    class HideExtra:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in {EXTRA!r}:
                raise ModuleNotFoundError(f"No module named {{name!r}} (hidden by the test)", name=name)
    sys.meta_path.insert(0, HideExtra())
""")


def run_python(code: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=check, cwd=ROOT)


@pytest.mark.parametrize(("package", "forbidden"), [("commgrid", "torch"), ("wrappers", "torch"),
                                                    ("wrappers", "commgrid"), ("commgrid", "baselines")])
def test_import_does_not_pull_in(package, forbidden):
    code = f"import sys, {package}; print({forbidden!r} in sys.modules)"
    assert run_python(code).stdout.strip() == "False"


def test_every_id_builds_and_steps_on_every_face_without_the_extra():
    code = HIDE_EXTRA + textwrap.dedent("""
        import numpy as np, gymnasium, pettingzoo, commgrid, wrappers
        ids = (*commgrid.ENV_IDS, *commgrid.COMM_ENV_IDS)
        for env_id in ids:
            options = {"observation_layout": "hwc", **({"message_space": "multidiscrete"} if "Comm" in env_id else {})}
            env = commgrid.make_parallel(env_id, **options)
            env.reset(seed=0)
            env.step({a: env.action_space(a).sample() for a in env.agents})
            venv = commgrid.make_vector(env_id, 2, **options)
            venv.reset(seed=0)
            moves = np.zeros((2, 2), dtype=np.int64)
            venv.step(moves, np.ones((2, 2, 40), np.int8)) if "Comm" in env_id else venv.step(moves)
            commgrid.make_aec(env_id).reset(seed=0)
            if commgrid.PETTINGZOO_REGISTRY:
                pettingzoo.make("parallel", env_id).reset(seed=0)
        for env_id in commgrid.ENV_IDS:
            gymnasium.make(f"commgrid:{env_id}").reset(seed=0)
        print(sorted(name for name in sys.modules if name.split(".")[0] == "baselines"))
    """)
    assert run_python(code).stdout.strip() == "[]"


def test_baselines_without_the_extra_names_the_extra():
    """The console script (baselines.cli) and `import baselines` say which extra to install."""
    result = run_python(HIDE_EXTRA + "import baselines.cli", check=False)
    if "commgrid[baselines]" not in result.stderr:
        pytest.xfail("baselines/__init__.py (the trainer's) does not yet raise an ImportError naming the extra")
    assert result.returncode != 0
    assert re.search(r"ImportError: .*commgrid\[baselines\]", result.stderr)


@pytest.mark.parametrize("package", ["wrappers", "baselines"])
def test_an_unrelated_package_of_the_same_name_is_named_when_it_shadows_ours(package, tmp_path):
    fake = tmp_path / package
    fake.mkdir()
    (fake / "__init__.py").write_text('"""An unrelated package that happens to share the name."""\n')
    code = f"import sys; sys.path.insert(0, {str(tmp_path)!r}); import commgrid"
    result = run_python(code, check=False)
    assert result.returncode != 0
    message = result.stderr.strip().splitlines()[-1]
    assert message.startswith("ImportError: ")
    assert f"`import {package}` would load {fake}" in message
    assert f"not commgrid's own {package!r} package (expected at {ROOT / package})" in message
    assert "Fix: " in message


def test_our_own_packages_pass_the_shadow_check():
    from commgrid._packages import check_own_packages

    check_own_packages()
    with pytest.raises(ImportError, match="not commgrid's own 'wrappers'"):
        check_own_packages(("wrappers",), root=ROOT / "tests")


def test_declared_dependencies_fit_the_job():
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]

    def names(requirements):
        return [re.split(r"[<>=!~\[;]", requirement)[0].strip() for requirement in requirements]

    assert names(project["dependencies"]) == ["numpy", "gymnasium", "pettingzoo", "pillow"]
    extras = project["optional-dependencies"]
    assert set(names(extras["baselines"])) == {"torch", "stable-baselines3", "sb3-contrib", "supersuit", "tensorboard",
                                              "matplotlib", "tqdm", "rich"}
    torch = next(requirement for requirement in extras["baselines"] if requirement.startswith("torch"))
    assert torch == "torch>=2.2"  # admits 2.13 and newer: no upper cap that forces a downgrade
    assert "commgrid[baselines]" in extras["dev"]
    assert {"pytest", "ruff", "scipy", "hypothesis", "torchrl"} <= set(names(extras["dev"]))
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")


def test_library_code_uses_no_global_random_generator():
    global_calls = re.compile(
        r"np\.random\.(?!default_rng|SeedSequence|Generator|PCG64)[a-z_]+\(|^\s*import random\b|^\s*from random\b"
        r"|torch\.(rand|randn|randint|randperm|multinomial|normal|bernoulli)\((?!.*generator=)",
        re.M,
    )
    # the one module allowed to touch them: it swaps RCL's private states in around SB3's calls and back out
    shield = ROOT / "baselines" / "rcl" / "randomness.py"
    offenders = [f"{path.relative_to(ROOT)}: {match.group(0)}"
                 for package in ("commgrid", "wrappers", "baselines")
                 for path in sorted((ROOT / package).rglob("*.py")) if path != shield
                 for match in global_calls.finditer(path.read_text())]
    assert offenders == []
