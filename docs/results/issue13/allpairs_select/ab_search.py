"""Times `pipeline.search_graph` in one checkout's code on a finished run.

  python ab_search.py TREE WORKDIR OUT.npz REPEATS

TREE: the checkout whose p2v_jax is timed (put first on sys.path);
WORKDIR: a finished c_maze state run (its config.json, checkpoints and
dataset are restored, nothing retrained). Writes the last call's
neighbours (idx, score, valid) to OUT.npz, so two trees' outputs can be
compared bit for bit, and prints the wall time of each call.
"""
import json
import sys
import time

tree, workdir, out, repeats = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
sys.path.insert(0, tree)
import ml_collections
import numpy as np

import p2v_jax
from p2v_jax import pipeline

assert p2v_jax.__file__.startswith(tree), p2v_jax.__file__
with open(f"{workdir}/config.json") as f:
  config = ml_collections.ConfigDict(json.load(f))
config.quiet = True
run = pipeline.load_trained(config, workdir, ignore=("quiet",))
ds = pipeline.without_ground_truth(run.dataset)
times = []
for _ in range(repeats):
  start = time.perf_counter()
  res = pipeline.search_graph(config, run.metric, run.lm_params, ds)
  times.append(time.perf_counter() - start)
np.savez(out, idx=res["idx"], score=res["score"], valid=res["valid"])
best = min(times[1:] or times)
print(tree, "search s:", " ".join(f"{t:.2f}" for t in times),
      f"best after the first: {len(ds.obs) ** 2 / best / 1e6:.2f} M pairs/s")
