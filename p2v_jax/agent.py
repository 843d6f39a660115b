"""A closed-loop Plan2Vec agent: localise, choose a waypoint, act.

Each step, for a batch of B episodes at once (one jitted call):

1. **Localise** the observation on the learned graph: the `prefilter`
   nodes nearest in Phi, re-ranked by the local metric; the node it
   scores closest is where the agent is. The goal is localised the same
   way once per episode.
2. **Waypoint**: `lookahead` hops from that node toward the goal's node,
   either greedy on Phi (each hop the neighbour with the lowest
   ||Phi(n) - Phi(goal)||, staying put when none is lower) or along
   shortest paths on the learned graph (`plan_tables`: Dijkstra over the
   learned edge costs, once per goal node, host side). Mode
   `greedy_then_plan` is greedy until the episode stalls (its node's Phi
   distance to the goal sets no new low for `patience` steps, tracked by
   the caller), then plans. Once the goal's node is within the lookahead
   the waypoint is the goal observation itself.
3. **Act**: the inverse-dynamics controller (p2v_jax/controller.py) turns
   (observation, waypoint) into an action.

The local metric, graph and Phi are action-free; only the controller was
trained on actions.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse.csgraph

from p2v_jax import graph as graph_lib
from p2v_jax import heads
from p2v_jax import local_metric as lm_lib
from p2v_jax import nets
from p2v_jax import planners as planners_lib
from p2v_jax.agent_hops import (  # noqa: F401  (re-exported: agent.localise_nodes, ...)
    _goal_costs, _localise, _phi, episode_goal_costs, greedy_hop,
    localise_nodes, off_plan_hop)
from p2v_jax.agent_plans import (  # noqa: F401  (re-exported: agent.next_hops, ...)
    _hops_toward, costs_to_go, largest_component, lookahead_edges,
    next_hops, without_edges)
from p2v_jax.graph import Graph

MODES = ("greedy", "plan", "greedy_then_plan")
# how a hop is chosen off the plan (greedy mode, and where a plan has no
# path): p2v_jax/planners.py's choices; "plan" mode is the graph search
# (Dijkstra's least-cost paths, which A* with a consistent heuristic
# returns too)
HOP_PLANNERS = ("greedy", "lookahead", "subgoal")


@dataclasses.dataclass(frozen=True)
class Agent:
  """What the agent acts with; the nets are static under jit.

  node_obs float32 [N, D]; node_emb float32 [N, d] = Phi(node_obs).
  """

  metric: lm_lib.LocalMetric
  lm_params: Any
  phi_net: nets.Network
  phi_params: Any
  controller_net: nets.Network
  controller_params: Any
  graph: Graph
  node_obs: jax.Array
  node_emb: jax.Array
  node_ok: jax.Array | None = None  # bool [N]: nodes the agent may stand on
  prefilter: int = 64
  lookahead: int = 2
  full_speed: bool = False
  margin: float = 0.0  # localisation: toward the goal among near-ties
  # once the goal's node was within the lookahead, keep heading for the goal
  # observation (where data near the goal is thin, the graph's last node
  # can lie several units short of it, and re-localising flips between
  # "go to the goal" and "go to that node")
  commit_to_goal: bool = False
  # keep each waypoint up to this many steps, until the metric scores it
  # within reach_score (0: a new waypoint every step)
  hold_steps: int = 0
  reach_score: float = 0.5
  # > 0: the waypoint is the furthest of the `lookahead` hops that the
  # metric scores within this (see `agent_step`); 0: the last of them
  waypoint_score: float = 0.0
  # an episode whose cost-to-go sets no new low for this many steps stops
  # trusting where it localised and the edges toward its waypoint, for that
  # episode only, and replans (0: never); see `EpisodePlans`
  prune_after: int = 0
  # localisation hysteresis: keep the previous step's node while the metric
  # scores it within this of the closest candidate (0: off), so two nodes
  # it cannot tell apart do not take turns being "here"
  stay_margin: float = 0.0
  # the hop off the plan (HOP_PLANNERS), its lookahead depth, and the head
  # every Phi cost is read through (heads.py; static under jit)
  planner: str = "greedy"
  planner_depth: int = 2
  distance: Any = heads.l2

  def __post_init__(self):
    if self.planner not in HOP_PLANNERS:
      raise ValueError(f"agent.planner must be one of {HOP_PLANNERS}, got "
                       f"{self.planner!r}")

  def localise(self, obs: np.ndarray) -> np.ndarray:
    """Nodes the observations [B, D] are at: int32 [B]."""
    return np.asarray(_localise(self.metric, self.phi_net, self.lm_params,
                                self.phi_params, self.node_obs,
                                self.node_emb, self.usable(),
                                jnp.asarray(obs), prefilter=self.prefilter))

  def usable(self) -> jax.Array:
    if self.node_ok is None:
      return jnp.ones(self.node_obs.shape[0], bool)
    return jnp.asarray(self.node_ok)

  def plan_tables(self, goal_nodes: np.ndarray) -> np.ndarray:
    """next_hop int32 [B, N] toward each goal node (see `next_hops`)."""
    return next_hops(self.graph, goal_nodes)

  def goal_costs(self, goal_nodes: np.ndarray) -> jax.Array:
    """float32 [B, N] d(Phi(n), Phi(goal node)) through the head, on the
    device (`episode_goal_costs`)."""
    return episode_goal_costs(self.node_emb, jnp.asarray(goal_nodes),
                              distance=self.distance)

  def node_costs(self) -> jax.Array | None:
    """float32 [N, N] d(Phi(v), Phi(w)) of every pair of nodes, for the
    subgoal planner (`planners.node_cost_table`); None for the other
    planners and past planners.NODE_COST_TABLE_MAX_NODES nodes (the
    planner then reads the head at every hop)."""
    n = self.node_emb.shape[0]
    if (self.planner != "subgoal"
        or n > planners_lib.NODE_COST_TABLE_MAX_NODES):
      return None
    return planners_lib.node_cost_table(jnp.asarray(self.node_emb),
                                        self.distance)

  def plan_costs(self, goal_nodes: np.ndarray) -> np.ndarray:
    """cost-to-go float32 [B, N] to each goal node (see `costs_to_go`)."""
    return costs_to_go(self.graph, goal_nodes)

  def act(self, obs, goal_obs, goal_nodes, tables, use_plan,
          cost_to_go=None, homing=None, held=None, usable=None,
          prev_node=None, goal_costs=None, node_costs=None):
    """One step for B episodes; see `agent_step` (`usable` bool [B, N]:
    each episode's own nodes to localise on; None: `self.usable()`;
    `prev_node` int32 [B], -1 for none: the last step's nodes, for
    `stay_margin`; `goal_costs` [B, N]: `self.goal_costs(goal_nodes)`,
    None: computed in the step; `node_costs` [N, N]: `self.node_costs()`,
    None: the head at every hop). Returns host arrays."""
    out = agent_step(
        self.metric, self.phi_net, self.controller_net, self.lm_params,
        self.phi_params, self.controller_params, self.graph, self.node_obs,
        self.node_emb,
        self.usable() if usable is None else jnp.asarray(usable),
        jnp.asarray(obs, jnp.float32),
        jnp.asarray(goal_obs, jnp.float32), jnp.asarray(goal_nodes),
        jnp.asarray(tables), jnp.asarray(use_plan),
        None if cost_to_go is None else jnp.asarray(cost_to_go),
        None if homing is None else jnp.asarray(homing),
        None if held is None else (jnp.asarray(held[0], jnp.float32),
                                   jnp.asarray(held[1])),
        None if prev_node is None or self.stay_margin <= 0
        else jnp.asarray(prev_node, jnp.int32),
        None if goal_costs is None or self.planner == "greedy"
        else jnp.asarray(goal_costs),
        None if node_costs is None or self.planner != "subgoal"
        else jnp.asarray(node_costs),
        prefilter=self.prefilter, stay_margin=self.stay_margin, lookahead=self.lookahead,
        full_speed=self.full_speed, reach_score=self.reach_score,
        waypoint_score=self.waypoint_score,
        margin=self.margin if cost_to_go is not None else 0.0,
        planner=self.planner, planner_depth=self.planner_depth,
        distance=self.distance)
    return jax.device_get(out)


class EpisodePlans:
  """Host-side plans of B episodes: next hops and costs-to-go toward each
  one's goal node, and, with `agent.prune_after` > 0, each episode's own
  pruned edges.

  `observe` is called once a step with where the episodes localised. An
  episode in plan mode whose cost-to-go sets no new low for
  `prune_after` steps is stuck: the local metric scored a node across a
  wall as "here" (where data is thin every node scores high, and the
  localisation margin then admits nodes behind a wall that are nearer the
  goal), or an edge through a wall as one hop. From then on that episode
  localises on the metric's closest node (no margin), may no longer stand
  on the node it was stuck on, drops the edges from it to its waypoint
  from its graph, replans, and stops homing on the goal. Episodes never
  share what they prune.
  """

  def __init__(self, agent: Agent, goal_nodes: np.ndarray):
    self.agent = agent
    self.goal_nodes = np.asarray(goal_nodes)
    self.tables = agent.plan_tables(self.goal_nodes)
    self.costs = agent.plan_costs(self.goal_nodes)
    b = len(self.goal_nodes)
    self.removed = [[] for _ in range(b)]
    self.best = np.full(b, np.inf)
    self.since = np.zeros(b, np.int64)
    self.prunes = np.zeros(b, np.int64)
    self.usable = np.tile(np.asarray(agent.usable()), (b, 1))  # bool [B, N]
    self.margin_ok = np.ones(b, bool)
    self._reverse = None  # the reversed graph, built on the first replan
    self._host = None

  def _replan(self, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Episode i's (next hops int32 [N], costs-to-go float32 [N]) on the
    graph without its removed edges: one Dijkstra on the reversed graph,
    built once, with those edges' costs set to inf (building the sparse
    matrix costs ~10x the search)."""
    if self._reverse is None:
      self._host = jax.device_get((self.agent.graph.idx,
                                   self.agent.graph.cost,
                                   self.agent.graph.mask))
      self._reverse = graph_lib.to_csr(self.agent.graph, "cost").T.tocsr()
    idx, cost, mask = self._host
    reverse = self._reverse.copy()
    mask = mask.copy()
    for src, dst in self.removed[i]:
      lo, hi = reverse.indptr[dst], reverse.indptr[dst + 1]
      reverse.data[lo + np.nonzero(reverse.indices[lo:hi] == src)[0]] = np.inf
      mask[src] &= idx[src] != dst
    goal = int(self.goal_nodes[i])
    dist = scipy.sparse.csgraph.dijkstra(reverse, directed=True,
                                         indices=[goal])[0]
    return _hops_toward(idx, cost, mask, dist, goal), dist.astype(np.float32)

  def localise_costs(self) -> np.ndarray:
    """float32 [B, N] costs-to-go for the localisation margin: rows of inf
    for episodes that no longer use it (`localise_nodes` then takes the
    closest node)."""
    return np.where(self.margin_ok[:, None], self.costs, np.inf)

  def observe(self, node: np.ndarray, running: np.ndarray) -> np.ndarray:
    """node int [B]: where each episode localised; running bool [B]: the
    episodes to watch (active, in plan mode). Returns bool [B]: the
    episodes that pruned and replanned this step."""
    pruned = np.zeros(len(node), bool)
    if self.agent.prune_after <= 0:
      return pruned
    togo = self.costs[np.arange(len(node)), node]
    better = togo < self.best - 1e-6
    self.best = np.where(better, togo, self.best)
    self.since = np.where(better, 0, self.since + 1)
    for i in np.nonzero(running & (self.since >= self.agent.prune_after))[0]:
      self.removed[i] += lookahead_edges(self.tables[i], int(node[i]),
                                         self.agent.lookahead)
      self.usable[i, node[i]] = False
      self.margin_ok[i] = False
      self.tables[i], self.costs[i] = self._replan(i)
      self.best[i], self.since[i] = np.inf, 0
      self.prunes[i] += 1
      pruned[i] = True
    return pruned


