#!/usr/bin/env bash
# Creates .venv/ at the repository root and installs F1Lap with every extra and its test tools.
# Safe to run again: an existing environment is updated in place.
set -euo pipefail
cd "$(dirname "$0")"
PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
# torch first, pinned: this version installs a CPU build. The "train" extra leaves torch
# unpinned, so it is satisfied by this one and never resolved (to a CUDA build) by pip.
.venv/bin/python -m pip install --quiet "torch==2.13.0"
.venv/bin/python -m pip install --quiet -e ".[all,dev]"
