#!/usr/bin/env bash
# Plan2Vec's target-refresh period (plan2vec.refresh_every) on c_maze:
# the Plan2Vec stage's time against clean-v1 success, path ratio,
# feasible-only success and rank correlation. No baselines, no closed
# loop, compile cache off, one run at a time.
#   bash sweep.sh OUT_DIR OBS "SEEDS" "PERIODS"
set -euo pipefail
out=$1 obs=$2 seeds=$3 periods=$4
mkdir -p "$out"
for seed in $seeds; do
  for r in $periods; do
    work=$(mktemp -d)
    P2V_COMPILE_CACHE=off MUJOCO_GL=egl .venv/bin/python -m experiments.run \
        --config=experiments/configs/nav.py:c_maze_$obs --workdir="$work" \
        --config.seed="$seed" --config.eval.baselines="()" \
        --config.eval.closed_loop_episodes=0 --config.agent.practice_episodes=0 \
        --config.plan2vec.refresh_every="$r" --config.plan2vec.steps_per_call=50 \
        > "$out/${obs}_seed${seed}_refresh${r}.log" 2>&1
    cp "$work/results.json" "$out/${obs}_seed${seed}_refresh${r}.json.tmp"
    mv "$out/${obs}_seed${seed}_refresh${r}.json.tmp" "$out/${obs}_seed${seed}_refresh${r}.json"
    rm -rf "$work"
  done
done
