"""Planning cost against graph size (paper Fig. 6, right).

For a trained state run, graphs of growing size are built from more
rollouts of the same domain with the run's own local metric (candidates by
nearest observations, then scored by the metric: all pairs at 100 000 nodes
would be 10^10 scores), and every node is embedded with the run's Phi. Then,
per query, three planners:

- `plan2vec_greedy`: 1-step greedy on ||Phi(n) - Phi(g)||; its time is one
  jitted walk per query that stops on arrival (`single_walk`), and also a
  batched full-horizon walk (`planning.greedy_walks`) divided by the queries;
- `astar_phi`: A* with Phi as the heuristic (graph_search.astar);
- `dijkstra`: the same search with no heuristic; its time is scipy's
  single-source Dijkstra on a prebuilt CSR, its count from graph_search.

Arrival is the evaluator's goal region (true distance < success radius), as
in `clean-v1`; ground truth is read here to score, never to plan.
"""

from __future__ import annotations

import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse.csgraph

from p2v_jax import graph as graph_lib
from p2v_jax import graph_search
from p2v_jax import models
from p2v_jax import neighbors as nbr_lib
from p2v_jax import plan2vec as p2v_lib
from p2v_jax import planning
from p2v_jax.data.dataset import TrajectoryDataset

METHODS = ("plan2vec_greedy", "astar_phi", "dijkstra")


@functools.partial(jax.jit, static_argnames=("max_steps",))
def single_walk(graph: graph_lib.Graph, node_emb: jax.Array, pos: jax.Array,
                start: jax.Array, goal: jax.Array, radius: float,
                max_steps: int) -> tuple[jax.Array, jax.Array]:
  """One greedy walk that stops on arrival: (last node, steps) int32 [].

  Each step moves to the neighbour with the lowest ||Phi(n) - Phi(g)||;
  arrival is the evaluator's done signal (true distance < radius), as an
  environment would give it: the walk itself never reads `pos`.
  """

  def arrived(node):
    return jnp.linalg.norm(pos[node] - pos[goal]) < radius

  def cond(carry):
    node, steps = carry
    return (~arrived(node)) & (steps < max_steps)

  def body(carry):
    node, steps = carry
    cand = graph.idx[node]
    cost = jnp.where(graph.mask[node],
                     jnp.linalg.norm(node_emb[cand] - node_emb[goal], axis=-1),
                     jnp.inf)
    return cand[jnp.argmin(cost)], steps + 1

  return jax.lax.while_loop(cond, body, (start, jnp.int32(0)))


def candidate_graph(config, metric, lm_params, ds: TrajectoryDataset,
                    num_candidates: int) -> graph_lib.Graph:
  """The learned graph over `ds` from `num_candidates` nearest observations
  per node, rescored by the local metric (radius, symmetrised)."""
  c = config.graph
  cand = nbr_lib.pixel_candidates(ds.obs, num_candidates)
  scores = nbr_lib.score_candidates(metric, lm_params, ds.obs, cand)
  forced = nbr_lib.trajectory_neighbors(ds.prev_index(), ds.next_index())
  out = nbr_lib.rerank(cand, scores, forced, num_neighbors=c.num_neighbors,
                       radius=c.radius)
  idx, score, valid = out["idx"], out["score"], out["valid"]
  if c.symmetrize:
    idx, score, valid = graph_lib.symmetrize(idx, score, valid,
                                             c.num_neighbors)
  return graph_lib.from_neighbors(idx, score, valid, c.min_cost,
                                  c.cost_offset)


