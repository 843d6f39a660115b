"""How much feasible-only success the rope column allows at all
(evaluation only: rope segments are ground truth).

For one rope run's workdir (its dataset.npz, config.json and graph.npz),
builds the ground-truth one-poke graph (an edge wherever two frames' ropes
are within the hop-feasibility rule's distance, eval/feasibility.py
`rope_rule`) and scores its 500 clean-v1 pairs: the share whose goal
region (eval.success_rule "step_quantile") is reachable from the start by
feasible hops within the horizon. Then the same through the learned
graph's edges that are feasible only, for each run given.

  python ceiling.py RUN_DIR [RUN_DIR ...]   (rope runs' workdirs, one dataset)
"""
import json
import os
import sys

import ml_collections
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

from p2v_jax.data.dataset import TrajectoryDataset
from p2v_jax.eval import clean_v1, feasibility


def feasible_pairs(segments: np.ndarray, max_distance: float,
                   chunk: int = 64) -> tuple[np.ndarray, np.ndarray]:
  """(rows, cols) of every ordered pair of distinct frames within
  max_distance (mean distance over corresponding segments)."""
  rows, cols = [], []
  for lo in range(0, len(segments), chunk):
    block = segments[lo:lo + chunk, None]  # [C, 1, S, 2]
    d = np.linalg.norm(block - segments[None], axis=-1).mean(-1)  # [C, N]
    r, c = np.nonzero(d <= max_distance)
    keep = r + lo != c
    rows.append(r[keep] + lo)
    cols.append(c[keep])
  return np.concatenate(rows), np.concatenate(cols)


def reachable_share(n: int, rows: np.ndarray, cols: np.ndarray,
                    pairs: np.ndarray, in_goal: np.ndarray,
                    horizon: int) -> float:
  """Share of (start, goal) pairs with a node of the goal region within
  `horizon` hops of the start (in_goal bool [P, N])."""
  adjacency = csr_matrix((np.ones(len(rows), np.float32), (rows, cols)),
                         shape=(n, n))
  hops = shortest_path(adjacency, indices=pairs[:, 0], unweighted=True)
  return float(np.mean([(h[g] <= horizon).any()
                        for h, g in zip(hops, in_goal)]))


def main():
  runs = sys.argv[1:]
  with open(os.path.join(runs[0], "config.json")) as f:
    config = ml_collections.ConfigDict(json.load(f))
  ds = TrajectoryDataset.load(os.path.join(runs[0], "dataset.npz"))
  truth, radius, pairs = clean_v1.scoring_setup(config.eval, ds)
  rule = feasibility.rope_rule(ds.segments, ds.next_index())
  in_goal = np.stack([feasibility.truth_distance(
      truth, truth[g][None].repeat(len(truth), 0)) <= radius
                      for g in pairs[:, 1]])
  rows, cols = feasible_pairs(truth, rule.max_distance)
  horizon = int(config.eval.horizon)
  out = {"frames": ds.num_frames, "pairs": len(pairs), "horizon": horizon,
         "one_poke_distance": rule.max_distance, "success_radius": radius,
         "true_one_poke_edges": len(rows),
         "true_one_poke_ceiling": reachable_share(ds.num_frames, rows, cols,
                                                  pairs, in_goal, horizon),
         "runs": {}}
  for run in runs:
    other = TrajectoryDataset.load(os.path.join(run, "dataset.npz"))
    if not np.array_equal(other.segments, ds.segments):
      raise ValueError(f"{run}: another dataset than {runs[0]}'s")
    with np.load(os.path.join(run, "graph.npz"), allow_pickle=False) as g:
      idx, valid = g["idx"], g["valid"]
    src = np.repeat(np.arange(len(idx)), idx.shape[1])[valid.ravel()]
    dst = idx.ravel()[valid.ravel()]
    ok = feasibility.truth_distance(truth[src], truth[dst]) <= (
        rule.max_distance)
    out["runs"][run] = {
        "learned_edges": len(src), "learned_feasible_edges": int(ok.sum()),
        "learned_feasible_ceiling": reachable_share(
            ds.num_frames, src[ok], dst[ok], pairs, in_goal, horizon)}
  print(json.dumps(out, indent=1))


if __name__ == "__main__":
  main()
