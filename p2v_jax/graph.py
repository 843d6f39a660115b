"""The learned graph: padded adjacency as a pytree, plus scipy views of it.

Node i's out-edges are `idx[i, :]` where `mask[i, :]`; `cost[i, k]` is the
learned step cost (the local-metric score, floored at `min_cost`). Padded
slots point at i itself with mask False, so gathers never go out of range.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
from flax import struct
import jax
import jax.numpy as jnp


@struct.dataclass
class Graph:
  idx: jax.Array    # int32 [N, K]
  cost: jax.Array   # float32 [N, K]
  mask: jax.Array   # bool [N, K]

  @property
  def num_nodes(self) -> int:
    return int(self.idx.shape[0])


def from_neighbors(idx: np.ndarray, score: np.ndarray, valid: np.ndarray,
                   min_cost: float = 0.05, cost_offset: float = 0.0) -> Graph:
  """Graph from `neighbors.search_neighbors` output (host arrays).

  Edge cost = max(score, min_cost) + cost_offset: a positive offset charges
  every hop, so value iteration prefers fewer, longer hops where the
  metric's scores are not additive along a path.
  """
  cost = np.where(valid, np.maximum(score, min_cost) + cost_offset, np.inf)
  return Graph(idx=jnp.asarray(idx, jnp.int32),
               cost=jnp.asarray(cost, jnp.float32),
               mask=jnp.asarray(valid, bool))


def symmetrize(idx: np.ndarray, score: np.ndarray, valid: np.ndarray,
               max_degree: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """Adds the reverse of every edge (the union of i->j and j->i).

  A pair scored from both sides keeps its lower score. Rows keep at most
  `max_degree` edges, lowest scores first (ties by node index). Host arrays
  in, host arrays out, in the layout of `neighbors.search_neighbors`; numpy
  over all edges at once.

  Args:
    idx: int [N, K] neighbours; score: float32 [N, K]; valid: bool [N, K].
    max_degree: D, the out slots of each row.

  Returns:
    idx int32 [N, D], score float32 [N, D], valid bool [N, D]; invalid
    slots point at the row's own node with an infinite score.
  """
  n, k = idx.shape
  rows = np.repeat(np.arange(n, dtype=np.int64), k).reshape(idx.shape)
  forward, back = rows[valid], idx[valid].astype(np.int64)
  src, dst = np.concatenate([forward, back]), np.concatenate([back, forward])
  sc = np.concatenate([score[valid], score[valid]])
  # By src, then dst, then score (two stable sorts, last key first); the
  # first edge of each (src, dst) run holds its lowest score.
  order = _stable_argsort(_sortable(sc))
  order = order[_stable_argsort(src[order] * n + dst[order])]
  src, dst, sc = src[order], dst[order], sc[order]
  first = np.ones(len(src), bool)
  first[1:] = (src[1:] != src[:-1]) | (dst[1:] != dst[:-1])
  src, dst, sc = src[first], dst[first], sc[first]
  # By src, then score; ties stay in dst order.
  order = _stable_argsort(_sortable(sc))
  order = order[_stable_argsort(src[order])]
  src, dst, sc = src[order], dst[order], sc[order]
  start = np.searchsorted(src, np.arange(n))
  slot = np.arange(len(src)) - start[src]
  keep = slot < max_degree
  out_idx = np.repeat(np.arange(n, dtype=np.int32)[:, None], max_degree, 1)
  out_score = np.full((n, max_degree), np.inf, np.float32)
  out_valid = np.zeros((n, max_degree), bool)
  out_idx[src[keep], slot[keep]] = dst[keep]
  out_score[src[keep], slot[keep]] = sc[keep]
  out_valid[src[keep], slot[keep]] = True
  return out_idx, out_score, out_valid


def _sortable(score: np.ndarray) -> np.ndarray:
  """int64 [E] keys in [0, 2^32) that order float32 `score` [E] as numpy
  sorts floats (-0.0 equal to 0.0, NaN last), equal exactly where the
  scores compare equal or are both NaN."""
  score = np.asarray(score, np.float32)
  bits = (score + np.float32(0.0)).view(np.uint32)  # -0.0 + 0.0 = 0.0
  bits = np.where(bits >> 31, ~bits, bits | np.uint32(1 << 31))
  return np.where(np.isnan(score), 2**32 - 1, bits.astype(np.int64))


def _stable_argsort(key: np.ndarray) -> np.ndarray:
  """`np.argsort(key, kind="stable")` of non-negative int64 keys [E]: one
  np.sort of key and position packed into an int64 where both fit (several
  times faster than the argsort), else the argsort itself."""
  shift = max(len(key) - 1, 1).bit_length()
  if (key.min(initial=0) < 0
      or int(key.max(initial=0)).bit_length() + shift > 63):
    return np.argsort(key, kind="stable")
  return np.sort((key << shift) | np.arange(len(key))) & ((1 << shift) - 1)


def edge_list(graph: Graph) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(src, dst, cost) of the valid edges, host arrays of length E."""
  idx, cost, mask = jax.device_get((graph.idx, graph.cost, graph.mask))
  src = np.repeat(np.arange(idx.shape[0]), idx.shape[1]).reshape(idx.shape)
  return src[mask], idx[mask], cost[mask]