class EpisodeDriver:
  """One jitted agent call a step for B lockstep episodes, and the host
  bookkeeping around it that every closed-loop evaluator shares: the held
  waypoint, homing on the goal, and per-episode replanning
  (`EpisodePlans`). The caller steps its envs with `step`'s actions and may
  switch episodes to the planner through `use_plan`.
  """

  def __init__(self, agent: Agent, goal_obs: np.ndarray,
               use_plan: np.ndarray):
    """goal_obs [B, D]; use_plan bool [B] (follow plans, else greedy)."""
    self.agent = agent
    self.goal_obs = np.asarray(goal_obs, np.float32)
    self.goal_nodes = agent.localise(self.goal_obs)
    self.plans = EpisodePlans(agent, self.goal_nodes)
    self.use_plan = np.asarray(use_plan, bool).copy()
    b = len(self.goal_nodes)
    self.homing = np.zeros(b, bool)
    self.held_waypoint = np.zeros_like(self.goal_obs)
    self.held_for = np.full(b, 1 << 30)  # no waypoint held yet
    self.node = np.full(b, -1, np.int32)  # last step's nodes (none yet)
    # the goals stay put: their Phi costs are made once, not every step
    self.goal_costs = (None if agent.planner == "greedy"
                       else agent.goal_costs(self.goal_nodes))
    self.node_costs = agent.node_costs()  # Phi is fixed: once a driver
    self._upload_plans()

  def _upload_plans(self) -> None:
    self.tables = jnp.asarray(self.plans.tables)
    self.cost_to_go = (jnp.asarray(self.plans.localise_costs())
                       if self.agent.margin > 0 else None)

  def step(self, obs: np.ndarray, active: np.ndarray) -> dict:
    """obs [B, D]; active bool [B] (episodes still running). Returns
    `agent_step`'s host arrays (action, node, waypoint, ...)."""
    a = self.agent
    held = ((self.held_waypoint, self.held_for < a.hold_steps)
            if a.hold_steps > 0 else None)
    out = a.act(obs, self.goal_obs, self.goal_nodes, self.tables,
                self.use_plan, self.cost_to_go,
                self.homing if a.commit_to_goal else None, held,
                self.plans.usable if a.prune_after > 0 else None,
                self.node, self.goal_costs, self.node_costs)
    self.node = out["node"]
    self.homing |= out["reached"]
    self.held_waypoint = out["waypoint"]
    pruned = self.plans.observe(out["node"], active & self.use_plan)
    self.held_for = np.where(out["renewed"] & ~pruned, 1, self.held_for + 1)
    if pruned.any():  # replanned: a new waypoint, and no blind homing
      self.homing &= ~pruned
      self.held_for = np.where(pruned, 1 << 30, self.held_for)
      self._upload_plans()
    return out


