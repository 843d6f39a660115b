"""Where the closed-loop agent is and where it hops off the plan
(p2v_jax/agent.py): localisation on the graph's nodes (a Phi prefilter,
then the local metric's re-rank), the greedy or planners.py hop toward the
goal, and the goal's Phi costs made once an episode. Per-step device code,
called inside `agent.agent_step`."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from p2v_jax import heads
from p2v_jax import local_metric as lm_lib
from p2v_jax import nets
from p2v_jax import plan2vec as p2v_lib
from p2v_jax import planners as planners_lib
from p2v_jax.graph import Graph


def _phi(net: nets.Network, params, obs: jax.Array) -> jax.Array:
  return net.bind(params)(obs)


def localise_nodes(metric: lm_lib.LocalMetric, lm_params, node_obs,
                   node_emb, node_ok, obs: jax.Array, obs_emb: jax.Array,
                   prefilter: int, cost_to_go: jax.Array | None = None,
                   margin: float = 0.0, prev_node: jax.Array | None = None,
                   stay_margin: float = 0.0) -> jax.Array:
  """Phi prefilter then local-metric re-rank: int32 [B] nodes.

  With `cost_to_go` [B, N] and `margin` > 0, among the candidates that
  score within `margin` of the closest, the one nearest the goal on the
  graph is chosen: two nodes the metric cannot tell apart no longer take
  turns being "here" (each sending the agent back toward the other).
  With `prev_node` [B] (-1: none) and `stay_margin` > 0, an observation
  stays on its previous node while that node may be chosen and the metric
  scores it within `stay_margin` of the closest candidate (hysteresis; the
  previous node need not be among the candidates).

  Args:
    node_obs: [N, D]; node_emb: [N, d]; node_ok: bool [N] (or [B, N], per
      observation) nodes that may be chosen; obs: [B, D]; obs_emb: [B, d].
  """
  if obs.ndim != 2 or obs_emb.ndim != 2:
    raise ValueError(f"localise_nodes expects obs [B, D] and obs_emb "
                     f"[B, d], got {obs.shape}, {obs_emb.shape}")
  sq = (jnp.sum(obs_emb ** 2, 1)[:, None] - 2 * obs_emb @ node_emb.T
        + jnp.sum(node_emb ** 2, 1)[None])
  sq = jnp.where(jnp.broadcast_to(node_ok, sq.shape), sq, jnp.inf)
  _, cand = jax.lax.top_k(-sq, prefilter)  # [B, P]
  b, p = cand.shape
  scores = metric.scores(lm_params, jnp.repeat(obs, p, axis=0),
                         node_obs[cand.reshape(-1)]).reshape(b, p)
  choice = jnp.argmin(scores, 1)
  if cost_to_go is not None and margin > 0:
    close = scores <= jnp.min(scores, 1, keepdims=True) + margin
    togo = jnp.where(close, jnp.take_along_axis(cost_to_go, cand, 1),
                     jnp.inf)
    choice = jnp.where(jnp.isfinite(jnp.min(togo, 1)), jnp.argmin(togo, 1),
                       choice)
  node = jnp.take_along_axis(cand, choice[:, None], 1)[:, 0]
  if prev_node is not None and stay_margin > 0:
    if prev_node.shape != (b,):
      raise ValueError(f"localise_nodes expects prev_node [{b}], got "
                       f"{prev_node.shape}")
    prev = jnp.maximum(prev_node, 0)
    prev_ok = jnp.broadcast_to(node_ok, sq.shape)[jnp.arange(b), prev]
    prev_score = metric.scores(lm_params, obs, node_obs[prev])
    stay = ((prev_node >= 0) & prev_ok
            & (prev_score <= jnp.min(scores, 1) + stay_margin))
    node = jnp.where(stay, prev, node)
  return node


@functools.partial(jax.jit, static_argnames=("metric", "phi_net",
                                             "prefilter"))
def _localise(metric, phi_net, lm_params, phi_params, node_obs, node_emb,
              node_ok, obs, *, prefilter):
  return localise_nodes(metric, lm_params, node_obs, node_emb, node_ok, obs,
                        _phi(phi_net, phi_params, obs), prefilter)


def greedy_hop(graph: Graph, node_emb: jax.Array, node: jax.Array,
               goal_emb: jax.Array,
               distance: heads.Distance = heads.l2) -> jax.Array:
  """One agent: the neighbour of `node` [] nearest the goal in Phi, or
  `node` itself if none is nearer. goal_emb [d]."""
  cand = jnp.concatenate([node[None], graph.idx[node]])
  mask = jnp.concatenate([jnp.ones((1,), bool), graph.mask[node]])
  cost = heads.to_goal(distance, node_emb[cand], goal_emb)
  return p2v_lib.greedy_step(cand, mask, cost)


def off_plan_hop(planner: str, graph: Graph, node_emb: jax.Array,
                 node: jax.Array, goal_node: jax.Array, goal_emb: jax.Array,
                 distance: heads.Distance, depth: int,
                 to_goal: jax.Array | None = None,
                 node_costs: jax.Array | None = None) -> jax.Array:
  """One agent's hop from `node` [] toward the goal by `planner`
  (HOP_PLANNERS): `greedy_hop`, or planners.py's lookahead / subgoal
  choice on the goal's costs d(Phi(n), goal) of every node, `to_goal`
  float32 [N] (None: computed here); the subgoal planner reads
  d(Phi(node), Phi(w)) from `node_costs` [N, N] when given
  (`planners.node_cost_table`)."""
  if planner == "greedy":
    return greedy_hop(graph, node_emb, node, goal_emb, distance)
  if to_goal is None:
    to_goal = heads.to_goal(distance, node_emb, goal_emb)
  if planner == "lookahead":
    return planners_lib.lookahead_choice(graph, node_emb, node, goal_node,
                                         to_goal, distance=distance,
                                         depth=depth)
  return planners_lib.subgoal_step(graph, node_emb, node, goal_node, to_goal,
                                   distance=distance, node_costs=node_costs)


def _goal_costs(node_emb: jax.Array, goal_nodes: jax.Array,
                distance: heads.Distance) -> jax.Array:
  """float32 [B, N]: d(Phi(n), Phi(goal node b)) of every node n."""
  return planners_lib.goal_costs(node_emb, node_emb[goal_nodes], distance)


@functools.partial(jax.jit, static_argnames="distance")
def episode_goal_costs(node_emb: jax.Array, goal_nodes: jax.Array,
                       distance: heads.Distance = heads.l2) -> jax.Array:
  """node_emb [N, d], goal_nodes int32 [B] -> float32 [B, N]: what
  `agent_step` reads as `goal_costs`, made once an episode."""
  return _goal_costs(node_emb, goal_nodes, distance)
