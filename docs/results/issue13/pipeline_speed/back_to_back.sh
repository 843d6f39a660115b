#!/usr/bin/env bash
# The whole c_maze pipeline (data -> clean-v1 evaluation, baselines and
# figures included, no closed loop), state then image, at two checkouts
# back to back on one machine, compile cache off (each run compiles all it
# runs; results.json's "compile" reports that time apart).
#   bash back_to_back.sh OLD_TREE NEW_TREE OUT_DIR [OBS ...]   (default: state image)
set -euo pipefail
old=$1 new=$2 out=$3
shift 3
mkdir -p "$out"
observations=("$@")
[ ${#observations[@]} -eq 0 ] && observations=(state image)
for obs in "${observations[@]}"; do
  for side in old new; do
    tree=${!side}
    work=$(mktemp -d)
    start=$(date +%s.%N)
    (cd "$tree" && P2V_COMPILE_CACHE=off MUJOCO_GL=egl .venv/bin/python -m experiments.run \
        --config=experiments/configs/nav.py:c_maze_$obs --workdir="$work" \
        --config.eval.closed_loop_episodes=0 --config.agent.practice_episodes=0 \
        > "$out/${obs}_${side}.log" 2>&1)
    end=$(date +%s.%N)
    python3 -c "import json,sys; r=json.load(open('$work/results.json')); r['wall_s_outside']=float('$end')-float('$start'); r['tree_commit']='$(git -C "$tree" rev-parse --short HEAD)'; json.dump(r, open('$out/${obs}_${side}.json','w'), indent=1)"
    rm -rf "$work"
  done
done
