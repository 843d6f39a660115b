"""Single-query graph search that counts its work: Dijkstra and A*.

Paper Fig. 6 (right) compares planning cost as *node expansions*: how many
distinct nodes a planner pops from its frontier before it reaches the goal.
scipy's Dijkstra gives wall time but no counts and no early exit at a target,
so both searches are written out here over the graph's CSR arrays (numpy and
heapq, host side). A* takes any per-node heuristic h(n) ~ cost-to-go(n, goal)
-- for Plan2Vec, ||Phi(n) - Phi(g)|| -- which need not be admissible; the
path it returns is then checked against Dijkstra's, not assumed optimal.
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import heapq

import numpy as np
import scipy.sparse

from p2v_jax import graph as graph_lib


@dataclasses.dataclass(frozen=True)
class Csr:
  """Out-edges of node i: `indices[indptr[i]:indptr[i+1]]` with `cost`."""

  indptr: np.ndarray   # int64 [N + 1]
  indices: np.ndarray  # int32 [E]
  cost: np.ndarray     # float64 [E]

  @property
  def num_nodes(self) -> int:
    return len(self.indptr) - 1

  @classmethod
  def from_graph(cls, graph: graph_lib.Graph) -> Csr:
    src, dst, cost = graph_lib.edge_list(graph)
    # duplicates (same src, dst) keep their cheapest cost; scipy would sum
    indptr, indices, cost = graph_lib.unique_edges(src, dst, cost,
                                                   graph.num_nodes)
    return cls(indptr=indptr, indices=indices, cost=cost.astype(np.float64))

  def to_scipy(self) -> scipy.sparse.csr_matrix:
    n = self.num_nodes
    return scipy.sparse.csr_matrix((self.cost, self.indices, self.indptr),
                                   shape=(n, n))


@dataclasses.dataclass(frozen=True)
class SearchResult:
  path: list[int]      # start ... goal, empty when unreachable
  cost: float          # summed edge cost of `path` (inf when unreachable)
  expanded: int        # distinct nodes popped from the frontier

  @property
  def hops(self) -> int:
    return max(len(self.path) - 1, 0)


def _goal_mask(n: int, goal: int | np.ndarray) -> np.ndarray:
  if np.ndim(goal) == 0:
    mask = np.zeros(n, bool)
    mask[int(goal)] = True
    return mask
  mask = np.asarray(goal, bool)
  if mask.shape != (n,):
    raise ValueError(f"goal mask must have shape ({n},), got {mask.shape}")
  return mask


def astar(csr: Csr, start: int, goal: int | np.ndarray,
          heuristic: np.ndarray | None = None) -> SearchResult:
  """A* from `start` to `goal`; Dijkstra when `heuristic` is None.

  Args:
    goal: a node, or bool [N] marking every node that counts as arrival
      (e.g. the evaluator's goal region); the search stops at the first
      such node it pops.
    heuristic: float [N] estimates of cost-to-go to `goal` (h(goal) should
      be 0). Stops when the goal is popped, so with an admissible,
      consistent heuristic the path is optimal.
  """
  n = csr.num_nodes
  is_goal = _goal_mask(n, goal)
  h = np.zeros(n) if heuristic is None else np.asarray(heuristic, np.float64)
  if h.shape != (n,):
    raise ValueError(f"heuristic must have shape ({n},), got {h.shape}")
  dist = np.full(n, np.inf)
  dist[start] = 0.0
  parent = np.full(n, -1, np.int64)
  closed = np.zeros(n, bool)
  expanded = 0
  frontier = [(h[start], 0.0, start)]
  indptr, indices, cost = csr.indptr, csr.indices, csr.cost
  while frontier:
    _, g_cost, node = heapq.heappop(frontier)
    if closed[node]:
      continue
    closed[node] = True
    expanded += 1
    if is_goal[node]:
      path = [node]
      while parent[path[-1]] >= 0:
        path.append(int(parent[path[-1]]))
      return SearchResult(path[::-1], g_cost, expanded)
    lo, hi = indptr[node], indptr[node + 1]
    nbrs = indices[lo:hi]
    new = g_cost + cost[lo:hi]
    better = (new < dist[nbrs]) & ~closed[nbrs]
    nbrs, new = nbrs[better], new[better]
    dist[nbrs] = new
    parent[nbrs] = node
    for f, g, m in zip((new + h[nbrs]).tolist(), new.tolist(), nbrs.tolist()):
      heapq.heappush(frontier, (f, g, m))
  return SearchResult([], float("inf"), expanded)


def consistent_scale(csr: Csr, emb: np.ndarray) -> float:
  """The largest alpha for which alpha * ||emb[n] - emb[g]|| is consistent
  on every edge: min over edges of cost(u, v) / ||emb[u] - emb[v]||.

  Args:
    emb: float [N, D] node embeddings.
  """
  emb = np.asarray(emb, np.float64)
  if emb.ndim != 2 or emb.shape[0] != csr.num_nodes:
    raise ValueError(f"emb must have shape ({csr.num_nodes}, D), got "
                     f"{emb.shape}")
  src = np.repeat(np.arange(csr.num_nodes), np.diff(csr.indptr))
  jump = np.linalg.norm(emb[src] - emb[csr.indices], axis=1)
  moves = jump > 0
  if not moves.any():
    return float("inf")
  return float(np.min(csr.cost[moves] / jump[moves]))


def region_heuristic(emb: np.ndarray, goal: int, region: np.ndarray,
                     scale: float) -> np.ndarray:
  """h(n) = max(scale * ||emb[n] - emb[goal]|| - c, 0), float [N], with c
  the largest such term inside `region` (bool [N]), so h is 0 on every node
  that counts as arrival. Subtracting a constant and clipping at 0 keep a
  consistent heuristic consistent."""
  h = scale * np.linalg.norm(np.asarray(emb, np.float64) - emb[goal], axis=1)
  return np.maximum(h - h[np.asarray(region, bool)].max(initial=0.0), 0.0)


def greedy_descent(csr: Csr, start: int,
                   goal: int | np.ndarray | Callable[[int], bool],
                   heuristic: np.ndarray | Callable[[np.ndarray], np.ndarray],
                   horizon: int) -> SearchResult:
  """1-step greedy on `heuristic` (Plan2Vec's planner) as a counted search.

  Each step moves to the out-neighbour with the lowest h (the first of equal
  ones, as `plan2vec.greedy_step` on device); `expanded` counts the distinct
  nodes whose neighbours were looked at. The one host implementation of the
  greedy walk: `eval.planning_cost.host_walk` times it with callables.

  Args:
    goal: a node, or bool [N] marking the nodes that count as arrival, or
      `arrived(node) -> bool`, asked only of the nodes the walk reaches (an
      environment's done signal).
    heuristic: float [N] h of every node, or `h(nodes int32 [M]) -> float
      [M]`, called only on the current node's out-neighbours (what a timed
      planner computes, rather than h of every node up front).
    horizon: the most steps.
  """
  if callable(goal):
    arrived = goal
  else:
    arrived = _goal_mask(csr.num_nodes, goal).__getitem__
  h_of = heuristic if callable(heuristic) else heuristic.__getitem__
  indptr, indices, cost = csr.indptr, csr.indices, csr.cost
  node, path, total = start, [start], 0.0
  seen = set()
  for _ in range(horizon):
    if arrived(node):
      break
    seen.add(node)
    lo, hi = indptr[node], indptr[node + 1]
    if lo == hi:
      break
    k = lo + int(np.argmin(h_of(indices[lo:hi])))
    total += float(cost[k])
    node = int(indices[k])
    path.append(node)
  if not arrived(node):
    return SearchResult(path, float("inf"), len(seen))
  return SearchResult(path, total, len(seen))
