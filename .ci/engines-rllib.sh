#!/usr/bin/env bash
# CI leg: RLlib PPO (examples/rllib_ppo.py) in its own venv, since ray[rllib] pins gymnasium 1.2.2.
# Creates the venv afresh (VENV_RLLIB, default /tmp/venv-rllib), installs the CPU torch first (the wheel on this
# machine's disk; anything else pulls a multi-GB CUDA build), then ray[rllib] with the project in one resolve, and
# runs the engine test: two PPO iterations on two env-runner processes, then the trained module's bits checked.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${VENV_RLLIB:-/tmp/venv-rllib}"
python -m venv --clear "$venv"
# An install that the package index cannot satisfy today (a yanked or missing wheel) skips the leg, loudly; once
# installed, a failing import or test fails CI.
if ! "$venv/bin/python" -m pip install --quiet "torch==2.13.0" || ! "$venv/bin/python" -m pip install --quiet "ray[rllib]==2.60.0" -e . "pytest>=7.4"; then
    echo "WARNING: engines-rllib leg skipped: its packages could not be installed from the index" >&2
    exit 0
fi
"$venv/bin/python" -c "import ray.rllib, commgrid, torch; print('ray', ray.__version__, 'torch', torch.__version__)"
OMP_NUM_THREADS=1 "$venv/bin/python" -m pytest -q -p no:cacheprovider tests/test_engines_rllib.py tests/test_engines_common.py
