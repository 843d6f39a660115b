"""Plan2Vec value iteration on the learned graph (paper §4.2, Alg. 2).

Phi embeds observations; V(x, g) = ||Phi(x) - Phi(g)|| is the learned
cost-to-go. Each train step regresses V(x, g) onto a Bellman optimality
target over x's graph neighbours,

    target = min_n [ cost(x, n) + V_target(n, g) ],   V(g, g) = 0,

where cost is the learned local-metric score of the edge and V_target uses a
soft-updated target network whose embeddings of all nodes are cached at the
start of every jitted chunk. (x, g) pairs come from uniform sampling and
from epsilon-greedy rollouts on the graph (inside `lax.scan`) with
hindsight goal relabelling.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx

from p2v_jax import heads
from p2v_jax import mesh as mesh_lib
from p2v_jax import objectives
from p2v_jax import training
from p2v_jax import xla_options
from p2v_jax.graph import Graph
from p2v_jax.nets import Network

safe_norm = heads.safe_norm  # re-exported: the L2 head's norm


# The optimality backup for one (x, g), min over x's K neighbours of
# cost(x, n) + d_target(n, g): Plan2Vec's target (ranks [K, d], [d], [K],
# [K], [] -> [], under stop_gradient; +inf, "no update", for a node with no
# valid edge).
bellman_target = objectives.value_iteration_target


def bellman_residual(x_emb: jax.Array, goal_emb: jax.Array,
                     target: jax.Array,
                     distance: heads.Distance = heads.l2) -> jax.Array:
  """d(x, g) - target for one transition; 0 where the target is +inf.

  Args:
    x_emb, goal_emb: [d] online embeddings (gradients flow through both).
    target: [] from `bellman_target`.
  """
  if x_emb.ndim != 1 or goal_emb.ndim != 1 or target.ndim != 0:
    raise ValueError("bellman_residual expects ranks [d], [d], []")
  return objectives.residual(distance(x_emb, goal_emb), target)


def greedy_step(cand: jax.Array, mask: jax.Array,
                cand_cost: jax.Array) -> jax.Array:
  """One step of the greedy planner: the valid candidate of lowest goal cost.

  The one definition of the step, vmapped by its callers: training rollouts
  (`rollout_pairs`, cost ||Phi(n) - Phi(g)||), `planning.greedy_walks` (any
  goal cost) and `eval.planning_cost.single_walk`. Ties go to the first
  slot of the minimum (`argmin`).

  Args:
    cand: int32 [K] the current node's neighbour slots (`graph.idx[node]`).
    mask: bool [K] which slots are real edges (`graph.mask[node]`).
    cand_cost: float [K] goal cost of each candidate.

  Returns:
    [] int32 next node; `cand[0]` if no slot is valid (the node itself, as
    graphs pad empty slots with it).
  """
  if cand.ndim != 1 or mask.ndim != 1 or cand_cost.ndim != 1:
    raise ValueError(f"greedy_step expects ranks [K], [K], [K], got "
                     f"{cand.shape}, {mask.shape}, {cand_cost.shape}")
  return cand[jnp.argmin(jnp.where(mask, cand_cost, jnp.inf))]


def init_state(params: nnx.State, optimizer: optax.GradientTransformation
               ) -> training.TrainState:
  """Plan2Vec's state at step 0; the target network starts as a copy."""
  return training.init_state(params, optimizer, with_target=True)


