#!/usr/bin/env bash
# The whole c_maze pipeline (as ../pipeline_speed/back_to_back.sh: data ->
# clean-v1 evaluation, baselines and figures, no closed loop, compile cache
# off) at several checkouts in turn, one after another, nothing else running.
#   bash in_turn.sh OUT_DIR OBS TREE [TREE ...]
set -euo pipefail
out=$1 obs=$2
shift 2
mkdir -p "$out"
for tree in "$@"; do
  name=$(git -C "$tree" rev-parse --short HEAD)
  work=$(mktemp -d)
  start=$(date +%s.%N)
  (cd "$tree" && P2V_COMPILE_CACHE=off MUJOCO_GL=egl .venv/bin/python -m experiments.run \
      --config=experiments/configs/nav.py:c_maze_$obs --workdir="$work" \
      --config.eval.closed_loop_episodes=0 --config.agent.practice_episodes=0 \
      > "$out/${obs}_${name}.log" 2>&1)
  end=$(date +%s.%N)
  python3 -c "import json; r=json.load(open('$work/results.json')); r['wall_s_outside']=float('$end')-float('$start'); r['tree_commit']='$name'; json.dump(r, open('$out/${obs}_${name}.json','w'), indent=1)"
  rm -rf "$work"
done
