"""One all-pairs chunk (128 query rows x all keys) and its parts, in one
checkout's code, random-init c_maze state metric.

  python chunk_anatomy.py TREE DATASET.npz [ROUNDS]

Times, interleaved over ROUNDS rounds (default 21): the whole chunk
(`neighbors.search_chunk`), its scoring alone (`block_scores`), its
selection alone on ready scores (`select_neighbors`) and the top-k alone.
"""
import functools
import sys
import time

tree, dataset = sys.argv[1], sys.argv[2]
rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 21
sys.path.insert(0, tree)
import jax
import jax.numpy as jnp
import numpy as np

from experiments.configs import nav
from p2v_jax import models, neighbors

assert neighbors.__file__.startswith(tree), neighbors.__file__
with np.load(dataset, allow_pickle=False) as f:
  obs = f["obs"].astype(np.float32)
metric, params = models.build_local_metric(nav.get_config("c_maze_state"), obs, 0)
C, KB, K = neighbors.CHUNK_SIZE, neighbors.KEY_BLOCK, 128
query_features, key_features = neighbors.encode_all(metric, params, obs)
key_features, key_valid = neighbors.pad_keys(key_features, KB)
rows = jnp.arange(C, dtype=jnp.int32)
forced = jnp.stack([rows - 1, rows + 1], 1).astype(jnp.int32)  # -1: none
chunk = neighbors.make_chunk_search(metric, K, 1.0, KB)


@jax.jit
def scores_only(params, query_features, key_features, key_valid, rows):
  query = jax.tree_util.tree_map(lambda f: f[rows], query_features)
  return neighbors.block_scores(metric, params, query, key_features,
                                key_valid, KB)


select = jax.jit(lambda s, r, f: neighbors.select_neighbors(s, r, f, K, 1.0))
top_k = jax.jit(lambda s: jax.lax.top_k(-s, K))
scores = scores_only(params, query_features, key_features, key_valid, rows)
calls = {
    "chunk": functools.partial(chunk, params, (query_features, key_features),
                               key_valid, rows, forced),
    "scoring": functools.partial(scores_only, params, query_features,
                                 key_features, key_valid, rows),
    "selection": functools.partial(select, scores, rows, forced),
    "top_k": functools.partial(top_k, scores)}
for call in calls.values():
  jax.block_until_ready(call())
times = {name: [] for name in calls}
for _ in range(rounds):
  for name, call in calls.items():
    start = time.perf_counter()
    jax.block_until_ready(call())
    times[name].append(time.perf_counter() - start)
pairs = C * scores.shape[1]
print(f"{tree}: {pairs} pairs per chunk, {metric.pair_flops(params)} FLOP each")
for name, t in times.items():
  print(f"  {name}: median {np.median(t) * 1e3:.1f} ms, min {min(t) * 1e3:.1f} ms")
