#!/usr/bin/env bash
# A 2-process image run that renders its own dataset (5 000 frames):
#   bash docs/results/issue13/process_reads/generate.sh OUT
# Prints the run's CPU and wall time, its stage timings (process 0) and
# what each process had read of the frames after each stage.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
OUT=${1:?usage: generate.sh OUT}
export MUJOCO_GL=${MUJOCO_GL:-egl}
mkdir -p "$OUT"
/usr/bin/time -v python -m experiments.launch --num_processes=2 -- \
    --config=experiments/configs/nav.py:c_maze_image --config.data.n_rollouts=500 \
    --config.local_metric.steps=100 --config.local_metric.checkpoint_every=100 \
    --config.plan2vec.steps=100 --config.plan2vec.checkpoint_every=100 \
    --config.eval.episodes=100 "--config.eval.baselines=()" --config.eval.heldout=False \
    --config.eval.closed_loop_episodes=0 --config.agent.practice_episodes=0 \
    --config.figures=False --config.quiet=True --config.compile_cache=off \
    --workdir="$OUT/run" 2> "$OUT/time_v.txt"
grep -E "User time|System time|Elapsed|Maximum resident" "$OUT/time_v.txt"
python - "$OUT/run/results.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print("commit", r["commit"], "dirty", r["dirty"], "success", r["success_rate"],
      "devices", r["devices"], "processes", r["processes"])
print("timings_s", r["timings_s"])
read = r["frames_read"]
for stage, *cells in zip(read["after_stage"], *read["bytes_by_process"]):
  print(stage, [round(c / read["frames_bytes"], 3) for c in cells])
PY
