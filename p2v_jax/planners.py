"""Planners on the learned graph that read costs from a distance head.

Four ways to walk from a start node toward a goal, every cost from the
learned head d(a, b) (`heads.py`) on node embeddings Phi, plus the graph's
own edge costs where a planner sums a path; ground truth is never read:

- "greedy": move to the valid neighbour n of lowest d(Phi(n), g), the step
  of `plan2vec.greedy_step` (Plan2Vec's planner, `planning.greedy_walks`);
- "lookahead": look at every path of 1..k hops along valid edges and move
  to the first hop of the one of lowest summed edge cost + d(end, g);
- "astar": host A* (`graph_search.astar`) with heuristic d(Phi(n), g);
- "subgoal": pick the node w that best splits the remaining cost,
  argmin_w max(d(x, w), d(w, g)), and take one greedy step toward it.

The device planners run all walks at once: the per-walk choice is vmapped
over walks inside one `lax.scan` over the horizon, jitted with the head and
the horizon static. A walk that reaches its goal node stays there. The goal
may instead be an embedding that is no node (`goal_emb`, e.g. a held-out
goal frame); walks then never stop early.
"""

from __future__ import annotations

from collections.abc import Callable
import functools

import jax
import jax.numpy as jnp
import numpy as np

from p2v_jax import graph_search
from p2v_jax import heads
from p2v_jax.graph import Graph
from p2v_jax.plan2vec import greedy_step

PLANNERS = ("greedy", "lookahead", "astar", "subgoal")

# The most paths a lookahead step enumerates (K ** lookahead).
MAX_LOOKAHEAD_PATHS = 2**16

# choose(node [] int32, goal_node [] int32, to_goal [N]) -> [] int32
Choice = Callable[[jax.Array, jax.Array, jax.Array], jax.Array]


def _check_choice(node_emb, node, goal_node, to_goal, name: str) -> None:
  if (node_emb.ndim != 2 or node.ndim != 0 or goal_node.ndim != 0
      or to_goal.shape != node_emb.shape[:1]):
    raise ValueError(f"{name} expects node_emb [N, d], node [], goal_node [] "
                     f"and to_goal [N], got {node_emb.shape}, {node.shape}, "
                     f"{goal_node.shape}, {to_goal.shape}")


def greedy_choice(graph: Graph, node_emb: jax.Array, node: jax.Array,
                  goal_node: jax.Array, to_goal: jax.Array, *,
                  distance: heads.Distance) -> jax.Array:
  """One greedy step: the valid neighbour of lowest d(Phi(n), goal).

  Args:
    graph: the graph, [N, K] arrays.
    node_emb: float [N, d] Phi of every node.
    node: [] int32 the current node.
    goal_node: [] int32 the goal node, or -1 when the goal is no node.
    to_goal: float [N] d(Phi(n), goal) of every node (`goal_costs`).
    distance: the head (unused: the costs are in `to_goal`).

  Returns:
    [] int32 the next node: `node` at the goal; the first slot of equal
    costs; `graph.idx[node, 0]` (the node itself) with no valid edge.
  """
  del distance
  _check_choice(node_emb, node, goal_node, to_goal, "greedy_choice")
  cand = graph.idx[node]
  nxt = greedy_step(cand, graph.mask[node], to_goal[cand])
  return jnp.where(node == goal_node, node, nxt)


def lookahead_choice(graph: Graph, node_emb: jax.Array, node: jax.Array,
                     goal_node: jax.Array, to_goal: jax.Array, *,
                     distance: heads.Distance, depth: int) -> jax.Array:
  """One lookahead step: the first hop of the best path of 1..depth hops.

  Every path of h = 1..depth hops from `node` along valid edges is
  enumerated (K + K^2 + ... + K^depth of them, as fixed-size arrays); a
  path's value is its summed `graph.cost` plus d(Phi(end), goal), read
  from `to_goal`.

  Args: as `greedy_choice`, plus `depth`, the most hops (static, >= 1).

  Returns:
    [] int32 the first hop of the path of lowest value (ties: fewer hops,
    then the first slots); `node` at the goal or with no valid path.
  """
  del distance
  _check_choice(node_emb, node, goal_node, to_goal, "lookahead_choice")
  first = graph.idx[node]                   # [K]
  k = first.shape[0]
  ends, total, valid = first, graph.cost[node], graph.mask[node]
  values, first_hops = [], []
  for hops in range(1, depth + 1):
    if hops > 1:  # extend every path by every slot of its end: [K^hops]
      total = (total[:, None] + graph.cost[ends]).reshape(-1)
      valid = (valid[:, None] & graph.mask[ends]).reshape(-1)
      ends = graph.idx[ends].reshape(-1)
    values.append(jnp.where(valid, total + to_goal[ends], jnp.inf))
    # path i of this level starts with slot i // K^(hops - 1)
    first_hops.append(jnp.repeat(first, k**(hops - 1)))
  values = jnp.concatenate(values)
  best = jnp.argmin(values)
  nxt = jnp.where(jnp.isfinite(values[best]),
                  jnp.concatenate(first_hops)[best], node)
  return jnp.where(node == goal_node, node, nxt)


