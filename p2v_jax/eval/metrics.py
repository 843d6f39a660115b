"""Metrics beyond success rate (evaluation only: they read ground truth).

- `spl`: success weighted by path length (Anderson et al. 2018) with the
  fewest hops on the same learned graph as the reference length.
- `true_path_lengths`: shortest-path length through free space, estimated by
  Dijkstra on a ground-truth radius graph over the dataset's positions
  (walls are thicker than the radius, so no edge crosses one).
- `rank_correlation`: Spearman's rho between a learned distance and the true
  shortest-path length.
- `success_by_plan_length`: success rate binned by the optimal hop count.
"""

from __future__ import annotations

import itertools

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import scipy.spatial
import scipy.stats


def spl(success: np.ndarray, hops: np.ndarray,
        optimal_hops: np.ndarray) -> float:
  """mean_i S_i * l_i / max(p_i, l_i); hops of 0 count as 1 (start inside
  the goal region).

  Args:
    success: bool [P]; hops: int [P] walked (ignored where unsuccessful);
    optimal_hops: float [P] fewest hops on the graph.
  """
  success = np.asarray(success, bool)
  if success.shape != np.shape(hops) or success.shape != np.shape(
      optimal_hops):
    raise ValueError("success, hops and optimal_hops must have one shape")
  if success.size == 0:
    return float("nan")
  opt = np.maximum(np.asarray(optimal_hops, np.float64), 1)
  walked = np.maximum(np.asarray(hops, np.float64), 1)
  ratio = np.zeros(success.shape)
  ok = success & np.isfinite(opt)
  ratio[ok] = opt[ok] / np.maximum(walked[ok], opt[ok])
  return float(ratio.mean())


def true_path_lengths(pos: np.ndarray, sources: np.ndarray,
                      radius: float) -> np.ndarray:
  """Free-space shortest-path lengths from `sources` to every node.

  Dijkstra on the graph joining positions closer than `radius` (Euclidean
  edge lengths). Uses ground truth: evaluation and figures only.

  Returns:
    float64 [S, N]; inf where the radius graph leaves nodes unconnected.
  """
  tree = scipy.spatial.cKDTree(pos)
  pairs = tree.query_pairs(radius, output_type="ndarray")
  length = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
  n = len(pos)
  mat = scipy.sparse.coo_matrix(
      (np.maximum(length, 1e-9), (pairs[:, 0], pairs[:, 1])),
      shape=(n, n)).tocsr()
  return scipy.sparse.csgraph.dijkstra(mat, directed=False,
                                       indices=np.asarray(sources))


def rank_correlation(learned: np.ndarray, true: np.ndarray) -> float:
  """Spearman's rho over the finite entries of two same-shaped arrays."""
  learned, true = np.ravel(learned), np.ravel(true)
  if learned.shape != true.shape:
    raise ValueError(f"shapes differ: {learned.shape} vs {true.shape}")
  keep = np.isfinite(learned) & np.isfinite(true)
  if keep.sum() < 3:
    return float("nan")
  return float(scipy.stats.spearmanr(learned[keep], true[keep]).statistic)


def success_by_plan_length(success: np.ndarray, optimal_hops: np.ndarray,
                           edges: tuple[int, ...] = (0, 2, 4, 8, 16, 32, 64)
                           ) -> list[dict[str, float]]:
  """Success rate per bin [lo, hi) of the optimal hop count; empty bins are
  left out. Rows {"min_hops", "max_hops", "episodes", "success_rate"}."""
  success = np.asarray(success, bool)
  opt = np.asarray(optimal_hops, np.float64)
  rows = []
  for lo, hi in itertools.pairwise(edges):
    sel = (opt >= lo) & (opt < hi)
    if sel.any():
      rows.append({"min_hops": lo, "max_hops": hi, "episodes": int(sel.sum()),
                   "success_rate": float(success[sel].mean())})
  return rows
