#!/usr/bin/env bash
# Each process of a 2-process image run reads its own rows of the frames:
#   bash docs/results/issue13/process_reads/measure.sh OUT [more experiments.run flags]
# Run A: one process on 2 forced CPU devices (np.load reads the whole file).
# Run B: 2 processes of one device each (experiments.launch), on A's
# dataset.npz and heldout.npz, whose frames each process memory-maps.
# Then summarize.py compares the two and lists the bytes of frames each
# process of B had read after each stage (results.json `frames_read`).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
OUT=${1:?usage: measure.sh OUT [flags]}
shift
export MUJOCO_GL=${MUJOCO_GL:-egl}
ARGS=(--config=experiments/configs/nav.py:c_maze_image
      --config.local_metric.steps=400 --config.local_metric.checkpoint_every=200
      --config.plan2vec.steps=400 --config.plan2vec.checkpoint_every=200
      --config.eval.episodes=200
      "--config.eval.baselines=('sptm_1step','sptm_full','random','oracle')"
      --config.eval.closed_loop_episodes=0 --config.agent.practice_episodes=0
      --config.figures=False --config.quiet=True --config.compile_cache=off "$@")
mkdir -p "$OUT/one" "$OUT/two"
XLA_FLAGS=--xla_force_host_platform_device_count=2 /usr/bin/time -v \
    python -m experiments.run "${ARGS[@]}" --workdir="$OUT/one" \
    2> "$OUT/one.stderr"
cp "$OUT/one/dataset.npz" "$OUT/one/heldout.npz" "$OUT/two/"
/usr/bin/time -v python -m experiments.launch --num_processes=2 -- \
    "${ARGS[@]}" --workdir="$OUT/two" 2> "$OUT/two.stderr"
python docs/results/issue13/process_reads/summarize.py "$OUT"
