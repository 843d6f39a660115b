"""Planners on the learned graph and the `clean-v1` evaluation (BUILD.md).

The greedy planner walks the graph: each step it moves to the neighbour
with the lowest goal cost (for Plan2Vec, ||Phi(n) - Phi(g)||), the one step
`plan2vec.greedy_step` vmapped over walks. Walks run for all test pairs at
once inside one `lax.scan` over the horizon. Ground truth (`pos`) is read
here only to score episodes, as an environment's success signal would.
"""

from __future__ import annotations

from collections.abc import Callable
import functools

import jax
import jax.numpy as jnp
import numpy as np

from p2v_jax import graph as graph_lib
from p2v_jax.graph import Graph
from p2v_jax.plan2vec import greedy_step, safe_norm

# goal_cost(candidates int32 [P, K], goals int32 [P], aux) -> float32 [P, K]
GoalCost = Callable[[jax.Array, jax.Array, jax.Array], jax.Array]


def embedding_cost(cand: jax.Array, goals: jax.Array,
                   node_emb: jax.Array) -> jax.Array:
  """||Phi(n) - Phi(g)|| for each candidate n: [P, K]."""
  return safe_norm(node_emb[cand] - node_emb[goals][:, None])


@functools.partial(jax.jit, static_argnames=("goal_cost", "horizon"))
def greedy_walks(graph: Graph, aux: jax.Array, starts: jax.Array,
                 goals: jax.Array, *, goal_cost: GoalCost,
                 horizon: int) -> jax.Array:
  """Greedy walks for P (start, goal) pairs: int32 [P, horizon + 1] nodes.

  `aux` is what `goal_cost` needs besides the nodes (embeddings,
  positions, ...), passed as an argument so a new value does not recompile.
  """

  def step(nodes, _):
    cand = graph.idx[nodes]
    nxt = jax.vmap(greedy_step)(cand, graph.mask[nodes],
                                goal_cost(cand, goals, aux))
    return nxt, nodes

  last, visited = jax.lax.scan(step, starts, None, length=horizon)
  return jnp.concatenate([visited, last[None]]).T


def test_pairs(num_nodes: int, episodes: int, seed: int) -> np.ndarray:
  """`clean-v1` test pairs: int32 [episodes, 2] (start, goal), uniform."""
  rng = np.random.default_rng(seed)
  return rng.integers(0, num_nodes, (episodes, 2)).astype(np.int32)


def wilson_interval(successes: int, total: int,
                    z: float = 1.96) -> tuple[float, float]:
  if total == 0:
    return 0.0, 0.0
  p = successes / total
  denom = 1 + z**2 / total
  centre = (p + z**2 / (2 * total)) / denom
  half = z * np.sqrt(p * (1 - p) / total + z**2 / (4 * total**2)) / denom
  return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def truth_distance(a: np.ndarray, b: np.ndarray, segmented: bool):
  """Ground-truth distance of broadcastable points [..., 2], or of shapes
  [..., S, 2] (rope segments: the mean distance over corresponding
  segments) when `segmented`."""
  d = np.linalg.norm(a - b, axis=-1)
  return d.mean(-1) if segmented else d


def score_walks(paths: np.ndarray, goals: np.ndarray, pos: np.ndarray,
                success_radius: float) -> tuple[np.ndarray, np.ndarray]:
  """Success and hops of each walk; the episode ends at the first node
  within `success_radius` (true distance) of the goal. `pos` is ground truth
  [N, 2], or [N, S, 2] segments (see truth_distance).

  Returns:
    success bool [P]; hops int [P] (steps to the first success, or -1).
  """
  dist = truth_distance(pos[paths], pos[goals][:, None], pos.ndim == 3)
  inside = dist < success_radius
  success = inside.any(axis=1)
  hops = np.where(success, np.argmax(inside, axis=1), -1)
  return success, hops


def fewest_hops_to_goal(graph: Graph, starts: np.ndarray, goals: np.ndarray,
                        pos: np.ndarray, success_radius: float) -> np.ndarray:
  """Fewest hops on the graph from each start to any node within the
  success radius of its goal (multi-target BFS): float [P], inf if none."""
  unique, inverse = np.unique(starts, return_inverse=True)
  hops = graph_lib.hop_distances(graph, unique)  # [S, N]
  out = np.empty(len(starts))
  for i, (row, goal) in enumerate(zip(inverse, goals)):
    region = truth_distance(pos, pos[goal], pos.ndim == 3) < success_radius
    out[i] = hops[row, region].min()
  return out


def evaluate(paths: np.ndarray, pairs: np.ndarray, pos: np.ndarray,
             optimal_hops: np.ndarray, success_radius: float
             ) -> dict[str, float | list[float] | int]:
  """`clean-v1` numbers for one planner's walks."""
  success, hops = score_walks(paths, pairs[:, 1], pos, success_radius)
  n_ok = int(success.sum())
  ratio = float("nan")
  if n_ok:
    # an episode that starts inside the goal region has 0 / 0 hops: ratio 1
    ratio = float(np.median(np.maximum(hops[success], 1)
                            / np.maximum(optimal_hops[success], 1)))
  return {"success_rate": float(success.mean()),
          "success_ci95": list(wilson_interval(n_ok, len(success))),
          "episodes": len(success),
          "path_ratio": ratio}
