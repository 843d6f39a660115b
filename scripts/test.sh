#!/usr/bin/env bash
# Installs what is needed, then runs the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
# Two workers (the machines have 2 cores; most tests are single-threaded),
# whole files per worker so module fixtures are built once.
.venv/bin/python -m pytest tests -n 2 --dist loadfile "$@"