@functools.partial(jax.jit, static_argnames=(
    "metric", "phi_net", "controller_net", "prefilter", "lookahead",
    "full_speed", "margin", "reach_score", "waypoint_score", "stay_margin",
    "planner", "planner_depth", "distance"))
def agent_step(metric, phi_net, controller_net, lm_params, phi_params,
               controller_params, graph: Graph, node_obs, node_emb, node_ok,
               obs, goal_obs, goal_nodes, tables, use_plan, cost_to_go=None,
               homing=None, held=None, prev_node=None, goal_costs=None,
               node_costs=None, *,
               prefilter: int,
               lookahead: int, full_speed: bool = False, margin: float = 0.0,
               reach_score: float = 0.5, waypoint_score: float = 0.0,
               stay_margin: float = 0.0, planner: str = "greedy",
               planner_depth: int = 2,
               distance: heads.Distance = heads.l2):
  """One closed-loop step for B episodes.

  Off the plan (greedy mode, or no path) each hop is `planner`'s
  (`off_plan_hop`), every Phi cost read through `distance`.

  The waypoint is `lookahead` hops along the way to the goal; with
  `waypoint_score` > 0, the furthest of those hops that the local metric
  (and every hop before it) scores within `waypoint_score` of the
  observation (at least the first): a reach measured by the metric, not a
  hop count, so it does not shrink where the graph's nodes are dense.

  With `full_speed` the controller's action is rescaled so its largest
  component is 1: the direction is the controller's, the speed the most
  the action box allows (demonstrations with noisy actions teach a mean
  action shorter than the box).

  Args:
    node_ok: bool [N] (or [B, N]) nodes localisation may choose
      (`largest_component`, less what `EpisodePlans` stopped trusting);
    obs, goal_obs: float32 [B, D]; goal_nodes: int32 [B];
    tables: int32 [B, N] next hops (`next_hops`; -1: no path);
    use_plan: bool [B] follow `tables` (else greedy on Phi).
    cost_to_go: float32 [B, N] (`costs_to_go`), with `margin` for
      localisation (`localise_nodes`); None: the metric's closest node.
    homing: bool [B] episodes that head for the goal observation whatever
      the graph says (the caller keeps it set once `reached` was: see
      `Agent.commit_to_goal`); None: none.
    held: (waypoint float32 [B, D], hold bool [B]) or None: episodes with
      `hold` keep that waypoint until the local metric scores it within
      `reach_score` of the observation (or the goal is in reach); the
      caller clears `hold` after `Agent.hold_steps` steps.
    prev_node: int32 [B] last step's nodes (-1: none), with `stay_margin`
      for localisation hysteresis (`localise_nodes`); None: off.
    goal_costs: float32 [B, N] d(Phi(n), Phi(goal node)) of every node
      (`episode_goal_costs`, made once an episode: the goal does not
      move), read by the lookahead and subgoal planners; None: computed
      in this step, once for all its hops.
    node_costs: float32 [N, N] d(Phi(v), Phi(w)) of every pair of nodes
      (`planners.node_cost_table`), read by the subgoal planner; None:
      through the head at every hop.

  Returns:
    dict: action [B, A]; node int32 [B] (where the agent localised);
    waypoint float32 [B, D]; reached bool [B] (the waypoint is the goal);
    renewed bool [B] (a new waypoint was chosen this step); phi_to_goal
    float32 [B] (d(Phi(node), Phi(goal node)) by the head, for stall
    detection).
  """
  obs_emb = _phi(phi_net, phi_params, obs)
  node = localise_nodes(metric, lm_params, node_obs, node_emb, node_ok, obs,
                        obs_emb, prefilter, cost_to_go, margin, prev_node,
                        stay_margin)
  goal_emb = node_emb[goal_nodes]
  if planner != "greedy" and goal_costs is None:
    goal_costs = _goal_costs(node_emb, goal_nodes, distance)
  if goal_costs is not None and goal_costs.shape != tables.shape:
    raise ValueError(f"agent_step expects goal_costs {tables.shape}, got "
                     f"{goal_costs.shape}")
  n = node_emb.shape[0]
  if node_costs is not None and node_costs.shape != (n, n):
    raise ValueError(f"agent_step expects node_costs {(n, n)}, got "
                     f"{node_costs.shape}")

  def one(start, goal, goal_e, table, plan, to_goal):
    def hop(carry, _):
      w, reached = carry
      planned = table[w]
      greedy = off_plan_hop(planner, graph, node_emb, w, goal, goal_e,
                            distance, planner_depth, to_goal, node_costs)
      nxt = jnp.where(plan & (planned >= 0), planned, greedy)
      reached = reached | (nxt == goal)
      return (nxt, reached), (nxt, reached)
    _, path = jax.lax.scan(hop, (start, start == goal), None,
                           length=lookahead)
    return path  # (nodes int32 [L], reached bool [L])

  path, path_reached = jax.vmap(one, in_axes=(
      0, 0, 0, 0, 0, None if goal_costs is None else 0))(
          node, goal_nodes, goal_emb, tables, use_plan,
          goal_costs)  # [B, L] each
  hops = jnp.full(obs.shape[0], lookahead - 1)
  if waypoint_score > 0:  # the furthest hop the metric scores within reach
    b, length = path.shape
    within = metric.scores(lm_params, jnp.repeat(obs, length, axis=0),
                           node_obs[path.reshape(-1)]
                           ).reshape(b, length) <= waypoint_score
    hops = jnp.maximum(jnp.sum(jnp.cumprod(within, axis=1), axis=1) - 1, 0)
  waypoint_node = jnp.take_along_axis(path, hops[:, None], 1)[:, 0]
  reached = jnp.take_along_axis(path_reached, hops[:, None], 1)[:, 0]
  if homing is not None:
    reached = reached | homing
  waypoint = jnp.where(reached[:, None], goal_obs, node_obs[waypoint_node])
  renewed = jnp.ones(obs.shape[0], bool)
  if held is not None:  # keep a held waypoint until the metric says reached
    held_waypoint, hold = held
    arrived = metric.scores(lm_params, obs, held_waypoint) <= reach_score
    keep = hold & ~arrived & ~reached
    waypoint = jnp.where(keep[:, None], held_waypoint, waypoint)
    renewed = ~keep
  action = controller_net.bind(controller_params)(obs, waypoint)
  if full_speed:  # the controller's direction, scaled onto the action box
    action = action / jnp.maximum(
        jnp.max(jnp.abs(action), axis=-1, keepdims=True), 1e-6)
  action = jnp.clip(action, -1.0, 1.0)
  return dict(action=action, node=node, waypoint=waypoint, reached=reached,
              renewed=renewed,
              phi_to_goal=jax.vmap(distance)(node_emb[node], goal_emb))
