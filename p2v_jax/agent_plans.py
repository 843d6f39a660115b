"""Host-side plans on the learned graph for the closed-loop agent
(p2v_jax/agent.py): next hops and costs-to-go toward goal nodes (Dijkstra
over the learned edge costs), cut edges, and the strongly connected
nodes the agent may stand on."""

from __future__ import annotations

import jax
import numpy as np
import scipy.sparse.csgraph

from p2v_jax import graph as graph_lib
from p2v_jax.graph import Graph


def next_hops(graph: Graph, goal_nodes: np.ndarray) -> np.ndarray:
  """For each goal node, every node's next hop on a least-cost path to it.

  Dijkstra over the reversed learned graph (edge costs `graph.cost`) from
  each distinct goal node. Nodes that cannot reach the goal get -1 (the
  agent then walks greedy on Phi). The goal node maps to itself.

  Args:
    graph: the learned graph, N nodes, K slots.
    goal_nodes: int [B].

  Returns:
    int32 [B, N].
  """
  unique, inverse, dist = _costs_to_goals(graph, goal_nodes)
  idx, cost, mask = jax.device_get((graph.idx, graph.cost, graph.mask))
  tables = np.empty((len(unique), graph.num_nodes), np.int32)
  for row, goal in enumerate(unique):
    tables[row] = _hops_toward(idx, cost, mask, dist[row], goal)
  return tables[inverse]


def _hops_toward(idx: np.ndarray, cost: np.ndarray, mask: np.ndarray,
                 dist: np.ndarray, goal: int) -> np.ndarray:
  """int32 [N] next hops toward `goal` given every node's least cost to
  it, dist [N] (inf: unreachable, hop -1); host graph arrays [N, K]."""
  via = np.where(mask, cost + dist[idx], np.inf)  # [N, K]
  best = np.argmin(via, axis=1)
  hop = idx[np.arange(len(idx)), best].astype(np.int32)
  hop[~np.isfinite(dist)] = -1
  hop[goal] = goal
  return hop


def without_edges(graph: Graph, edges) -> Graph:
  """`graph` with the directed edges `edges` ((src, dst) node pairs)
  masked out: a plan that keeps failing on an edge (a wall the local
  metric did not see) stops using it. Host arrays."""
  idx, mask = np.asarray(graph.idx), np.array(graph.mask)
  for src, dst in edges:
    mask[src] &= idx[src] != dst
  return graph.replace(mask=mask)


def lookahead_edges(table: np.ndarray, node: int, lookahead: int
                    ) -> list[tuple[int, int]]:
  """The edges a plan (`table` int [N] next hops) walks from `node` in
  `lookahead` hops: where the agent heads for its waypoint."""
  edges = []
  for _ in range(lookahead):
    nxt = int(table[node])
    if nxt < 0 or nxt == node:
      break
    edges.append((node, nxt))
    node = nxt
  return edges


def largest_component(graph: Graph) -> np.ndarray:
  """bool [N]: the nodes of the graph's largest strongly connected
  component, the only ones from which every other can be planned to."""
  _, label = scipy.sparse.csgraph.connected_components(
      graph_lib.to_csr(graph), directed=True, connection="strong")
  return label == np.argmax(np.bincount(label))


def _costs_to_goals(graph: Graph, goal_nodes: np.ndarray):
  """(distinct goals [U], inverse [B], least cost to each [U, N])."""
  goal_nodes = np.asarray(goal_nodes, np.int64)
  unique, inverse = np.unique(goal_nodes, return_inverse=True)
  reverse = graph_lib.to_csr(graph, "cost").T.tocsr()
  dist = scipy.sparse.csgraph.dijkstra(reverse, directed=True,
                                       indices=unique)
  return unique, inverse, dist


def costs_to_go(graph: Graph, goal_nodes: np.ndarray) -> np.ndarray:
  """float32 [B, N]: each node's least learned cost to each goal node
  (inf where there is no path)."""
  _, inverse, dist = _costs_to_goals(graph, goal_nodes)
  return dist.astype(np.float32)[inverse]
