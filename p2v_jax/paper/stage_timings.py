"""Timings of each stage of the pipeline, as a list of JSON-ready entries.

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

Entry names are a stable contract: `matmul_f32`,
`local_metric_train_step_state`, `local_metric_allpairs_state`,
`plan2vec_update_state`, `greedy_plan_query` and `dijkstra_query_scipy`,
then (GRAPH_NAMES) `graph_build` (graph_timings: the host graph build on
synthetic candidates);
given an image dataset, also (IMAGE_NAMES) `render_image`,
`local_metric_train_step_image`, `image_neighbor_search` and
`plan2vec_update_image`, with the networks of the image config (siamese conv
local metric, Phi an MLP head over its frozen encoder). Rendering is timed
by the caller (this module never imports mujoco) and passed in as a dict.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np
import optax
import scipy.sparse.csgraph
from flax import nnx

from p2v_jax import graph as graph_lib
from p2v_jax import local_metric as lm
from p2v_jax import models
from p2v_jax import neighbors
from p2v_jax import nets
from p2v_jax import planning
from p2v_jax import plan2vec as p2v
from p2v_jax.data import pairs as pairs_lib
from p2v_jax.paper import graph_timings

Entry = dict[str, Any]

REQUIRED_NAMES = ("matmul_f32", "local_metric_train_step_state",
                  "local_metric_allpairs_state", "plan2vec_update_state",
                  "greedy_plan_query", "dijkstra_query_scipy")
GRAPH_NAMES = ("graph_build",)
IMAGE_NAMES = ("render_image", "local_metric_train_step_image",
               "image_neighbor_search", "plan2vec_update_image")
ROLLOUT_LEN = 10


@dataclasses.dataclass(frozen=True)
class Settings:
  """What to benchmark, and how hard.

  Attributes:
    n: number of state points wanted; the data has n // 10 rollouts of 10
      frames (at least one rollout).
    layout: layout name or path (used by the binary to generate the data).
    repeats: steady-state calls per timed piece (the all-pairs search uses
      `allpairs_repeats` instead).
    seed: seed of the data, the networks and the query pairs.
    matmul_size: side of the square f32 matmul.
    matmul_min_repeats: the matmul gets at least this many steady calls
      (they are cheap, and its best call is the ceiling every fraction is
      measured against).
    lm_batch: local-metric train batch.
    lm_steps_per_call: train steps per jitted local-metric chunk.
    lm_train_steps: further local-metric training (untimed) before the
      neighbour search, so that the graph resembles a real run's.
    num_neighbors: K of the neighbour search.
    radius: score radius of the neighbour search.
    allpairs_repeats: steady-state calls of the all-pairs search.
    p2v_latent: Plan2Vec embedding size.
    p2v_uniform_batch, p2v_rollout_agents, p2v_rollout_horizon,
      p2v_steps_per_call: the Plan2Vec chunk's batch settings.
    greedy_queries: (start, goal) pairs in the greedy batch.
    greedy_horizon: steps of each greedy walk.
    dijkstra_sources: single-source Dijkstra calls per timed repeat.
    image_lm_batch: image local-metric train batch (pairs).
    image_lm_steps_per_call: train steps per unrolled image chunk (XLA-CPU
      convolutions inside a while loop are ~30x slower, so the chunk is
      unrolled and kept short).
    image_lm_train_steps: further image local-metric training (untimed)
      before the image neighbour search.
    graph_n: nodes of the synthetic graph build (0: n).
    graph_candidates: candidates per node of the synthetic graph build
      (the planning-cost sweep's 64); its K is num_neighbors, its radius
      `radius`.
  """

  n: int = 10000
  layout: str = "c_maze"
  repeats: int = 3
  seed: int = 0
  matmul_size: int = 2048
  matmul_min_repeats: int = 5
  lm_batch: int = 256
  lm_steps_per_call: int = 100
  lm_train_steps: int = 3000
  num_neighbors: int = 128
  radius: float = 1.0
  allpairs_repeats: int = 1
  p2v_latent: int = 64
  p2v_uniform_batch: int = 256
  p2v_rollout_agents: int = 32
  p2v_rollout_horizon: int = 8
  p2v_steps_per_call: int = 5
  greedy_queries: int = 500
  greedy_horizon: int = 50
  dijkstra_sources: int = 10
  image_lm_batch: int = 128
  image_lm_steps_per_call: int = 10
  image_lm_train_steps: int = 300
  graph_n: int = 0
  graph_candidates: int = 64


def smoke_settings(**overrides: Any) -> Settings:
  """Small settings (n 1000, one repeat) that finish in seconds."""
  values = dict(n=1000, repeats=1, lm_train_steps=300, dijkstra_sources=5,
                image_lm_train_steps=0)
  values.update(overrides)
  return Settings(**values)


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


def _timing_fields(first: float, steady: float, compile_s: float,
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
              **_timing_fields(first, steady, compile_s, repeats))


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
class _Context:
  """What the stages pass on: data, trained metric, graph, Plan2Vec."""

  settings: Settings
  dataset: Any = None
  config: Any = None  # the image config (models.* read it); None for states
  metric: lm.LocalMetric | None = None
  metric_params: Any = None
  graph: graph_lib.Graph | None = None
  p2v_net: nets.Network | None = None
  p2v_params: Any = None


def bench_local_metric_train(ctx: _Context) -> Entry:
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
      **_timing_fields(first, steady, compile_s, s.repeats))


def _timed_search(ctx: _Context) -> tuple[float, float, float]:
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


def bench_allpairs(ctx: _Context) -> Entry:
  """Times `neighbors.search_neighbors` over all n points and keeps the graph.

  The first full call compiles and runs; the following full call(s), with the
  same shapes, are the steady state.
  """
  s, ds = ctx.settings, ctx.dataset
  first, steady, compile_s = _timed_search(ctx)
  n = ds.num_frames
  pair_flops = ctx.metric.pair_flops(ctx.metric_params)
  pairs_per_s = n * n / steady
  summary = graph_lib.summary(ctx.graph, ds.traj_id)
  return dict(
      name="local_metric_allpairs_state", n=n, num_neighbors=s.num_neighbors,
      radius=s.radius, pairs_per_s=pairs_per_s, pair_flops=pair_flops,
      achieved_gflops=pairs_per_s * pair_flops / 1e9,
      flops_note=("metric.pair_flops per scored pair (head MLP on "
                  "pre-encoded halves, add + relu included) x n^2 pairs; "
                  "the per-node encoding and top-k are not counted but are "
                  "inside the timed call"),
      graph_edges=summary["edges"], graph_mean_degree=summary["mean_degree"],
      **_timing_fields(first, steady, compile_s, s.allpairs_repeats))


def _plan2vec_call_flops(s: Settings, forward: int, latent: int, n: int,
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


def bench_plan2vec(ctx: _Context) -> Entry:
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
  batch, distances, per_call = _plan2vec_call_flops(s, forward, s.p2v_latent,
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
      **_timing_fields(first, steady, compile_s, s.repeats))


def bench_greedy_and_dijkstra(ctx: _Context) -> tuple[Entry, Entry]:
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
      **_timing_fields(first, steady, compile_s, s.repeats))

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


def render_timing_from_meta(meta: dict[str, Any], images: int
                            ) -> dict[str, Any]:
  """The render timing that `generate(obs="image")` records in its meta.

  Args:
    meta: the dataset's meta (render_s, render_setup_s, image_size,
      mujoco_gl, as data_gen.navigation writes them).
    images: frames rendered (the dataset's frame count).

  Returns:
    The dict `bench_render` takes.

  Raises:
    ValueError: meta holds no render timing (not a freshly generated image
      dataset).
  """
  if "render_s" not in meta:
    raise ValueError("the image dataset's meta has no render timing "
                     "(render_s); pass render_timing to run_all")
  return dict(images=int(images), render_s=float(meta["render_s"]),
              setup_s=float(meta.get("render_setup_s", 0.0)),
              image_size=int(meta.get("image_size", 0)),
              mujoco_gl=str(meta.get("mujoco_gl", "")),
              source="data_gen.navigation.generate meta")


def bench_render(timing: dict[str, Any]) -> Entry:
  """`render_image` from a render timing measured by the caller.

  Args:
    timing: images (frames rendered), render_s (seconds rendering them,
      renderer set-up excluded); optional setup_s (opening the renderer),
      wall_s (the whole timed call, physics included), image_size,
      mujoco_gl and source.

  Returns:
    The entry, with images_per_s = images / render_s.
  """
  images, render_s = int(timing["images"]), float(timing["render_s"])
  entry = dict(
      name="render_image", n=images,
      image_size=int(timing.get("image_size", 0)),
      images_per_s=images / max(render_s, 1e-9), render_s=render_s,
      setup_s=float(timing.get("setup_s", 0.0)),
      mujoco_gl=str(timing.get("mujoco_gl", "")),
      source=str(timing.get("source", "caller")),
      note=("MuJoCo offscreen rendering of top-down grey frames on the host "
            "(not on the JAX device): one pass over the dataset's "
            "positions, renderer set-up (setup_s) excluded"),
      device=jax.devices()[0].platform, repeats=1,
      timing="one timed pass, measured by the caller")
  if "wall_s" in timing:
    entry["wall_s"] = float(timing["wall_s"])
  return entry


def _siamese(ctx: _Context) -> nets.SiameseMetric:
  model = ctx.metric.net.bind(ctx.metric_params)
  if not isinstance(model, nets.SiameseMetric):
    raise ValueError("the image benchmark needs the siamese local metric "
                     "(local_metric.arch='siamese')")
  return model


def bench_local_metric_train_image(ctx: _Context) -> Entry:
  """Times the unrolled siamese chunk, then trains on (untimed)."""
  s, ds, c = ctx.settings, ctx.dataset, ctx.config
  metric, params = models.build_local_metric(c, ds.obs, s.seed)
  ctx.metric, ctx.metric_params = metric, params
  encoder = _siamese(ctx).encoder
  optimizer = optax.adam(c.local_metric.learning_rate)
  tables = pairs_lib.build_pair_tables(ds, np.unique(ds.traj_id),
                                       c.local_metric.max_k)
  data = lm.PairData.from_tables(ds.obs, tables)
  state = lm.init_state(params, optimizer)
  steps = s.image_lm_steps_per_call
  chunk = lm.make_train_chunk(metric, optimizer, s.image_lm_batch, steps,
                              s.seed, unroll=True)
  first, steady, compile_s, state = time_chunks(chunk, state, (data,),
                                                s.repeats)
  done = (1 + max(s.repeats, 1)) * steps
  for _ in range(max(s.image_lm_train_steps - done, 0) // steps):
    state, _ = chunk(state, data)
  ctx.metric_params = jax.block_until_ready(state.params)
  image_flops = encoder.flops_per_image(ds.obs.shape[1])
  per_step = 3 * 2 * image_flops * s.image_lm_batch
  steps_per_s = steps / steady
  return dict(
      name="local_metric_train_step_image", batch=s.image_lm_batch,
      steps_per_call=steps, unroll=True, steps_per_s=steps_per_s,
      encoder_flops_per_image=image_flops, flops_per_step=per_step,
      achieved_gflops=steps_per_s * per_step / 1e9,
      flops_note=(
          f"ConvEncoder.flops_per_image() = {image_flops} (convs and dense "
          f"layers, 2 FLOPs per multiply-add) x 2 images per pair x batch "
          f"{s.image_lm_batch} x 3 (forward + backward) = {per_step} per "
          "step; space-to-depth, the L2 distance, pair sampling, the loss "
          "and Adam not counted"),
      **_timing_fields(first, steady, compile_s, s.repeats))


def bench_image_search(ctx: _Context) -> Entry:
  """Times the siamese all-pairs search over all n images; keeps the graph.

  One call encodes every image, then scores all n^2 embedding distances and
  keeps the top K per row (`neighbors.search_neighbors`).
  """
  s, ds = ctx.settings, ctx.dataset
  first, steady, compile_s = _timed_search(ctx)
  n = ds.num_frames
  image_flops = _siamese(ctx).encoder.flops_per_image(ds.obs.shape[1])
  pair_flops = ctx.metric.pair_flops(ctx.metric_params)
  per_call = n * image_flops + n * n * pair_flops
  summary = graph_lib.summary(ctx.graph, ds.traj_id)
  return dict(
      name="image_neighbor_search", n=n, num_neighbors=s.num_neighbors,
      radius=s.radius, seconds=steady, pairs_per_s=n * n / steady,
      encoder_flops_per_image=image_flops, pair_flops=pair_flops,
      flops_per_call=per_call, achieved_gflops=per_call / steady / 1e9,
      flops_note=(
          f"encoder FLOPs for the n = {n} images (ConvEncoder."
          f"flops_per_image() = {image_flops} each) + metric.pair_flops = "
          f"3 x latent = {pair_flops} per embedding distance x n^2 pairs; "
          "encode_all pads the images to whole chunks and the keys to whole "
          "blocks, and that padding's work, the top-k and the host copies "
          "are not counted but are inside the timed call"),
      graph_edges=summary["edges"], graph_mean_degree=summary["mean_degree"],
      **_timing_fields(first, steady, compile_s, s.allpairs_repeats))


def bench_plan2vec_image(ctx: _Context) -> Entry:
  """Times the Plan2Vec chunk on the image graph, Phi over conv features."""
  s, ds, c = ctx.settings, ctx.dataset, ctx.config
  inputs = models.phi_inputs(c, ctx.metric, ctx.metric_params, ds.obs)
  net, params = models.build_embedding(c, inputs, s.seed)
  optimizer = optax.adam(1e-3)
  # refresh_every=1 (the config's default) is what the FLOP count assumes.
  chunk = p2v.make_train_chunk(
      net, optimizer, uniform_batch=s.p2v_uniform_batch,
      rollout_agents=s.p2v_rollout_agents,
      rollout_horizon=s.p2v_rollout_horizon, epsilon=c.plan2vec.epsilon,
      her_fraction=c.plan2vec.her_fraction,
      target_tau=c.plan2vec.target_tau, steps_per_call=s.p2v_steps_per_call,
      refresh_every=1, seed=s.seed, huber_delta=c.plan2vec.huber_delta)
  state = p2v.init_state(params, optimizer)
  first, steady, compile_s, state = time_chunks(
      chunk, state, (jnp.asarray(inputs), ctx.graph), s.repeats)
  n, k = ctx.graph.idx.shape
  forward = embedding_forward_flops(net, state.params)
  latent = int(c.plan2vec.latent)
  batch, distances, per_call = _plan2vec_call_flops(s, forward, latent, n, k)
  calls_per_s = 1.0 / steady
  return dict(
      name="plan2vec_update_image", n=n, batch=batch,
      steps_per_call=s.p2v_steps_per_call,
      steps_per_s=s.p2v_steps_per_call * calls_per_s,
      input_features=int(inputs.shape[1]), latent=latent,
      flops_per_call=per_call, achieved_gflops=calls_per_s * per_call / 1e9,
      flops_note=(
          "no convolution runs in this update: the conv encoder is the "
          "frozen local-metric trunk, its features of the n images are "
          f"computed once ({inputs.shape[1]} per image) and Phi is the MLP "
          f"head {tuple(c.plan2vec.hidden)} -> {latent} over them. "
          f"Approximate: Phi forward = {forward} matmul FLOPs per node "
          f"(2*in*out per Linear); per step one target forward over all "
          f"{n} nodes, plus forward + backward ~ 3 x forward on x and g "
          f"for {batch} pairs, plus 3 * latent FLOPs for each of the "
          f"{distances} neighbour distances; gathers, Adam and the target "
          "update not counted"),
      **_timing_fields(first, steady, compile_s, s.repeats))


def _image_render_timing(image_dataset: Any, image_config: Any,
                         render_timing: dict[str, Any] | None
                         ) -> dict[str, Any]:
  """Checks the image inputs of `run_all`; returns the render timing."""
  if not image_dataset.is_image:
    raise ValueError("image_dataset must hold uint8 image frames")
  if image_config is None:
    raise ValueError("image_dataset needs image_config (a navigation image "
                     "config: its local_metric and plan2vec sections)")
  if image_config.local_metric.arch != "siamese":
    raise ValueError("the image benchmark needs local_metric.arch="
                     f"'siamese', got {image_config.local_metric.arch!r}")
  if render_timing is None:
    render_timing = render_timing_from_meta(image_dataset.meta,
                                            image_dataset.num_frames)
  return render_timing


def image_entries(settings: Settings, image_dataset: Any, image_config: Any,
                  render_timing: dict[str, Any]) -> Iterator[Entry]:
  """Yields the IMAGE_NAMES entries in order, each as soon as it is done.

  Args:
    settings: what to run (n is the dataset's).
    image_dataset: TrajectoryDataset of uint8 [N, S, S] frames.
    image_config: a navigation image config (experiments/configs/nav.py,
      `<layout>_image`): its local_metric (siamese) and plan2vec sections
      pick the networks, as models.* do for a pipeline run.
    render_timing: the dict `bench_render` takes.
  """
  ctx = _Context(settings, dataset=image_dataset, config=image_config)
  yield bench_render(render_timing)
  yield bench_local_metric_train_image(ctx)
  yield bench_image_search(ctx)
  yield bench_plan2vec_image(ctx)


def _plain(value: Any) -> Any:
  """Numpy scalars -> Python numbers, so entries are JSON-serialisable."""
  if isinstance(value, (np.integer, np.bool_)):
    return value.item()
  if isinstance(value, np.floating):
    return float(value)
  return value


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


def bench_graph_build(settings: Settings) -> Entry:
  """`graph_build` at settings.graph_n (or n) nodes."""
  s = settings
  return graph_timings.bench_graph_build(
      s.graph_n or s.n, s.graph_candidates, s.num_neighbors, s.radius,
      s.repeats, s.seed)


STANDALONE = {"matmul_f32": lambda s: bench_matmul(
                  s.matmul_size, max(s.repeats, s.matmul_min_repeats),
                  s.seed),
              "graph_build": bench_graph_build}


def run_only(settings: Settings, names: list[str],
             log: Callable[[str], None] | None = None) -> list[Entry]:
  """The entries `names` (keys of STANDALONE: no dataset needed), in order.

  Raises:
    ValueError: a name is not in STANDALONE.
  """
  unknown = [name for name in names if name not in STANDALONE]
  if unknown:
    raise ValueError(f"cannot run {unknown} alone; choose from "
                     f"{sorted(STANDALONE)}")
  entries = []
  for name in names:
    entries.append({k: _plain(v) for k, v in
                    STANDALONE[name](settings).items()})
    if log is not None:
      log(f"[benchmark] {name} done")
  return entries


def run_all(settings: Settings, dataset: Any,
            log: Callable[[str], None] | None = None,
            run_pipeline: Callable[[], dict[str, Any]] | None = None,
            image_dataset: Any = None, image_config: Any = None,
            render_timing: dict[str, Any] | None = None) -> list[Entry]:
  """Runs every benchmark; returns the entries in pipeline order.

  Args:
    settings: what to run.
    dataset: the TrajectoryDataset of state frames to benchmark on (the
      binary generates it with data_gen; this module never imports mujoco).
    log: optional progress callback, given one line per finished entry.
    run_pipeline: optional callable running a whole pipeline and returning
      its results.json dict; adds a `pipeline_state` entry.
    image_dataset: optional TrajectoryDataset of uint8 image frames; adds
      the IMAGE_NAMES entries.
    image_config: the navigation image config whose networks those entries
      time (required with image_dataset).
    render_timing: the rendering timing for `render_image` (see
      `bench_render`); None reads it from image_dataset.meta, which
      `generate(obs="image")` fills.

  Returns:
    One dict per entry of REQUIRED_NAMES, GRAPH_NAMES (then IMAGE_NAMES with
    image_dataset, then `pipeline_state` with run_pipeline).

  Raises:
    ValueError: bad image inputs (checked before anything runs).
  """
  if image_dataset is not None:
    render_timing = _image_render_timing(image_dataset, image_config,
                                         render_timing)
  ctx = _Context(settings, dataset=dataset)
  entries = []

  def record(entry: Entry) -> None:
    entries.append({k: _plain(v) for k, v in entry.items()})
    if log is not None:
      log(f"[benchmark] {entry['name']} done")

  record(bench_matmul(settings.matmul_size,
                      max(settings.repeats, settings.matmul_min_repeats),
                      settings.seed))
  record(bench_local_metric_train(ctx))
  allpairs = bench_allpairs(ctx)
  allpairs["fraction_of_matmul"] = (allpairs["achieved_gflops"]
                                    / entries[0]["achieved_gflops"])
  record(allpairs)
  record(bench_plan2vec(ctx))
  greedy, dijkstra = bench_greedy_and_dijkstra(ctx)
  record(greedy)
  record(dijkstra)
  record(bench_graph_build(settings))
  if image_dataset is not None:
    for entry in image_entries(settings, image_dataset, image_config,
                               render_timing):
      if "achieved_gflops" in entry:
        entry["fraction_of_matmul"] = (entry["achieved_gflops"]
                                       / entries[0]["achieved_gflops"])
      record(entry)
  if run_pipeline is not None:
    record(bench_pipeline(run_pipeline))
  return entries


_HEADLINE = ("achieved_gflops", "steps_per_s", "pairs_per_s", "queries_per_s",
             "images_per_s", "nodes_per_s")


def format_table(entries: list[Entry]) -> str:
  """A short human-readable table of the entries."""
  rows = [("name", "throughput", "GFLOP/s", "compile_s", "extra")]
  for e in entries:
    rate = next((f"{e[k]:.4g} {k[:-6]}/s" for k in _HEADLINE[1:] if k in e),
                "-")
    extra = ""
    if "fraction_of_matmul" in e:
      extra = f"fraction_of_matmul={e['fraction_of_matmul']:.3f}"
    elif "greedy_speedup_vs_dijkstra" in e:
      extra = f"speedup_vs_dijkstra={e['greedy_speedup_vs_dijkstra']:.3g}"
    rows.append((e["name"], rate,
                 f"{e['achieved_gflops']:.4g}" if "achieved_gflops" in e
                 else "-",
                 f"{e['compile_s']:.3f}" if "compile_s" in e else "-", extra))
  widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
  return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip()
                   for r in rows)
