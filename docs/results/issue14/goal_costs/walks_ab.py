"""Offline subgoal walks with and without `planners.node_cost_table`, in one
process: the image column's sizes (1 000 nodes, 16 neighbours, latent 64,
500 walks of 50 steps), random embeddings, per head; prints whether the
walks are identical and the best of 3 timed calls each way (compiled
first), the table's build included.

  python docs/results/issue14/goal_costs/walks_ab.py   # from the tree's root
"""

import sys
import time

import numpy as np


def main():
  sys.path.insert(0, ".")
  import jax.numpy as jnp
  from p2v_jax import heads
  from p2v_jax import planners
  from p2v_jax.graph import Graph

  rng = np.random.default_rng(0)
  n, k, p, horizon, latent = 1000, 16, 500, 50, 64
  idx = np.stack([rng.choice(n, k, replace=False) for _ in range(n)])
  graph = Graph(idx=jnp.asarray(idx, jnp.int32),
                cost=jnp.asarray(rng.uniform(0.5, 1.5, (n, k)), jnp.float32),
                mask=jnp.ones((n, k), bool))
  emb = rng.normal(size=(n, latent)).astype(np.float32)
  starts = rng.integers(0, n, p)
  goals = rng.integers(0, n, p)
  cap = planners.NODE_COST_TABLE_MAX_NODES
  for head in ("l2", "mrn", "iqe"):
    distance = heads.get(head)
    walks, best = {}, {}
    for name, limit in (("head", 0), ("table", cap)):
      planners.NODE_COST_TABLE_MAX_NODES = limit
      walks[name] = planners.plan_walks("subgoal", graph, emb, starts, goals,
                                        distance=distance, horizon=horizon)
      times = []
      for _ in range(3):
        t0 = time.perf_counter()
        planners.plan_walks("subgoal", graph, emb, starts, goals,
                            distance=distance, horizon=horizon)
        times.append(time.perf_counter() - t0)
      best[name] = min(times)
    planners.NODE_COST_TABLE_MAX_NODES = cap
    same = np.array_equal(walks["head"], walks["table"])
    print(f"{head}: walks {'identical' if same else 'DIFFER'}; "
          f"{best['head']:.3f} s by the head, {best['table']:.3f} s with the "
          f"table ({best['table'] / best['head']:.2f}x)", flush=True)


if __name__ == "__main__":
  main()
