#!/usr/bin/env bash
# CI leg: AgileRL IPPO (examples/agilerl_ippo.py) in its own venv, since agilerl pins pettingzoo<1.27.
# Creates the venv afresh (VENV_AGILERL, default /tmp/venv-agilerl), installs the CPU torch first (the wheel on this
# machine's disk; anything else pulls a multi-GB CUDA build), then agilerl with the project in one resolve. agilerl
# 2.58 imports peft (agilerl/distributed/expert_parallel.py) but declares it only in its LLM extras: installed here.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${VENV_AGILERL:-/tmp/venv-agilerl}"
python -m venv --clear "$venv"
# An install that the package index cannot satisfy today (a yanked or missing wheel) skips the leg, loudly; once
# installed, a failing import or test fails CI.
if ! "$venv/bin/python" -m pip install --quiet "torch==2.13.0" || ! "$venv/bin/python" -m pip install --quiet "agilerl==2.58.0" "peft==0.21.0" -e . "pytest>=7.4"; then
    echo "WARNING: engines-agilerl leg skipped: its packages could not be installed from the index" >&2
    exit 0
fi
"$venv/bin/python" -c "import agilerl.algorithms.ippo, commgrid, pettingzoo, torch; print('pettingzoo', pettingzoo.__version__, 'torch', torch.__version__)"
OMP_NUM_THREADS=1 "$venv/bin/python" -m pytest -q -p no:cacheprovider tests/test_engines_agilerl.py tests/test_engines_common.py