def to_csr(graph: Graph, weights: str = "hops") -> scipy.sparse.csr_matrix:
  """Directed adjacency for scipy; weights 'hops' (1 per edge) or 'cost'."""
  src, dst, cost = edge_list(graph)
  if weights == "hops":
    data = np.ones(len(src), np.float64)
  elif weights == "cost":
    data = cost.astype(np.float64)
  else:
    raise ValueError(f"weights must be 'hops' or 'cost', got {weights!r}")
  n = graph.num_nodes
  # scipy would sum duplicate (src, dst) entries; a repeated slot is one
  # edge, at its cheapest cost
  indptr, indices, data = unique_edges(src, dst, data, n)
  return scipy.sparse.csr_matrix((data, indices, indptr), shape=(n, n))


def unique_edges(src: np.ndarray, dst: np.ndarray, weight: np.ndarray,
                 n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """CSR arrays of the edges (src, dst) with one edge per pair, at its
  least weight: indptr int64 [N + 1], indices int32 [E'] (ascending within
  each row), weight [E'].

  One stable argsort (`_stable_argsort`) of the int64 key src * N + dst: a
  three-key `np.lexsort` with the float weight took 0.3-1 s on a
  10 000-node graph's 1.1 M edges, about ten times this, and every scipy
  search on the graph pays it.
  """
  key = src.astype(np.int64) * n + dst
  order = _stable_argsort(key)
  key, weight = key[order], weight[order]
  first = np.ones(len(key), bool)
  first[1:] = key[1:] != key[:-1]
  starts = np.flatnonzero(first)
  if len(key):
    weight = np.minimum.reduceat(weight, starts)
  key = key[starts]
  indptr = np.zeros(n + 1, np.int64)
  np.cumsum(np.bincount(key // n, minlength=n), out=indptr[1:])
  return indptr, (key % n).astype(np.int32), weight


def summary(graph: Graph, traj_id: np.ndarray) -> dict[str, float | int]:
  """Nodes, edges, components and cross-trajectory edges of the graph."""
  src, dst, _ = edge_list(graph)
  csr = to_csr(graph)
  weak, _ = scipy.sparse.csgraph.connected_components(
      csr, directed=True, connection="weak")
  strong, labels = scipy.sparse.csgraph.connected_components(
      csr, directed=True, connection="strong")
  largest = np.bincount(labels).max() if len(labels) else 0
  degree = np.bincount(src, minlength=graph.num_nodes)
  return {
      "nodes": graph.num_nodes,
      "edges": len(src),
      "components": int(weak),
      "strong_components": int(strong),
      "largest_strong_component_fraction": float(largest / graph.num_nodes),
      "out_of_traj_edges": int(np.sum(traj_id[src] != traj_id[dst])),
      "mean_degree": float(degree.mean()),
      "max_degree_fraction": float(np.mean(degree == graph.idx.shape[1])),
  }


def hop_distances(graph: Graph, sources: np.ndarray) -> np.ndarray:
  """Fewest hops from each source to every node (BFS): float [S, N], inf if
  unreachable."""
  return scipy.sparse.csgraph.shortest_path(
      to_csr(graph), directed=True, unweighted=True,
      indices=np.asarray(sources))


def dijkstra_costs(graph: Graph, sources: np.ndarray) -> np.ndarray:
  """Least learned cost from each source to every node: float [S, N]."""
  return scipy.sparse.csgraph.dijkstra(
      to_csr(graph, "cost"), directed=True, indices=np.asarray(sources))
