"""Timings of the state stages of a run, each against a matmul ceiling.

The stages are those of a full run (data -> local metric -> all-pairs
neighbour search -> graph -> Plan2Vec -> greedy planning), each timed on its
own next to a plain f32 matmul that serves as the machine's compute ceiling.
Every jitted piece is timed the same way: the first call (compile + run),
then `repeats` steady-state calls, each synchronised with
`jax.block_until_ready` and timed with `time.perf_counter`; the entry keeps
the best (fastest) steady call, and `compile_s` is the first call minus that
best call. The all-pairs search is the slow one, so it gets a single steady
call after its first full call (same shapes, so the first call is the only
compile).

Entries made here: `matmul_f32`, `local_metric_train_step_state`,
`local_metric_allpairs_state`, `plan2vec_update_state`, `greedy_plan_query`,
`dijkstra_query_scipy` and `pipeline_state`. `settings` is always the
benchmark config (experiments/configs/benchmark.py), read by attribute.
timing_suite runs these, image_timings' and graph_timings' in order.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
import optax
import scipy.sparse.csgraph
from flax import nnx

from p2v_jax import graph as graph_lib
from p2v_jax import local_metric as lm
from p2v_jax import neighbors
from p2v_jax import nets
from p2v_jax import planning
from p2v_jax import plan2vec as p2v
from p2v_jax.data import pairs as pairs_lib

Entry = dict[str, Any]
Settings = ml_collections.ConfigDict  # experiments/configs/benchmark.py


def _best_steady(times: list[float]) -> tuple[float, float, float]:
  """(first call, best steady call, compile estimate) from call times."""
  first, steady = times[0], min(times[1:])
  return first, steady, max(first - steady, 0.0)


def time_calls(fn: Callable[[], Any], repeats: int) -> tuple[float, float,
                                                             float, Any]:
  """Times a first call and `repeats` steady calls of a stateless `fn`.

  Args:
    fn: no-argument callable; its output is blocked on.
    repeats: steady-state calls (at least 1).

  Returns:
    (first_s, best steady_s, compile_s, output of the last call).
  """
  times, out = [], None
  for _ in range(1 + max(repeats, 1)):
    start = time.perf_counter()
    out = jax.block_until_ready(fn())
    times.append(time.perf_counter() - start)
  return (*_best_steady(times), out)


def time_chunks(chunk: Callable[..., Any], state: Any, args: tuple,
                repeats: int) -> tuple[float, float, float, Any]:
  """Like `time_calls` for `chunk(state, *args) -> (state, metrics)`.

  The state is threaded through the calls (chunks donate it).

  Returns:
    (first_s, best steady_s, compile_s, final state).
  """
  times = []
  for _ in range(1 + max(repeats, 1)):
    start = time.perf_counter()
    state, metrics = chunk(state, *args)
    jax.block_until_ready((state, metrics))
    times.append(time.perf_counter() - start)
  return (*_best_steady(times), state)


def timing_fields(first: float, steady: float, compile_s: float,
                   repeats: int) -> Entry:
  return dict(device=jax.devices()[0].platform,
              device_kind=jax.devices()[0].device_kind,
              repeats=int(max(repeats, 1)),
              timing=f"best of {max(repeats, 1)} steady-state call(s) after "
                     "a first (compiling) call",
              first_call_s=float(first), steady_s=float(steady),
              compile_s=float(compile_s))


def _linear_flops(layer: nnx.Linear) -> int:
  return 2 * int(layer.in_features) * int(layer.out_features)


def bench_matmul(size: int, repeats: int, seed: int = 0) -> Entry:
  """A jitted [size, size] x [size, size] f32 matmul: the compute ceiling."""
  ka, kb = jax.random.split(jax.random.key(seed))
  a = jax.random.normal(ka, (size, size), jnp.float32)
  b = jax.random.normal(kb, (size, size), jnp.float32)
  fn = jax.jit(jnp.matmul)
  first, steady, compile_s, _ = time_calls(lambda: fn(a, b), repeats)
  flops = 2 * size**3
  return dict(name="matmul_f32", n=size, flops_per_call=flops,
              achieved_gflops=flops / steady / 1e9,
              **timing_fields(first, steady, compile_s, repeats))


def local_metric_forward_flops(metric: lm.LocalMetric, params) -> int:
  """Matmul FLOPs of one StatePairMetric forward on one (x, x') pair.

  Both points go through the embedding; XLA drops the unused halves, so x
  costs one `first_query` and x' one `first_key`; then the head MLP.
  """
  model = metric.net.bind(params)
  return (2 * _linear_flops(model.embed) + _linear_flops(model.first_query)
          + _linear_flops(model.first_key)
          + sum(_linear_flops(layer) for layer in model.head.layers))


def embedding_forward_flops(net: nets.Network, params) -> int:
  """Matmul FLOPs of one StateEmbedding forward on one point."""
  return sum(_linear_flops(layer) for layer in net.bind(params).mlp.layers)


@dataclasses.dataclass
class Context:
  """What the stages pass on: data, trained metric, graph, Plan2Vec."""

  settings: Settings
  dataset: Any = None
  config: Any = None  # the image config (models.* read it); None for states
  metric: lm.LocalMetric | None = None
  metric_params: Any = None
  graph: graph_lib.Graph | None = None
  p2v_net: nets.Network | None = None
  p2v_params: Any = None


def bench_local_metric_train(ctx: Context) -> Entry:
  """Times the jitted local-metric chunk, then trains on (untimed)."""
  s, ds = ctx.settings, ctx.dataset
  obs = ds.obs
  net, params = nets.init_network(
      lambda r: nets.StatePairMetric(obs.shape[1], obs.mean(0), obs.std(0),
                                     rngs=r), s.seed)
  metric = lm.LocalMetric(net)
  optimizer = optax.adam(1e-3)
  tables = pairs_lib.build_pair_tables(ds, np.unique(ds.traj_id))
  data = lm.PairData.from_tables(obs, tables)
  state = lm.init_state(params, optimizer)
  chunk = lm.make_train_chunk(metric, optimizer, s.lm_batch,
                              s.lm_steps_per_call, s.seed)
  first, steady, compile_s, state = time_chunks(chunk, state, (data,),
                                                s.repeats)
  done = (1 + max(s.repeats, 1)) * s.lm_steps_per_call
  for _ in range(max(s.lm_train_steps - done, 0) // s.lm_steps_per_call):
    state, _ = chunk(state, data)
  ctx.metric = metric
  ctx.metric_params = jax.block_until_ready(state.params)
  forward = local_metric_forward_flops(metric, state.params)
  per_step = 3 * forward * s.lm_batch
  steps_per_s = s.lm_steps_per_call / steady
  return dict(
      name="local_metric_train_step_state", batch=s.lm_batch,
      steps_per_call=s.lm_steps_per_call, steps_per_s=steps_per_s,
      flops_per_step=per_step, achieved_gflops=steps_per_s * per_step / 1e9,
      flops_note=(
          f"MLP matmul FLOPs only, 2*in*out per Linear: forward per pair = "
          f"2 x embed + first_query + first_key + head = {forward}; "
          f"forward + backward ~ 3 x forward, x batch {s.lm_batch} = "
          f"{per_step} per step; sampling, elementwise ops and Adam not "
          "counted"),
      **timing_fields(first, steady, compile_s, s.repeats))


def timed_search(ctx: Context) -> tuple[float, float, float]:
  """Times `search_neighbors` on ctx's data and metric; keeps the graph.

  Returns:
    (first call s, steady call s, compile s).
  """
  s, ds = ctx.settings, ctx.dataset
  forced = neighbors.trajectory_neighbors(ds.prev_index(), ds.next_index())

  def search():
    return neighbors.search_neighbors(
        ctx.metric, ctx.metric_params, ds.obs, forced,
        num_neighbors=s.num_neighbors, radius=s.radius)

  first, steady, compile_s, out = time_calls(search, s.allpairs_repeats)
  ctx.graph = graph_lib.from_neighbors(out["idx"], out["score"], out["valid"])
  return first, steady, compile_s


@functools.partial(jax.jit, static_argnums=0)
def _apply_module(graphdef: nnx.GraphDef, state: nnx.State,
                  x: jax.Array) -> jax.Array:
  return nnx.merge(graphdef, state)(x)


def head_layers_gflops(metric: lm.LocalMetric, params, rows: int,
                       repeats: int, seed: int = 0) -> float:
  """GFLOP/s of the state metric's own dense layers on a ready [rows, H]
  input: the ceiling of its layer shapes, without pairing or top-k.

  `rows` is one key block of one query chunk (C x key_block), the matmul
  shape the all-pairs search runs; the trained weights, random ReLU inputs.
  """
  model = metric.net.bind(params)
  if not isinstance(model, nets.StatePairMetric):
    raise TypeError(f"head_layers_gflops: the state metric's dense head is "
                    f"timed, got {type(model).__name__}")
  head = model.head
  width = int(head.layers[0].in_features)
  inputs = jax.nn.relu(jax.random.normal(jax.random.key(seed), (rows, width)))
  graphdef, state = nnx.split(head)
  _, steady, _, _ = time_calls(lambda: _apply_module(graphdef, state, inputs),
                               repeats)
  flops = rows * sum(_linear_flops(layer) for layer in head.layers)
  return flops / steady / 1e9


def bench_allpairs(ctx: Context) -> Entry:
  """Times `neighbors.search_neighbors` over all n points and keeps the graph.

  The first full call compiles and runs; the following full call(s), with the
  same shapes, are the steady state.
  """
  s, ds = ctx.settings, ctx.dataset
  first, steady, compile_s = timed_search(ctx)
  n = ds.num_frames
  pair_flops = ctx.metric.pair_flops(ctx.metric_params)
  pairs_per_s = n * n / steady
  summary = graph_lib.summary(ctx.graph, ds.traj_id)
  achieved = pairs_per_s * pair_flops / 1e9
  layers = head_layers_gflops(
      ctx.metric, ctx.metric_params,
      neighbors.CHUNK_SIZE * neighbors.KEY_BLOCK, s.matmul_min_repeats)
  return dict(
      name="local_metric_allpairs_state", n=n, num_neighbors=s.num_neighbors,
      radius=s.radius, pairs_per_s=pairs_per_s, pair_flops=pair_flops,
      achieved_gflops=achieved, head_layers_gflops=layers,
      fraction_of_head_layers=achieved / layers,
      flops_note=("metric.pair_flops per scored pair (head MLP on "
                  "pre-encoded halves, add + relu included) x n^2 pairs; "
                  "the per-node encoding and top-k are not counted but are "
                  "inside the timed call"),
      graph_edges=summary["edges"], graph_mean_degree=summary["mean_degree"],
      **timing_fields(first, steady, compile_s, s.allpairs_repeats))


def plan2vec_call_flops(s: Settings, forward: int, latent: int, n: int,
                         k: int) -> tuple[int, int, int]:
  """(pairs per step, neighbour distances per step, FLOPs per chunk call).

  Args:
    s: the chunk's batch settings.
    forward: matmul FLOPs of one Phi forward on one point.
    latent: Phi's embedding size.
    n: graph nodes.
    k: neighbour slots per node.
  """
  batch = s.p2v_uniform_batch + s.p2v_rollout_agents * s.p2v_rollout_horizon
  # 3 elementwise FLOPs (sub, square, add) per embedding coordinate of each
  # neighbour distance, in the rollouts and in the Bellman targets.
  distances = (s.p2v_rollout_agents * s.p2v_rollout_horizon + batch) * k
  per_step = 3 * forward * 2 * batch + 3 * latent * distances
  # refresh_every=1: the target embeddings of all n nodes are recomputed
  # every step, as in the default config.
  per_call = s.p2v_steps_per_call * (n * forward + per_step)
  return batch, distances, per_call


def bench_plan2vec(ctx: Context) -> Entry:
  """Times the jitted Plan2Vec chunk on the graph."""
  s, ds = ctx.settings, ctx.dataset
  obs = ds.obs
  net, params = nets.init_network(
      lambda r: nets.StateEmbedding(obs.shape[1], obs.mean(0), obs.std(0),
                                    latent=s.p2v_latent, rngs=r), s.seed)
  optimizer = optax.adam(1e-3)
  chunk = p2v.make_train_chunk(
      net, optimizer, uniform_batch=s.p2v_uniform_batch,
      rollout_agents=s.p2v_rollout_agents,
      rollout_horizon=s.p2v_rollout_horizon, epsilon=0.2, her_fraction=0.5,
      target_tau=1.0, steps_per_call=s.p2v_steps_per_call, refresh_every=1,
      seed=s.seed, huber_delta=1.0)
  obs_d = jnp.asarray(obs)
  state = p2v.init_state(params, optimizer)
  first, steady, compile_s, state = time_chunks(
      chunk, state, (obs_d, ctx.graph), s.repeats)
  ctx.p2v_net, ctx.p2v_params = net, state.params

  n, k = ctx.graph.idx.shape
  forward = embedding_forward_flops(net, state.params)
  batch, distances, per_call = plan2vec_call_flops(s, forward, s.p2v_latent,
                                                    n, k)
  calls_per_s = 1.0 / steady
  return dict(
      name="plan2vec_update_state", n=n, batch=batch,
      steps_per_call=s.p2v_steps_per_call,
      steps_per_s=s.p2v_steps_per_call * calls_per_s,
      flops_per_call=per_call, achieved_gflops=calls_per_s * per_call / 1e9,
      flops_note=(
          f"approximate: Phi forward = {forward} matmul FLOPs per point "
          f"(2*in*out per Linear); per step one target forward over all "
          f"{n} nodes, plus forward + backward ~ 3 x forward on "
          f"x and g for {batch} pairs, plus 3 * latent FLOPs for each of "
          f"the {distances} neighbour distances (rollouts and Bellman "
          "targets); gathers, Adam and the target update not counted"),
      **timing_fields(first, steady, compile_s, s.repeats))


def bench_greedy_and_dijkstra(ctx: Context) -> tuple[Entry, Entry]:
  """Times batched greedy walks and single-source scipy Dijkstra."""
  s = ctx.settings
  n = ctx.graph.num_nodes
  queries = planning.test_pairs(n, s.greedy_queries, s.seed + 1)
  node_emb = p2v.embed_nodes(ctx.p2v_net, ctx.p2v_params,
                             jnp.asarray(ctx.dataset.obs))
  starts, goals = jnp.asarray(queries[:, 0]), jnp.asarray(queries[:, 1])

  def walks():
    return planning.greedy_walks(ctx.graph, node_emb, starts, goals,
                                 goal_cost=planning.embedding_cost,
                                 horizon=s.greedy_horizon)

  first, steady, compile_s, _ = time_calls(walks, s.repeats)
  greedy = dict(
      name="greedy_plan_query", n=n, queries=s.greedy_queries,
      horizon=s.greedy_horizon, queries_per_s=s.greedy_queries / steady,
      seconds_per_query=steady / s.greedy_queries,
      **timing_fields(first, steady, compile_s, s.repeats))

  sources = queries[:s.dijkstra_sources, 0]

  def one_by_one(solve):
    for src in sources:
      solve(np.array([src]))

  def time_sources(solve):
    best = math.inf
    for _ in range(max(s.repeats, 1)):
      start = time.perf_counter()
      one_by_one(solve)
      best = min(best, time.perf_counter() - start)
    return best / len(sources)

  per_query = time_sources(lambda src: graph_lib.dijkstra_costs(ctx.graph,
                                                                src))
  start = time.perf_counter()
  csr = graph_lib.to_csr(ctx.graph, "cost")
  csr_build_s = time.perf_counter() - start
  prebuilt = time_sources(lambda src: scipy.sparse.csgraph.dijkstra(
      csr, directed=True, indices=src))
  dijkstra = dict(
      name="dijkstra_query_scipy", n=n, edges=int(csr.nnz),
      sources=len(sources), queries_per_s=1.0 / per_query,
      seconds_per_query=per_query,
      prebuilt_csr_seconds_per_query=prebuilt, csr_build_s=csr_build_s,
      note=("graph.dijkstra_costs on one source per call (rebuilds the "
            "scipy CSR each call; prebuilt_csr_* reuses one CSR); one "
            "query = costs from one source to every node"),
      device=jax.devices()[0].platform, repeats=int(max(s.repeats, 1)),
      timing=(f"best of {max(s.repeats, 1)} passes over {len(sources)} "
              "sources, divided by the number of sources"))
  greedy["greedy_speedup_vs_dijkstra"] = per_query / greedy[
      "seconds_per_query"]
  greedy["greedy_speedup_vs_dijkstra_prebuilt_csr"] = prebuilt / greedy[
      "seconds_per_query"]
  greedy["note"] = (f"one batched call walks all {s.greedy_queries} queries "
                    f"for {s.greedy_horizon} steps; speedups compare "
                    "seconds per query (throughput)")
  return greedy, dijkstra


def bench_pipeline(run_pipeline: Callable[[], dict[str, Any]]) -> Entry:
  """One whole pipeline run (data .. evaluation), timed by its own stages."""
  start = time.perf_counter()
  results = run_pipeline()
  wall = time.perf_counter() - start
  return {"name": "pipeline_state", "wall_s": wall,
          "stage_s": results["timings_s"],
          "nodes": results["graph"]["nodes"],
          "success_rate": results["success_rate"],
          "path_ratio": results["path_ratio"],
          "device": jax.devices()[0].platform, "repeats": 1}