def embed_all(net: Network, params, obs: jax.Array,
              chunk_size: int | None = None, mesh=None,
              mesh_groups: int = 0) -> jax.Array:
  """Phi of every node, via `lax.map` over fixed chunks: [N, d]. With a
  `mesh` (p2v_jax/mesh.py) each chunk's rows are split over its devices
  (chunks padded to a multiple of the device count); with `mesh_groups`
  > 0 each chunk runs as that many fixed slices (`mesh_lib.grouped_rows`:
  the same bits on every mesh whose size divides it). Images (a conv Phi,
  `obs` [N, H, W(, C)]) run the chunks as an unrolled loop instead: XLA's
  CPU backend runs convolutions inside a loop about 30x slower.

  `chunk_size` (default: 16 384 rows of flat inputs, 8 192 frames) bounds
  a chunk. The rows are split into the fewest chunks of equal size, each
  rounded up to a multiple of the device count (or `mesh_groups`), so
  little is padded: 10 000 nodes in chunks of 8 192 padded whole would
  embed 64 % more rows than needed. A row's bits do not depend on the
  chunking.
  """
  n = obs.shape[0]
  if chunk_size is None:
    chunk_size = 8192 if obs.ndim > 2 else 16384
  num_chunks = -(-n // chunk_size)
  size = -(-n // num_chunks)
  multiple = mesh_groups or (1 if mesh is None else mesh.devices.size)
  size = -(-size // multiple) * multiple
  pad = (-n) % size
  padded = jnp.concatenate([obs, jnp.repeat(obs[:1], pad, axis=0)])
  blocks = padded.reshape(-1, size, *obs.shape[1:])
  if mesh_groups:
    embed_block = lambda b: mesh_lib.grouped_rows(
        net.bind(params), mesh_groups, mesh, b)
  else:
    embed_block = lambda b: net.bind(params)(mesh_lib.shard_rows(b, mesh))
  if obs.ndim > 2:
    emb = jnp.stack([embed_block(b) for b in blocks])
  else:
    emb = jax.lax.map(embed_block, blocks)
  return emb.reshape(-1, emb.shape[-1])[:n]


def random_edge(key: jax.Array, graph: Graph, nodes: jax.Array
                ) -> tuple[jax.Array, jax.Array, jax.Array]:
  """One uniformly random valid out-edge of each node: (next node int32
  [B], its cost [B], valid bool [B]; False for a node with no edge)."""
  mask = graph.mask[nodes]
  noise = jax.random.uniform(key, mask.shape)
  slot = jnp.argmin(jnp.where(mask, noise, jnp.inf), axis=1)[:, None]
  pick = lambda a: jnp.take_along_axis(a, slot, 1)[:, 0]
  return pick(graph.idx[nodes]), pick(graph.cost[nodes]), pick(mask)


def rollout_pairs(key: jax.Array, node_emb: jax.Array, graph: Graph,
                  num_agents: int, horizon: int, epsilon: float,
                  her_fraction: float,
                  distance: heads.Distance = heads.l2
                  ) -> tuple[jax.Array, jax.Array]:
  """Epsilon-greedy rollouts on the graph with hindsight relabelling.

  Agents start at random nodes with random goals and walk `horizon` steps,
  greedy on `distance` over `node_emb` (the cached target embeddings). Each visited state
  keeps its goal, or with probability `her_fraction` takes a state its own
  rollout reaches later as the goal.

  Returns:
    (x, g): int32 [horizon * num_agents] each.
  """
  n = graph.num_nodes
  k_start, k_goal, k_walk, k_her, k_off = jax.random.split(key, 5)
  starts = jax.random.randint(k_start, (num_agents,), 0, n)
  goals = jax.random.randint(k_goal, (num_agents,), 0, n)

  def greedy_toward(node, goal_emb):  # one agent: [], [d] -> []
    cand = graph.idx[node]
    return greedy_step(cand, graph.mask[node],
                       heads.to_goal(distance, node_emb[cand], goal_emb))

  def walk(nodes, step_key):
    k_eps, k_pick = jax.random.split(step_key)
    greedy = jax.vmap(greedy_toward)(nodes, node_emb[goals])
    rand, _, _ = random_edge(k_pick, graph, nodes)
    explore = jax.random.uniform(k_eps, (num_agents,)) < epsilon
    nxt = jnp.where(explore, rand, greedy)
    return nxt, nodes

  last, visited = jax.lax.scan(walk, starts,
                               jax.random.split(k_walk, horizon))
  path = jnp.concatenate([visited, last[None]])  # [horizon + 1, A]
  t = jnp.arange(horizon)[:, None]
  u = jax.random.uniform(k_off, (horizon, num_agents))
  future = jnp.minimum(t + 1 + jnp.floor(u * (horizon - t)).astype(jnp.int32),
                       horizon)
  her_goal = jnp.take_along_axis(path, future, axis=0)
  use_her = jax.random.uniform(k_her, (horizon, num_agents)) < her_fraction
  g = jnp.where(use_her, her_goal, goals[None])
  return visited.reshape(-1), g.reshape(-1)


def make_train_chunk(net: Network, optimizer: optax.GradientTransformation,
                     *, uniform_batch: int, rollout_agents: int,
                     rollout_horizon: int, epsilon: float,
                     her_fraction: float, target_tau: float,
                     steps_per_call: int, refresh_every: int, seed: int,
                     huber_delta: float, mesh=None, head: str = "l2",
                     iqe_component: int = 8,
                     objective: str = "value_iteration",
                     expectile_tau: float = 0.7, qrl_cap: float = 10.0,
                     qrl_penalty: float = 100.0, mesh_groups: int = 0):
  """Returns jitted `chunk(state, obs [N,...], graph, table=None) ->
  (state, metrics)`.

  d(x, g) = `head`(Phi(x), Phi(g)) (p2v_jax/heads.py) is fitted by
  `objective` (p2v_jax/objectives.py): value iteration (Plan2Vec),
  expectile TD through one sampled edge (`expectile_tau`), distillation of
  `table` = (source ids int32 [S], shortest-path costs float32 [S, N]) from
  `objectives.shortest_path_table`, or QRL's penalised objective
  (`qrl_cap`, `qrl_penalty`). Every objective sees the same pairs: a
  uniform batch plus the rollouts' (distillation: sources from the table).

  With a `mesh` (p2v_jax/mesh.py; state, obs and graph replicated on it)
  each step's batch and the target network's refresh are split over its
  devices; the compiler averages the gradients. The batch
  (`uniform_batch` + `rollout_agents` x `rollout_horizon`) must divide by
  the device count. With `mesh_groups` > 0 the gradient and the refresh
  run in that many fixed slices instead (`mesh_lib.grouped_value_and_grad`,
  `grouped_rows`): the same bits on every mesh whose size divides it.

  A call runs `steps_per_call` steps. The target network's embeddings of all
  N nodes are computed every `refresh_every` steps and reused in between
  (the cache refresh period; 1 = fresh every step). Randomness is
  `fold_in(key(seed), step)`, so results do not depend on how steps are
  grouped into calls.
  """
  if steps_per_call % refresh_every:
    raise ValueError(f"steps_per_call={steps_per_call} must be a multiple of "
                     f"refresh_every={refresh_every}")
  objectives.check_objective(objective)
  distance = heads.get(head, iqe_component)
  base_key = jax.random.key(seed)
  example_target = jax.vmap(functools.partial(bellman_target,
                                              distance=distance))
  example_edge_target = jax.vmap(functools.partial(
      objectives.one_edge_target, distance=distance))
  example_distance = jax.vmap(distance)
  batch = uniform_batch + rollout_agents * rollout_horizon

  def regression_loss(params, obs_x, obs_g, target):
    model = net.bind(params)
    residual = jax.vmap(objectives.residual)(
        example_distance(model(obs_x), model(obs_g)), target)
    if objective == "expectile":
      return objectives.expectile_loss(residual, expectile_tau), residual
    return objectives.huber_loss(residual, huber_delta), residual

  def qrl_loss(params, obs_x, obs_g, obs_n, edge_cost, edge_valid):
    model = net.bind(params)
    emb_x = model(obs_x)
    edge_d = example_distance(emb_x, model(obs_n))
    loss = objectives.qrl_loss(
        example_distance(emb_x, model(obs_g)), edge_d, edge_cost,
        edge_valid, cap=qrl_cap, penalty=qrl_penalty)
    return loss, jnp.where(edge_valid, edge_d - jnp.where(
        edge_valid, edge_cost, 0.0), 0.0)

  def sample_pairs(key, graph: Graph, target_emb, table):
    k_x, k_g, k_roll = jax.random.split(key, 3)
    n = graph.num_nodes
    if objective == "distillation":
      sources, costs = table
      row = jax.random.randint(k_x, (batch,), 0, sources.shape[0])
      g = jax.random.randint(k_g, (batch,), 0, n)
      return sources[row], g, costs[row, g]
    x_u = jax.random.randint(k_x, (uniform_batch,), 0, n)
    g_u = jax.random.randint(k_g, (uniform_batch,), 0, n)
    x_r, g_r = rollout_pairs(k_roll, target_emb, graph, rollout_agents,
                             rollout_horizon, epsilon, her_fraction,
                             distance)
    return jnp.concatenate([x_u, x_r]), jnp.concatenate([g_u, g_r]), None

  step_params = training.update_fn(optimizer)

  def update(grads, opt_state, params, target_params):
    params, opt_state = step_params(grads, opt_state, params)
    return (params, optax.incremental_update(params, target_params,
                                             target_tau), opt_state)

  apply_update = mesh_lib.isolated(update) if mesh_groups else update

  def one_step(state: training.TrainState, obs, graph: Graph,
               target_emb: jax.Array, table):
    key = jax.random.fold_in(base_key, state.step)
    x, g, target = sample_pairs(key, graph, target_emb, table)
    edge_key = jax.random.fold_in(key, 1)
    if objective == "qrl":
      nxt, edge_cost, valid = random_edge(edge_key, graph, x)
      args = (obs[x], obs[g], obs[nxt], edge_cost, valid)
      loss_fn = qrl_loss
      target = edge_cost
    else:
      if objective == "value_iteration":
        target = example_target(target_emb[graph.idx[x]], target_emb[g],
                                graph.cost[x], graph.mask[x], x == g)
      elif objective == "expectile":
        nxt, edge_cost, valid = random_edge(edge_key, graph, x)
        target = example_edge_target(target_emb[nxt], target_emb[g],
                                     edge_cost, valid, x == g)
      args = (obs[x], obs[g], target)
      loss_fn = regression_loss
    if mesh_groups:
      (loss, residual), grads = mesh_lib.grouped_value_and_grad(
          loss_fn, mesh_groups, mesh)(state.params, *args)
    else:
      (loss, residual), grads = jax.value_and_grad(loss_fn, has_aux=True)(
          state.params, *mesh_lib.shard_rows(args, mesh))
    params, target_params, opt_state = apply_update(
        grads, state.opt_state, state.params, state.target_params)
    state = state.replace(params=params, target_params=target_params,
                          opt_state=opt_state, step=state.step + 1)
    if mesh_groups and mesh is not None:
      # the diagnostic's sum in one order on every mesh: whole on each device
      target = jax.lax.with_sharding_constraint(target,
                                                mesh_lib.replicated(mesh))
    finite = jnp.isfinite(target)
    metrics = {"plan2vec/loss": loss,
               "plan2vec/abs_residual": jnp.mean(jnp.abs(residual)),
               "plan2vec/mean_target": jnp.sum(jnp.where(finite, target, 0))
                                       / jnp.maximum(jnp.sum(finite), 1)}
    return state, metrics

  def refresh_period(state: training.TrainState, obs, graph: Graph, table):
    target_emb = jax.lax.stop_gradient(
        embed_all(net, state.target_params, obs, mesh=mesh,
                  mesh_groups=mesh_groups))
    if obs.ndim > 2:  # a conv Phi: the steps written out (see `chunk`)
      rows = []
      for _ in range(refresh_every):
        state, row = one_step(state, obs, graph, target_emb, table)
        rows.append(row)
      return state, jax.tree_util.tree_map(lambda *r: jnp.stack(r), *rows)
    return jax.lax.scan(
        lambda s, _: one_step(s, obs, graph, target_emb, table),
        state, None, length=refresh_every)

  def chunk(state: training.TrainState, obs: jax.Array, graph: Graph,
            table=None):
    if (objective == "distillation") != (table is not None):
      raise ValueError("the distillation objective, and only it, takes a "
                       "shortest-path table (objectives.shortest_path_table)")
    if obs.ndim > 2 and mesh_groups:
      raise ValueError("mesh_groups: a conv Phi (images as Phi's input) is "
                       "not supported; set mesh_groups = 0")
    periods = steps_per_call // refresh_every
    if obs.ndim > 2:
      # a conv Phi (obs [N, H, W(, C)]) writes its steps out as a Python
      # loop: XLA's CPU backend runs its convolutions inside a scan about
      # 30x slower, even a scan with unroll=True (measured: 22 s against
      # 0.66 s for one step of 512 pairs on 64x64 frames)
      rows = []
      for _ in range(periods):
        state, row = refresh_period(state, obs, graph, table)
        rows.append(row)
      metrics = jax.tree_util.tree_map(lambda *r: jnp.concatenate(r), *rows)
    else:
      state, metrics = jax.lax.scan(
          lambda s, _: refresh_period(s, obs, graph, table), state, None,
          length=periods)
    return state, jax.tree_util.tree_map(jnp.mean, metrics)

  return jax.jit(chunk, donate_argnums=0,
                 compiler_options=xla_options.conv_compiler_options())


@functools.partial(jax.jit, static_argnames=("net",))
def embed_nodes(net: Network, params: Any, obs: jax.Array) -> jax.Array:
  """Jitted Phi of every node, for evaluation: float32 [N, d].

  One compile per (net, obs shape); `net` is static (hashed by identity).
  """
  return embed_all(net, params, obs)


def embed_every_node(net: Network, params: Any, inputs: np.ndarray,
                     mesh=None) -> np.ndarray:
  """Phi of every node on the host: float32 [N, d], from `inputs` as
  models.phi_inputs gives them. With several processes and images (a conv
  Phi over memory-mapped frames) each process embeds the frames of its own
  rows (`mesh_lib.process_row_ranges`) and the rows are gathered, so no
  process reads the others' frames. Collective then: every process calls
  it."""
  if inputs.ndim > 2 and jax.process_count() > 1:
    return mesh_lib.by_process_rows(
        lambda lo, hi: np.asarray(embed_nodes(net, params,
                                              jnp.asarray(inputs[lo:hi]))),
        len(inputs), mesh)
  return np.asarray(embed_nodes(net, params, jnp.asarray(inputs)))
