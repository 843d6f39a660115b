"""What Phi is trained to fit on the learned graph: the objectives.

Each is the per-example math of one training signal for the cost-to-go
d(x, g) = head(Phi(x), Phi(g)) (p2v_jax/heads.py); plan2vec.make_train_chunk
vmaps them over a batch. Targets are under `stop_gradient`.

- "value_iteration" (Plan2Vec, the default): regress d(x, g) onto the
  Bellman optimality backup min_n [cost(x, n) + d_target(n, g)] over x's
  graph neighbours (Huber loss).
- "expectile" (HILP-style, action-free): one sampled edge (x, n) gives the
  target cost(x, n) + d_target(n, g); the residual is weighted
  asymmetrically, |tau - 1(u < 0)| u^2 with u = d - target, so with
  tau > 0.5 the fit leans to the lower (better) backups: an in-sample
  minimum over the edges without enumerating them.
- "distillation": regress d(x, g) onto the exact shortest-path cost on the
  learned graph (scipy Dijkstra from sampled sources, computed once).
- "qrl" (QRL's constrained objective, with a fixed penalty in place of its
  dual variable): push d up on random pairs, -softplus(cap - d), subject to
  one-step costs, penalty * relu(d(x, n) - cost(x, n))^2 on sampled edges.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

from p2v_jax import graph as graph_lib
from p2v_jax import heads
from p2v_jax.graph import Graph

OBJECTIVES = ("value_iteration", "expectile", "distillation", "qrl")


def check_objective(objective: str) -> None:
  if objective not in OBJECTIVES:
    raise ValueError(f"plan2vec.objective must be one of {OBJECTIVES}, got "
                     f"{objective!r}")


def value_iteration_target(target_nbr_emb: jax.Array,
                           target_goal_emb: jax.Array, edge_cost: jax.Array,
                           edge_mask: jax.Array, at_goal: jax.Array,
                           distance: heads.Distance = heads.l2) -> jax.Array:
  """Optimality backup for one (x, g): min over x's K neighbours.

  Args:
    target_nbr_emb: [K, d] target-network embeddings of x's neighbours.
    target_goal_emb: [d] target-network embedding of g.
    edge_cost: [K] learned step costs cost(x, n).
    edge_mask: [K] which neighbour slots are real edges.
    at_goal: [] bool, x is g (then the target is 0).

  Returns:
    [] the target, under stop_gradient; +inf for a node with no valid edge
    ("no update").
  """
  if (target_nbr_emb.ndim, target_goal_emb.ndim, edge_cost.ndim,
      edge_mask.ndim, at_goal.ndim) != (2, 1, 1, 1, 0):
    raise ValueError("value_iteration_target expects ranks [K,d], [d], [K], "
                     "[K], []")
  to_go = heads.to_goal(distance, target_nbr_emb, target_goal_emb)
  q = jnp.where(edge_mask, edge_cost + to_go, jnp.inf)
  return jax.lax.stop_gradient(jnp.where(at_goal, 0.0, jnp.min(q)))


def one_edge_target(target_next_emb: jax.Array, target_goal_emb: jax.Array,
                    step_cost: jax.Array, valid: jax.Array,
                    at_goal: jax.Array,
                    distance: heads.Distance = heads.l2) -> jax.Array:
  """cost(x, n) + d_target(n, g) through one sampled edge (x, n): [] under
  stop_gradient; 0 at the goal, +inf where the edge is not valid.

  Args: target_next_emb [d], target_goal_emb [d], step_cost [], valid [],
    at_goal [].
  """
  if (target_next_emb.ndim, target_goal_emb.ndim, step_cost.ndim,
      valid.ndim, at_goal.ndim) != (1, 1, 0, 0, 0):
    raise ValueError("one_edge_target expects ranks [d], [d], [], [], []")
  backup = step_cost + distance(target_next_emb, target_goal_emb)
  target = jnp.where(at_goal, 0.0, jnp.where(valid, backup, jnp.inf))
  return jax.lax.stop_gradient(target)


def residual(value: jax.Array, target: jax.Array) -> jax.Array:
  """value - target for one example; 0 where the target is +inf."""
  if value.ndim != 0 or target.ndim != 0:
    raise ValueError("residual expects ranks [], []")
  finite = jnp.isfinite(target)
  return jnp.where(finite, value - jnp.where(finite, target, 0.0), 0.0)


def huber_loss(residuals: jax.Array, delta: float) -> jax.Array:
  """Mean Huber loss of residuals [B] (value iteration, distillation)."""
  return jnp.mean(optax.huber_loss(residuals, delta=delta))


def expectile_loss(residuals: jax.Array, tau: float) -> jax.Array:
  """Mean |tau - 1(u < 0)| u^2 over residuals u = d - target [B]: in
  value terms (V = -d) HILP's expectile regression, so tau > 0.5 (HILP's
  0.7-0.9) weights d above its target more than d below it, leaning to the
  lower backups."""
  u = residuals
  weight = jnp.abs(tau - (u < 0).astype(residuals.dtype))
  return jnp.mean(weight * u**2)


def qrl_loss(random_pair_d: jax.Array, edge_d: jax.Array,
             edge_cost: jax.Array, edge_valid: jax.Array, *, cap: float,
             penalty: float) -> jax.Array:
  """QRL's objective as a penalty, to minimise: mean softplus(cap - d)
  over random pairs [B] (push distances up, saturating past `cap`) plus
  `penalty` x mean relu(d(x, n) - cost(x, n))^2 over valid sampled edges [E]."""
  shortfall = jnp.mean(jax.nn.softplus(cap - random_pair_d))
  excess = jnp.where(edge_valid, jax.nn.relu(edge_d - jnp.where(
      edge_valid, edge_cost, 0.0)), 0.0)
  violation = jnp.sum(excess**2) / jnp.maximum(jnp.sum(edge_valid), 1)
  return shortfall + penalty * violation


def shortest_path_table(graph: Graph, sources: int, seed: int
                        ) -> tuple[np.ndarray, np.ndarray]:
  """Exact shortest-path costs on the learned graph from `sources` nodes
  drawn uniformly (scipy Dijkstra): (source ids int32 [S], costs float32
  [S, N], +inf where unreachable). Distillation's regression targets."""
  n = graph.num_nodes
  rng = np.random.default_rng(seed)
  chosen = rng.choice(n, size=min(sources, n), replace=False)
  table = graph_lib.dijkstra_costs(graph, chosen)
  return chosen.astype(np.int32), table.astype(np.float32)


def largest_path_cost(graph: Graph, seed: int, sources: int = 32) -> float:
  """The largest finite shortest-path cost from `sources` random nodes of
  the learned graph: the scale QRL's cap is set from by default."""
  _, table = shortest_path_table(graph, sources, seed)
  finite = table[np.isfinite(table)]
  return float(finite.max()) if finite.size else 1.0