def subgoal_choice(x_emb: jax.Array, goal_emb: jax.Array,
                   node_emb: jax.Array, distance: heads.Distance,
                   exclude: jax.Array, to_goal: jax.Array | None = None,
                   from_x: jax.Array | None = None) -> jax.Array:
  """The node that best splits the cost from x to the goal.

  Args:
    x_emb: float [d] the current embedding.
    goal_emb: float [d] the goal's embedding.
    node_emb: float [N, d] Phi of every node.
    distance: the head.
    exclude: bool [N] nodes that may not be chosen (the current node).
    to_goal: float [N] d(Phi(w), goal) if already computed (`goal_costs`).
    from_x: float [N] d(x, Phi(w)) if already computed (a row of
      `node_cost_table` when x is a node).

  Returns:
    [] int32 argmin over w of max(d(x, Phi(w)), d(Phi(w), goal)), the
    first of equal ones; 0 if every node is excluded.
  """
  if (x_emb.ndim != 1 or goal_emb.shape != x_emb.shape or node_emb.ndim != 2
      or node_emb.shape[1:] != x_emb.shape
      or exclude.shape != node_emb.shape[:1]):
    raise ValueError(f"subgoal_choice expects x_emb [d], goal_emb [d], "
                     f"node_emb [N, d] and exclude [N], got {x_emb.shape}, "
                     f"{goal_emb.shape}, {node_emb.shape}, {exclude.shape}")
  if to_goal is None:
    to_goal = heads.to_goal(distance, node_emb, goal_emb)
  if from_x is None:
    from_x = heads.from_source(distance, x_emb, node_emb)
  split = jnp.maximum(from_x, to_goal)
  return jnp.argmin(jnp.where(exclude, jnp.inf, split)).astype(jnp.int32)


def subgoal_step(graph: Graph, node_emb: jax.Array, node: jax.Array,
                 goal_node: jax.Array, to_goal: jax.Array, *,
                 distance: heads.Distance,
                 node_costs: jax.Array | None = None) -> jax.Array:
  """One subgoal step: a greedy step toward `subgoal_choice`'s node w.

  Args and returns as `greedy_choice`; the step goes straight to the goal
  node when it is a valid neighbour, and w is never the current node.
  `node_costs` float [N, N] (`node_cost_table`), if given, supplies
  d(Phi(node), Phi(w)) as its row `node` instead of the head.
  """
  _check_choice(node_emb, node, goal_node, to_goal, "subgoal_step")
  exclude = jnp.arange(node_emb.shape[0]) == node
  x_emb = node_emb[node]  # (goal_emb is unread when to_goal is given)
  from_x = None if node_costs is None else node_costs[node]
  w = subgoal_choice(x_emb, x_emb, node_emb, distance, exclude, to_goal,
                     from_x)
  cand, mask = graph.idx[node], graph.mask[node]
  toward_w = greedy_step(cand, mask,
                         heads.to_goal(distance, node_emb[cand], node_emb[w]))
  goal_adjacent = jnp.any(mask & (cand == goal_node))
  nxt = jnp.where(goal_adjacent, goal_node, toward_w)
  return jnp.where(node == goal_node, node, nxt)


# The most nodes `node_cost_table` is made for: N^2 float32 costs, 256 MiB.
NODE_COST_TABLE_MAX_NODES = 8192


@functools.partial(jax.jit, static_argnames=("distance", "rows_per_block"))
def node_cost_table(node_emb: jax.Array, distance: heads.Distance,
                    rows_per_block: int = 32) -> jax.Array:
  """d(Phi(v), Phi(w)) of every pair of nodes: [N, d] -> float32 [N, N]
  (row v, column w), `rows_per_block` rows at a time so a head's
  per-pair intermediates stay O(rows_per_block N). Made once for a fixed
  Phi, it turns the subgoal planner's d(x, w) over every node into a row
  lookup; callers keep N <= NODE_COST_TABLE_MAX_NODES."""
  if node_emb.ndim != 2:
    raise ValueError(f"node_cost_table expects node_emb [N, d], got "
                     f"{node_emb.shape}")
  return jax.lax.map(lambda v: heads.from_source(distance, v, node_emb),
                     node_emb, batch_size=rows_per_block)


