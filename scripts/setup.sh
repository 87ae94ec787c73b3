#!/usr/bin/env bash
# One-shot set-up of a fresh machine: system packages, a virtual environment,
# the CPU build of torch (before mani-skill, SPEC §8), and this project.
set -euo pipefail
VENV=${1:-.venv}
cd "$(dirname "$0")/.."
bash scripts/install_system_deps.sh
if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
# CPU build first: a bare 'torch' requirement would pull a multi-GB CUDA build.
"$VENV/bin/python" -m pip install -q "torch==2.13.0"
"$VENV/bin/python" -m pip install -q -e ".[all]"
