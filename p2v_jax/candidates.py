"""Graphs over large node sets: nearest-observation candidates, the
prefilter + rerank search, its recall against the exact search, and covers
of a node set.

`neighbors.search_neighbors` scores all N^2 pairs, which is the paper's
search and right up to ~10^4 nodes. Past that, each node's candidates are
its nearest observations (a k-d tree for low-dimensional states), the local
metric rescores only those, and `neighbors.rerank` keeps the edges;
`coverage_subset` thins a dense node set to a cover under the metric.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.spatial

from p2v_jax.local_metric import LocalMetric
from p2v_jax.neighbors import pixel_candidates, rerank, score_candidates


def nearest_candidates(obs: np.ndarray, num_candidates: int,
                       pool: int = 1) -> np.ndarray:
  """The `num_candidates` nearest observations (L2, self excluded): int32
  [N, M]. Low-dimensional states (ndim 2, D <= 16) go through a k-d tree
  (scipy cKDTree: O(N log N), where the matrix-product search is
  O(N^2)); everything else through
  `pixel_candidates`."""
  if obs.ndim == 2 and obs.shape[1] <= 16:
    tree = scipy.spatial.cKDTree(np.asarray(obs, np.float64))
    _, idx = tree.query(obs, k=num_candidates + 1, workers=-1)
    idx = np.asarray(idx).reshape(len(obs), -1)
    own = idx == np.arange(len(obs))[:, None]
    # drop each row's own index (or, among exact duplicates, the last slot)
    drop = np.where(own.any(1), own.argmax(1), num_candidates)
    keep = np.ones_like(idx, bool)
    keep[np.arange(len(obs)), drop] = False
    return idx[keep].reshape(len(obs), num_candidates).astype(np.int32)
  return pixel_candidates(obs, num_candidates, pool=pool)


def candidate_neighbors(metric: LocalMetric, params, obs: np.ndarray,
                        forced: np.ndarray, *, num_candidates: int,
                        num_neighbors: int, radius: float,
                        pool: int = 1) -> dict[str, np.ndarray]:
  """Prefilter + rerank: the `num_candidates` nearest observations of each
  node (L2, `pixel_candidates`), scored by the local metric (each pair
  once) and kept by `rerank`. Costs O(N M) metric calls where
  `search_neighbors` costs O(N^2): the way to a graph over 10^5 nodes.

  Returns:
    dict of idx int32 [N, K], score float32 [N, K], valid bool [N, K] and
    `seconds`, as `search_neighbors`.
  """
  start = time.perf_counter()
  cand = nearest_candidates(obs, min(num_candidates, len(obs) - 1),
                            pool=pool)
  scores = score_candidates(metric, params, obs, cand, once_per_pair=True)
  out = rerank(cand, scores, forced, num_neighbors=num_neighbors,
               radius=radius)
  out["seconds"] = time.perf_counter() - start
  return out


def coverage_subset(cand: np.ndarray, scores: np.ndarray, threshold: float,
                    seed: int) -> np.ndarray:
  """A greedy cover of the nodes under the local metric: visiting nodes in
  a seeded random order, a node is kept unless a kept node among its
  candidates scores below `threshold` against it (an epsilon-net on the
  candidate graph). Sorted int64 indices of the kept nodes.

  Args:
    cand: int [N, M] candidates of each node (e.g. `pixel_candidates`).
    scores: float [N, M] their local-metric scores.
  """
  n = len(cand)
  close = np.where(scores < threshold, cand, -1)
  kept = np.zeros(n + 1, bool)  # slot n stays False: the "-1" sentinel
  close[close < 0] = n
  for i in np.random.default_rng(seed).permutation(n):
    if not kept[close[i]].any():
      kept[i] = True
  return np.nonzero(kept[:n])[0]


def edge_recall(found_idx: np.ndarray, found_valid: np.ndarray,
                exact_idx: np.ndarray, exact_valid: np.ndarray) -> float:
  """Fraction of the exact search's edges (rows given) that `found` has.

  Row r of `found` is compared with row r of `exact` (as many rows as the
  shorter has); an edge listed twice in a row counts once.

  Args:
    found_idx, found_valid: [R, K] neighbours found and their mask.
    exact_idx, exact_valid: [R, K'] the exact search's.
  """
  rows = min(len(found_idx), len(exact_idx))
  edges = []  # (row, node) int64 pairs of the valid slots
  for idx, valid in ((found_idx, found_valid), (exact_idx, exact_valid)):
    idx, valid = np.asarray(idx)[:rows], np.asarray(valid, bool)[:rows]
    row = np.broadcast_to(np.arange(rows)[:, None], idx.shape)
    edges.append((row[valid].astype(np.int64), idx[valid].astype(np.int64)))
  nodes = np.concatenate([node for _, node in edges])
  lo = nodes.min(initial=0)
  span = nodes.max(initial=0) - lo + 1
  found, exact = (np.unique(row * span + node - lo) for row, node in edges)
  hit = np.intersect1d(exact, found, assume_unique=True).size
  return hit / max(exact.size, 1)