def goal_costs(node_emb: jax.Array, goal_emb: jax.Array,
               distance: heads.Distance) -> jax.Array:
  """d(Phi(n), goal_p) of every node for every walk: [N, d], [P, d] ->
  [P, N], computed once per call of the walks."""
  return jax.vmap(lambda g: heads.to_goal(distance, node_emb, g))(goal_emb)


def _scan_walks(choose: Choice, starts: jax.Array, goal_nodes: jax.Array,
                to_goal: jax.Array, horizon: int) -> jax.Array:
  """`choose` vmapped over walks, scanned over the horizon: int32
  [P, horizon + 1], column 0 the starts; to_goal float [P, N]."""
  batched = jax.vmap(choose)

  def step(nodes, _):
    return batched(nodes, goal_nodes, to_goal), nodes

  last, visited = jax.lax.scan(step, starts, None, length=horizon)
  return jnp.concatenate([visited, last[None]]).T


@functools.partial(jax.jit, static_argnames=("distance", "horizon"))
def greedy_walks(graph: Graph, node_emb: jax.Array, starts: jax.Array,
                 goal_nodes: jax.Array, goal_emb: jax.Array, *,
                 distance: heads.Distance, horizon: int) -> jax.Array:
  """Greedy walks: int32 [P, horizon + 1]. starts, goal_nodes int32 [P]
  (-1: the goal is no node); goal_emb float [P, d]."""
  choose = functools.partial(greedy_choice, graph, node_emb,
                             distance=distance)
  return _scan_walks(choose, starts, goal_nodes,
                     goal_costs(node_emb, goal_emb, distance), horizon)


@functools.partial(jax.jit,
                   static_argnames=("distance", "horizon", "lookahead"))
def lookahead_walks(graph: Graph, node_emb: jax.Array, starts: jax.Array,
                    goal_nodes: jax.Array, goal_emb: jax.Array, *,
                    distance: heads.Distance, horizon: int,
                    lookahead: int) -> jax.Array:
  """Lookahead walks (`lookahead_choice` of depth `lookahead`), arguments
  as `greedy_walks`."""
  choose = functools.partial(lookahead_choice, graph, node_emb,
                             distance=distance, depth=lookahead)
  return _scan_walks(choose, starts, goal_nodes,
                     goal_costs(node_emb, goal_emb, distance), horizon)


@functools.partial(jax.jit, static_argnames=("distance", "horizon"))
def subgoal_walks(graph: Graph, node_emb: jax.Array, starts: jax.Array,
                  goal_nodes: jax.Array, goal_emb: jax.Array, *,
                  distance: heads.Distance, horizon: int,
                  node_costs: jax.Array | None = None) -> jax.Array:
  """Subgoal walks (`subgoal_step`), arguments as `greedy_walks`; O(P N)
  head evaluations per step, or O(P N) lookups in `node_costs` float
  [N, N] (`node_cost_table`) when given."""
  choose = functools.partial(subgoal_step, graph, node_emb,
                             distance=distance, node_costs=node_costs)
  return _scan_walks(choose, starts, goal_nodes,
                     goal_costs(node_emb, goal_emb, distance), horizon)


_goal_costs = jax.jit(goal_costs, static_argnames=("distance",))


def astar_walks(graph: Graph, node_emb: jax.Array, starts: np.ndarray,
                goal_nodes: np.ndarray, goal_emb: jax.Array, *,
                distance: heads.Distance, horizon: int) -> np.ndarray:
  """A* walks on the host: int32 [P, horizon + 1], arguments as
  `greedy_walks`.

  Walk p is A*'s path from starts[p] to its goal node over `graph.cost`
  with heuristic h[n] = d(Phi(n), goal_emb[p]), cut to horizon + 1 nodes
  and padded with its last node; the start repeated if no path exists.
  When goal_nodes[p] is -1 (the goal is no node), A*'s goal is the node of
  lowest h and h is shifted down by that lowest value, so h(goal) = 0 (a
  constant shift keeps a consistent heuristic consistent).
  """
  csr = graph_search.Csr.from_graph(graph)
  starts, goal_nodes = np.asarray(starts), np.asarray(goal_nodes)
  walks = np.empty((len(starts), horizon + 1), np.int32)
  heuristics = np.asarray(_goal_costs(node_emb, goal_emb, distance=distance),
                          np.float64)  # [P, N], one device call
  for p, (start, goal) in enumerate(zip(starts.tolist(),
                                        goal_nodes.tolist())):
    h = heuristics[p]
    if goal < 0:
      goal = int(np.argmin(h))
      h = h - h[goal]
    path = graph_search.astar(csr, start, goal, h).path[:horizon + 1]
    path = path or [start]
    walks[p, :len(path)] = path
    walks[p, len(path):] = path[-1]
  return walks