def measure(config, run, ds: TrajectoryDataset, *, queries: int,
            num_candidates: int, seed: int, timing_queries: int = 1000,
            log=print) -> list[dict[str, Any]]:
  """Rows {"nodes", "method", "expanded_per_query", "seconds_per_query",
  "path_length", ...} for one graph size (`run`: pipeline.TrainedRun).

  The counted searches run `queries` pairs; Plan2Vec's batched greedy walk
  is timed on `timing_queries` pairs (a batch amortises the per-step loop
  overhead, as planning many queries at once would) and scipy's Dijkstra
  on the first `queries` sources.
  """
  start_time = time.perf_counter()
  graph = candidate_graph(config, run.metric, run.lm_params, ds,
                          num_candidates)
  build_seconds = time.perf_counter() - start_time
  inputs = models.phi_inputs(config, run.metric, run.lm_params, ds.obs)
  emb = np.asarray(p2v_lib.embed_nodes(run.net, run.params,
                                       jnp.asarray(inputs)), np.float64)
  n = ds.num_frames
  pairs = planning.test_pairs(n, queries, seed)
  radius, horizon = config.eval.success_radius, 4 * config.eval.horizon
  csr = graph_search.Csr.from_graph(graph)
  mat = csr.to_scipy()
  log(f"[planning_cost] {n} nodes: graph {build_seconds:.1f}s, "
      f"{mat.nnz} edges")

  # Plan2Vec greedy: batched, jitted walks (compile outside the timing)
  timing_pairs = planning.test_pairs(n, timing_queries, seed + 1)
  walk = lambda: planning.greedy_walks(
      graph, jnp.asarray(emb, jnp.float32), jnp.asarray(timing_pairs[:, 0]),
      jnp.asarray(timing_pairs[:, 1]), goal_cost=planning.embedding_cost,
      horizon=horizon).block_until_ready()
  walk()
  t0 = time.perf_counter()
  timing_paths = np.asarray(walk())
  greedy_seconds = (time.perf_counter() - t0) / timing_queries
  # The scan walks the whole horizon; a planner that stops on arrival (the
  # evaluator's done signal, as in clean-v1) pays per step, for its hops.
  arrived, arrival_hops = planning.score_walks(
      timing_paths, timing_pairs[:, 1], ds.pos, radius)
  greedy_to_arrival = (greedy_seconds / horizon
                       * float(np.mean(np.maximum(arrival_hops[arrived], 1)))
                       if arrived.any() else float("nan"))
  t0 = time.perf_counter()
  for s in pairs[:, 0]:
    scipy.sparse.csgraph.dijkstra(mat, indices=int(s))
  scipy_seconds = (time.perf_counter() - t0) / queries
  # one query at a time, stopping on arrival: the latency of a single plan
  emb32, pos32 = jnp.asarray(emb, jnp.float32), jnp.asarray(ds.pos)
  one = lambda s, g: single_walk(graph, emb32, pos32, jnp.int32(s),
                                 jnp.int32(g), radius, horizon)
  jax.block_until_ready(one(*pairs[0]))
  t0 = time.perf_counter()
  for s, g in pairs:
    jax.block_until_ready(one(s, g))
  single_seconds = (time.perf_counter() - t0) / queries

  results = {m: [] for m in METHODS}
  counted_seconds = {m: 0.0 for m in METHODS}
  for s, g in pairs:
    region = np.linalg.norm(ds.pos - ds.pos[g], axis=1) < radius
    h = np.linalg.norm(emb - emb[g], axis=1)
    for m, fn in (
        ("plan2vec_greedy",
         lambda: graph_search.greedy_descent(csr, s, region, h, horizon)),
        ("astar_phi", lambda: graph_search.astar(csr, s, region, h)),
        ("dijkstra", lambda: graph_search.astar(csr, s, region))):
      t0 = time.perf_counter()
      results[m].append(fn())
      counted_seconds[m] += time.perf_counter() - t0
  ok = {m: np.array([np.isfinite(r.cost) for r in results[m]])
        for m in METHODS}
  common = ok["plan2vec_greedy"] & ok["astar_phi"] & ok["dijkstra"]
  rows = []
  for m in METHODS:
    hops = np.array([r.hops for r in results[m]], float)
    rows.append({
        "nodes": n, "method": m,
        "expanded_per_query": float(np.mean([r.expanded
                                             for r in results[m]])),
        "seconds_per_query": {"plan2vec_greedy": single_seconds,
                              "astar_phi": counted_seconds[m] / queries,
                              "dijkstra": scipy_seconds}[m],
        "seconds_per_query_python_search": counted_seconds[m] / queries,
        "path_cost": float(np.mean([r.cost for r, k in zip(results[m], ok[m])
                                    if k])) if ok[m].any() else None,
        "path_length": float(hops[ok[m]].mean()) if ok[m].any() else None,
        "path_length_common": float(hops[common].mean()) if common.any()
                              else None,
        "success_rate": float(ok[m].mean()), "queries": queries,
        "timing_queries": timing_queries if m == "plan2vec_greedy"
                          else queries,
        "edges": int(mat.nnz), "graph_build_seconds": build_seconds})
  rows[0].update(
      seconds_per_query_batched_full_horizon=greedy_seconds,
      seconds_per_query_to_arrival=greedy_to_arrival,
      horizon=horizon, timing_success_rate=float(arrived.mean()),
      seconds_note=("seconds_per_query: one jitted walk per query "
                    "(lax.while_loop) that stops on arrival, averaged over "
                    f"the {queries} queries; seconds_per_query_batched_full_"
                    f"horizon: one batched walk of {timing_queries} queries "
                    f"over the full horizon ({horizon} steps) / queries; "
                    "seconds_per_query_to_arrival: that walk's time per step "
                    "x the mean hops to arrival of its successful walks"))
  by = {r["method"]: r for r in rows}
  log(f"[planning_cost] {n} nodes: expanded greedy "
      f"{by['plan2vec_greedy']['expanded_per_query']:.0f} / A* "
      f"{by['astar_phi']['expanded_per_query']:.0f} / Dijkstra "
      f"{by['dijkstra']['expanded_per_query']:.0f}; s/query greedy "
      f"{single_seconds:.2e} one by one ({greedy_seconds:.2e} batched full "
      f"horizon) vs scipy Dijkstra {scipy_seconds:.2e}")
  return rows
