#!/usr/bin/env bash
# Where a c_maze state run's evaluation spends its time: the run resumed on
# a copy of a finished workdir (every stage's checkpoint read back, the
# evaluation and figures made again) under cProfile, the p2v_jax functions
# listed by cumulative time.
#   bash docs/results/issue13/small_programs/eval_profile.sh FINISHED_WORKDIR > eval_profile.txt
set -euo pipefail
work=$(mktemp -d)
cp -r "$1"/. "$work"
rm -f "$work/results.json"
MUJOCO_GL=${MUJOCO_GL:-egl} .venv/bin/python -m cProfile -o "$work/eval.prof" -m experiments.run \
    --config=experiments/configs/nav.py:c_maze_state --workdir="$work" \
    --config.eval.closed_loop_episodes=0 --config.agent.practice_episodes=0 2>&1 | grep "done in"
.venv/bin/python -c "
import pstats, sys
pstats.Stats(sys.argv[1]).sort_stats('cumulative').print_stats('p2v_jax', 30)" "$work/eval.prof" \
    | grep -v '^$' | sed "s|$PWD/||"
rm -rf "$work"