def plan_walks(planner: str, graph: Graph, node_emb, starts, goals, *,
               distance: heads.Distance, horizon: int, lookahead: int = 2,
               goal_emb=None) -> np.ndarray:
  """Walks for P (start, goal) pairs on `graph` by `planner` (PLANNERS).

  Args:
    planner: "greedy", "lookahead", "astar" or "subgoal" (module docstring).
    graph: the graph, [N, K] arrays.
    node_emb: float [N, d] Phi of every node.
    starts: int [P] start nodes.
    goals: int [P] goal nodes; ignored (may be None) when `goal_emb` is
      given.
    distance: the head, `heads.get(name)`; static, so pass the same object
      to reuse a compiled walk.
    horizon: the steps of every walk (>= 0).
    lookahead: the most hops a "lookahead" step looks at (>= 1).
    goal_emb: float [P, d] or None: the goal of walk p is the embedding
      goal_emb[p] (a goal frame that is no node); walks then never stop at
      a goal, and "astar" aims at the node of lowest d(Phi(n), goal_emb[p]).

  Returns:
    int32 [P, horizon + 1] node ids, column 0 the start; every move follows
    a valid edge, and a walk that reaches its goal node stays there.
  """
  if planner not in PLANNERS:
    raise ValueError(f"planner must be one of {PLANNERS}, got {planner!r}")
  if horizon < 0:
    raise ValueError(f"horizon must be >= 0, got {horizon}")
  node_emb = jnp.asarray(node_emb, jnp.float32)
  n, k = graph.idx.shape
  if node_emb.ndim != 2 or node_emb.shape[0] != n:
    raise ValueError(f"node_emb must be [N={n}, d], got {node_emb.shape}")
  starts = np.asarray(starts)
  if starts.ndim != 1:
    raise ValueError(f"starts must be [P], got {starts.shape}")
  if starts.size and (starts.min() < 0 or starts.max() >= n):
    raise ValueError(f"starts must be node ids in [0, {n})")
  if goal_emb is None:
    goal_nodes = np.asarray(goals)
    if goal_nodes.shape != starts.shape:
      raise ValueError(f"goals must be [P={len(starts)}], got "
                       f"{goal_nodes.shape}")
    if goal_nodes.size and (goal_nodes.min() < 0 or goal_nodes.max() >= n):
      raise ValueError(f"goals must be node ids in [0, {n})")
    goal_nodes = goal_nodes.astype(np.int32)
    goal_emb = node_emb[jnp.asarray(goal_nodes)]
  else:
    goal_emb = jnp.asarray(goal_emb, jnp.float32)
    if goal_emb.shape != (len(starts), node_emb.shape[1]):
      raise ValueError(f"goal_emb must be [P={len(starts)}, "
                       f"d={node_emb.shape[1]}], got {goal_emb.shape}")
    goal_nodes = np.full(len(starts), -1, np.int32)
  starts = starts.astype(np.int32)
  if planner == "astar":
    return astar_walks(graph, node_emb, starts, goal_nodes, goal_emb,
                       distance=distance, horizon=horizon)
  args = (graph, node_emb, jnp.asarray(starts), jnp.asarray(goal_nodes),
          goal_emb)
  if planner == "greedy":
    walks = greedy_walks(*args, distance=distance, horizon=horizon)
  elif planner == "subgoal":
    # the table costs N^2 head calls once; the walks call it P N a step
    table = (node_cost_table(node_emb, distance)
             if n <= NODE_COST_TABLE_MAX_NODES and len(starts) * horizon >= n
             else None)
    walks = subgoal_walks(*args, distance=distance, horizon=horizon,
                          node_costs=table)
  else:
    if lookahead < 1:
      raise ValueError(f"lookahead must be >= 1, got {lookahead}")
    if k**lookahead > MAX_LOOKAHEAD_PATHS:
      raise ValueError(f"lookahead={lookahead} enumerates K**lookahead = "
                       f"{k}**{lookahead} paths per step, over "
                       f"{MAX_LOOKAHEAD_PATHS}; lower lookahead")
    walks = lookahead_walks(*args, distance=distance, horizon=horizon,
                            lookahead=lookahead)
  return np.asarray(walks, np.int32)
