#!/usr/bin/env bash
# The default pipeline: C-Maze, state input, 10 000 frames; a minute or so on
# 2 cores. Extra arguments are passed to experiments.run.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
workdir=${WORKDIR:-workdirs/c_maze_state}
.venv/bin/python -m experiments.run \
  --config=experiments/configs/nav.py:c_maze_state --workdir="$workdir" "$@"
