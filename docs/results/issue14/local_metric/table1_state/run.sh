#!/usr/bin/env bash
# The local metric's three losses on the Table 1 state columns, seed 0:
# regression (smooth L1, today's default), binary NCE, InfoNCE read
# against the radius, and InfoNCE read by rank (radius 2 admits every
# pair; each node keeps its 16 best-scored neighbours). Plan2Vec only (no
# baselines, no closed loop), two runs at a time on the 2 cores.
#   bash run.sh WORKROOT            (from the repository root)
# then: python docs/results/issue14/local_metric/table1_state/table.py WORKROOT
set -euo pipefail
ROOT=${1:?usage: run.sh WORKROOT}
PY=${PY:-.venv/bin/python}
for layout in c_maze table open_room; do
  for variant in smooth_l1 nce infonce infonce_rank; do
    echo "$layout $variant"
  done
done | xargs -P 2 -L 1 bash -c '
  layout=$0; variant=$1
  extra=()
  loss=$variant
  if [ "$variant" = infonce_rank ]; then
    loss=infonce; extra=(--config.graph.radius=2.0 --config.graph.num_neighbors=16)
  fi
  '"$PY"' -m experiments.run --config=experiments/configs/nav.py:${layout}_state \
    --config.seed=0 --config.local_metric.loss=$loss "${extra[@]}" \
    "--config.eval.baselines=()" --config.eval.closed_loop_episodes=0 \
    --config.figures=False --config.quiet=True \
    --workdir='"$ROOT"'/${layout}_${variant} > '"$ROOT"'/${layout}_${variant}.log 2>&1 \
    && echo "done $layout $variant" || echo "FAILED $layout $variant"'
