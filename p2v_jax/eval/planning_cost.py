"""Planning cost against graph size (paper Fig. 6, right).

For a trained state run, graphs of growing size are built from more
rollouts of the same domain with the run's own local metric (candidates by
nearest observations, then scored by the metric: all pairs at 100 000 nodes
would be 10^10 scores), and every node is embedded with the run's Phi. Then,
per query, three planners:

- `plan2vec_greedy`: 1-step greedy on ||Phi(n) - Phi(g)||; its time is one
  walk per query that stops on arrival, in numpy (`host_walk`, the counted
  `graph_search.greedy_descent` computing h per step); the same walk jitted
  (`single_walk`) and a batched full-horizon walk (`planning.greedy_walks`)
  are reported beside it;
- `astar_phi`: A* with h(n) = alpha * ||Phi(n) - Phi(g)|| (graph_search.astar),
  alpha calibrated on separate queries (`calibrate_scale`): the largest
  scale whose paths cost at most (1 + tolerance) x Dijkstra's. Phi was
  fitted to its own training graph, so on a graph of another density its
  distances are off by a factor; unscaled Phi (alpha = 1) and the provably
  consistent alpha are reported in the same row;
- `sptm_full`: full search, Dijkstra (the same search with no heuristic;
  the name of the full-search baseline everywhere); its time is scipy's
  single-source Dijkstra on a prebuilt CSR, its count from graph_search.
  Rows of older runs named it `dijkstra` (`renamed_rows` renames them).

Each graph is searched under two edge costs (`with_edge_cost`): "unit" (one
per edge: path cost = path length in hops, so Dijkstra returns the shortest
path) and "score" (the config's floored local-metric scores, what value
iteration was trained on). Greedy never reads costs.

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

METHODS = ("plan2vec_greedy", "astar_phi", "sptm_full")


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
    nxt = p2v_lib.greedy_step(
        cand, graph.mask[node],
        jnp.linalg.norm(node_emb[cand] - node_emb[goal][None], axis=-1))
    return nxt, steps + 1

  return jax.lax.while_loop(cond, body, (start, jnp.int32(0)))


def _optimal_costs(csr, pairs, regions) -> np.ndarray:
  return np.array([graph_search.astar(csr, s, r).cost
                   for (s, _), r in zip(pairs, regions)])


def _astar_runs(csr, emb, pairs, regions, scale):
  return [graph_search.astar(
      csr, s, r, graph_search.region_heuristic(emb, g, r, scale))
          for (s, g), r in zip(pairs, regions)]


def _cost_ratio(runs, optimal: np.ndarray) -> float:
  cost = np.array([r.cost for r in runs])
  ok = np.isfinite(cost) & np.isfinite(optimal) & (optimal > 0)
  return float(np.mean(cost[ok] / optimal[ok])) if ok.any() else float("nan")


def calibrate_scale(csr: graph_search.Csr, emb: np.ndarray,
                    pairs: np.ndarray, regions: list[np.ndarray],
                    tolerance: float, steps_per_octave: int = 8,
                    octaves: int = 6) -> tuple[float, list[dict[str, float]]]:
  """The largest heuristic scale on a geometric grid whose A* paths on
  `pairs` (int [Q, 2], calibration queries) cost on average at most
  (1 + tolerance) x the optimum.

  The grid starts at `graph_search.consistent_scale` (exact paths by
  construction) and is bisected on the assumption that larger scales give
  longer paths. Returns (scale, [{"scale", "path_cost_ratio",
  "expanded_per_query"}] for every scale tried).
  """
  base = graph_search.consistent_scale(csr, emb)
  grid = base * 2.0 ** (np.arange(steps_per_octave * octaves + 1)
                        / steps_per_octave)
  optimal = _optimal_costs(csr, pairs, regions)
  tried: dict[int, dict[str, float]] = {}

  def fits(i: int) -> bool:
    if i not in tried:
      runs = _astar_runs(csr, emb, pairs, regions, grid[i])
      tried[i] = {"scale": float(grid[i]),
                  "path_cost_ratio": _cost_ratio(runs, optimal),
                  "expanded_per_query": float(np.mean([r.expanded
                                                       for r in runs]))}
    return tried[i]["path_cost_ratio"] <= 1.0 + tolerance

  fits(0)  # exact by construction; measured for the record
  lo, hi = 0, len(grid) - 1
  if fits(hi):
    lo = hi
  while hi - lo > 1:
    mid = (lo + hi) // 2
    lo, hi = (mid, hi) if fits(mid) else (lo, mid)
  return float(grid[lo]), [tried[i] for i in sorted(tried)]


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


def with_edge_cost(graph: graph_lib.Graph, edge_cost: str) -> graph_lib.Graph:
  """`"score"`: the graph's own costs (the config's floored local-metric
  scores); `"unit"`: one per edge, so a path's cost is its length in hops
  and Dijkstra finds the shortest path."""
  if edge_cost == "score":
    return graph
  if edge_cost == "unit":
    return graph.replace(cost=jnp.where(graph.mask, 1.0, jnp.inf))
  raise ValueError(f"edge_cost must be 'unit' or 'score', got {edge_cost!r}")


def host_walk(csr: graph_search.Csr, emb: np.ndarray, pos: np.ndarray,
              start: int, goal: int, radius: float,
              max_steps: int) -> tuple[int, int]:
  """One greedy walk on the host that stops on arrival: (last node, steps).

  The same planner as `single_walk`, in numpy: `graph_search.greedy_descent`
  given callables, so each step computes ||Phi(n) - Phi(g)||^2 for the
  current node's out-neighbours only and arrival (true distance < radius,
  the environment's done signal) is asked only of visited nodes; a timed
  planner should not get h of every node, or the goal region, for free. For
  one query at a time on a CPU this beats a jitted while_loop, whose
  dispatch and per-iteration overhead outweigh a 64-row distance.
  """
  goal_emb, goal_pos, r2 = emb[goal], pos[goal], radius * radius

  def arrived(node: int) -> bool:
    gap = pos[node] - goal_pos
    return gap @ gap < r2

  def squared_distance_to_goal(cand: np.ndarray) -> np.ndarray:
    diff = emb[cand] - goal_emb
    return np.einsum("ij,ij->i", diff, diff)

  walk = graph_search.greedy_descent(csr, int(start), arrived,
                                     squared_distance_to_goal, max_steps)
  return walk.path[-1], walk.hops


def _per_query(fn, pairs) -> float:
  t0 = time.perf_counter()
  for s, g in pairs:
    fn(int(s), int(g))
  return (time.perf_counter() - t0) / len(pairs)


def _greedy_timings(graph, csr, emb, pos, pairs, timing_pairs, radius,
                    horizon) -> dict[str, Any]:
  """Seconds per query of Plan2Vec greedy, three ways (module docstring)."""
  emb32, pos32 = np.asarray(emb, np.float32), np.asarray(pos, np.float32)
  host = _per_query(lambda s, g: host_walk(csr, emb32, pos32, s, g, radius,
                                           horizon), timing_pairs)
  emb_j, pos_j = jnp.asarray(emb32), jnp.asarray(pos32)
  one = lambda s, g: jax.block_until_ready(single_walk(
      graph, emb_j, pos_j, jnp.int32(s), jnp.int32(g), radius, horizon))
  one(*pairs[0])  # compile outside the timing
  jit_single = _per_query(one, pairs)
  walk = lambda: planning.greedy_walks(
      graph, emb_j, jnp.asarray(timing_pairs[:, 0]),
      jnp.asarray(timing_pairs[:, 1]), goal_cost=planning.embedding_cost,
      horizon=horizon).block_until_ready()
  walk()
  t0 = time.perf_counter()
  paths = np.asarray(walk())
  batched = (time.perf_counter() - t0) / len(timing_pairs)
  arrived, _ = planning.score_walks(paths, timing_pairs[:, 1], pos, radius)
  return {
      "seconds_per_query": host,
      "seconds_per_query_jit_walk": jit_single,
      "seconds_per_query_batched_full_horizon": batched,
      "horizon": horizon, "timing_success_rate": float(arrived.mean()),
      "seconds_note": (
          "seconds_per_query: one numpy walk per query "
          "(planning_cost.host_walk) that stops on arrival, over "
          f"{len(timing_pairs)} queries; seconds_per_query_jit_walk: the "
          "same walk jitted (lax.while_loop, single_walk), over "
          f"{len(pairs)} queries; seconds_per_query_batched_full_horizon: "
          f"one batched walk of {len(timing_pairs)} queries over the full "
          f"horizon ({horizon} steps) / queries")}


def early_dijkstra(mat, start: int, region_nodes: np.ndarray,
                   max_edge: float) -> tuple[float, int]:
  """Least cost from `start` to any of `region_nodes` by scipy's Dijkstra,
  stopped early: (cost, scipy calls); cost inf when none is reachable.

  scipy's Dijkstra cannot stop at a target, but with `limit=L` it settles
  only the nodes within cost L of the source, and their costs are exact.
  So it runs with L from the start's cheapest out-edge, doubled until a
  region node is within L (no limit comes from the answer). The region is
  unreachable once no new node came within 2L and L >= `max_edge` (the
  largest edge cost): a node beyond 2L would have a path through (L, 2L].

  Args:
    mat: scipy CSR of the graph's edge costs [N, N].
    region_nodes: int [R] nodes that count as arrival.
    max_edge: the largest edge cost of `mat`.
  """
  lo, hi = mat.indptr[start], mat.indptr[start + 1]
  if np.any(region_nodes == start):
    return 0.0, 0
  if lo == hi:
    return float("inf"), 0
  limit = float(mat.data[lo:hi].min()) or max_edge
  reached, calls = -1, 0
  while True:
    dist = scipy.sparse.csgraph.dijkstra(mat, directed=True, indices=start,
                                         limit=limit)
    calls += 1
    best = float(dist[region_nodes].min())
    if np.isfinite(best):
      return best, calls
    now = int(np.isfinite(dist).sum())
    if now == reached and limit >= 2 * max_edge:
      return float("inf"), calls
    reached, limit = now, 2 * limit


def _dijkstra_timings(mat, pairs, regions, counted) -> dict[str, Any]:
  """Seconds per query of scipy's Dijkstra from each start: over every
  node, and stopped at the goal region (`early_dijkstra`); `counted`: the
  graph_search.astar results (no heuristic) of the same queries."""
  t0 = time.perf_counter()
  for s in pairs[:, 0]:
    scipy.sparse.csgraph.dijkstra(mat, indices=int(s))
  full = (time.perf_counter() - t0) / len(pairs)
  nodes = [np.flatnonzero(r) for r in regions]
  max_edge = float(mat.data.max(initial=0.0))
  t0 = time.perf_counter()
  early = [early_dijkstra(mat, int(s), r, max_edge)
           for s, r in zip(pairs[:, 0], nodes)]
  early_s = (time.perf_counter() - t0) / len(pairs)
  cost = np.array([c for c, _ in early])
  optimal = np.array([r.cost for r in counted])
  return {"full": full, "early": early_s,
          "calls": float(np.mean([k for _, k in early])),
          "matches": bool(np.allclose(cost, optimal, rtol=1e-9, atol=1e-9)
                          or np.array_equal(cost, optimal))}


def _searches(csr, emb, pairs, regions, calib_pairs, calib_regions, horizon,
              path_tolerance, log):
  """Counted greedy / A* / Dijkstra on one costing of the graph."""
  scale, calibration = calibrate_scale(csr, emb, calib_pairs, calib_regions,
                                       path_tolerance)
  log("[planning_cost]   heuristic scale "
      f"{scale:.3g} (consistent {calibration[0]['scale']:.3g}; tried "
      + ", ".join(f"{c['scale']:.3g}->{c['path_cost_ratio']:.3f}"
                  for c in calibration) + ")")
  results = {m: [] for m in METHODS}
  seconds = {m: 0.0 for m in METHODS}
  for (s, g), region in zip(pairs, regions):
    h = np.linalg.norm(emb - emb[g], axis=1)
    h_astar = graph_search.region_heuristic(emb, g, region, scale)
    for m, fn in (
        ("plan2vec_greedy", functools.partial(
            graph_search.greedy_descent, csr, s, region, h, horizon)),
        ("astar_phi", functools.partial(graph_search.astar, csr, s, region,
                                        h_astar)),
        ("sptm_full", functools.partial(graph_search.astar, csr, s, region))):
      t0 = time.perf_counter()
      results[m].append(fn())
      seconds[m] += time.perf_counter() - t0
  optimal = np.array([r.cost for r in results["sptm_full"]])
  unscaled = _astar_runs(csr, emb, pairs, regions, 1.0)
  consistent = _astar_runs(csr, emb, pairs, regions, calibration[0]["scale"])
  astar_extra = {
      "heuristic_scale": scale, "path_tolerance": path_tolerance,
      "path_cost_ratio": _cost_ratio(results["astar_phi"], optimal),
      "calibration": calibration,
      "consistent_scale": calibration[0]["scale"],
      "consistent_expanded_per_query": float(np.mean(
          [r.expanded for r in consistent])),
      "consistent_path_cost_ratio": _cost_ratio(consistent, optimal),
      "unscaled_expanded_per_query": float(np.mean(
          [r.expanded for r in unscaled])),
      "unscaled_path_cost_ratio": _cost_ratio(unscaled, optimal)}
  return results, seconds, astar_extra


def measure(config, run, ds: TrajectoryDataset, *, queries: int,
            num_candidates: int, seed: int, timing_queries: int = 1000,
            path_tolerance: float = 0.01, edge_costs=("unit", "score"),
            log=print) -> list[dict[str, Any]]:
  """Rows {"nodes", "method", "expanded_per_query", "seconds_per_query",
  "path_length", "edge_cost", ...} for one graph size and each of
  `edge_costs` (`run`: pipeline.TrainedRun).

  The counted searches run `queries` pairs. Plan2Vec greedy's latency is
  timed on `timing_queries` pairs, scipy's Dijkstra on the first `queries`
  sources. A*'s heuristic scale is calibrated on another `queries` pairs
  to paths within `path_tolerance` of Dijkstra's. `path_length` is in hops,
  `path_cost` in the row's edge cost.
  """
  start_time = time.perf_counter()
  graph = candidate_graph(config, run.metric, run.lm_params, ds,
                          num_candidates)
  build_seconds = time.perf_counter() - start_time
  inputs = models.phi_inputs(config, run.metric, run.lm_params, ds.obs)
  emb = np.asarray(p2v_lib.embed_nodes(run.net, run.params,
                                       jnp.asarray(inputs)), np.float64)
  n = ds.num_frames
  radius, horizon = config.eval.success_radius, 4 * config.eval.horizon
  pairs = planning.test_pairs(n, queries, seed)
  timing_pairs = planning.test_pairs(n, timing_queries, seed + 1)
  calib_pairs = planning.test_pairs(n, queries, seed + 2)
  regions_of = lambda qp: [np.linalg.norm(ds.pos - ds.pos[g], axis=1)
                           < radius for _, g in qp]
  regions, calib_regions = regions_of(pairs), regions_of(calib_pairs)
  greedy = None
  rows = []
  for edge_cost in edge_costs:
    costed = with_edge_cost(graph, edge_cost)
    csr = graph_search.Csr.from_graph(costed)
    mat = csr.to_scipy()
    log(f"[planning_cost] {n} nodes, {edge_cost} edge costs: graph "
        f"{build_seconds:.1f}s, {mat.nnz} edges")
    if greedy is None:  # greedy never reads costs: time it once
      greedy = _greedy_timings(graph, csr, emb, ds.pos, pairs, timing_pairs,
                               radius, horizon)
    results, seconds, astar_extra = _searches(
        csr, emb, pairs, regions, calib_pairs, calib_regions, horizon,
        path_tolerance, log)
    dijkstra = _dijkstra_timings(mat, pairs, regions, results["sptm_full"])
    scipy_seconds = dijkstra["full"]
    ok = {m: np.array([np.isfinite(r.cost) for r in results[m]])
          for m in METHODS}
    common = ok["plan2vec_greedy"] & ok["astar_phi"] & ok["sptm_full"]
    by = {}
    for m in METHODS:
      hops = np.array([r.hops for r in results[m]], float)
      by[m] = {
          "nodes": n, "method": m, "edge_cost": edge_cost,
          "expanded_per_query": float(np.mean([r.expanded
                                               for r in results[m]])),
          "seconds_per_query": {"plan2vec_greedy": greedy["seconds_per_query"],
                                "astar_phi": seconds[m] / queries,
                                "sptm_full": scipy_seconds}[m],
          "seconds_per_query_python_search": seconds[m] / queries,
          "path_cost": float(np.mean([r.cost for r, k in
                                      zip(results[m], ok[m]) if k]))
                       if ok[m].any() else None,
          "path_length": float(hops[ok[m]].mean()) if ok[m].any() else None,
          "path_length_common": float(hops[common].mean()) if common.any()
                                else None,
          "success_rate": float(ok[m].mean()), "queries": queries,
          "edges": int(mat.nnz), "graph_build_seconds": build_seconds}
    by["plan2vec_greedy"].update(greedy, timing_queries=timing_queries)
    by["astar_phi"].update(astar_extra)
    early = {"scipy": dijkstra["early"], "python": seconds["sptm_full"]
             / queries}  # the counted search stops at the region too
    by["sptm_full"].update(
        seconds_per_query_full_scipy=scipy_seconds,
        seconds_per_query_early_scipy=early["scipy"],
        seconds_per_query_early_python=early["python"],
        early_scipy_calls_per_query=dijkstra["calls"],
        early_scipy_cost_matches_counted=dijkstra["matches"],
        early_note=(
            "seconds_per_query (= _full_scipy): scipy Dijkstra from the "
            "start over every node, prebuilt CSR; _early_scipy: scipy "
            "Dijkstra stopped once a goal-region node is settled, its limit "
            "doubled from the start's cheapest edge (planning_cost."
            "early_dijkstra; never set from the answer); _early_python: "
            "graph_search.astar without heuristic (heapq), which stops at "
            "the region; all give costs, not paths"))
    greedy_s = greedy["seconds_per_query"]
    by["plan2vec_greedy"].update(
        speedup_vs_dijkstra_full=scipy_seconds / greedy_s,
        speedup_vs_dijkstra_early_scipy=early["scipy"] / greedy_s,
        speedup_vs_dijkstra_early_python=early["python"] / greedy_s,
        speedup_vs_dijkstra_early=min(early.values()) / greedy_s)
    rows += list(by.values())
    log(f"[planning_cost] {n} nodes, {edge_cost} edge costs: expanded "
        f"greedy {by['plan2vec_greedy']['expanded_per_query']:.0f} / A* "
        f"{by['astar_phi']['expanded_per_query']:.0f} (path cost x"
        f"{by['astar_phi']['path_cost_ratio']:.3f}) / Dijkstra "
        f"{by['sptm_full']['expanded_per_query']:.0f}; s/query greedy "
        f"{greedy['seconds_per_query']:.2e} (jit walk "
        f"{greedy['seconds_per_query_jit_walk']:.2e}) vs scipy Dijkstra "
        f"{scipy_seconds:.2e}, stopped at the goal {early['scipy']:.2e} "
        f"(heapq {early['python']:.2e})")
  return rows


def renamed_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
  """Rows of older runs with their full-search method `dijkstra` named
  `sptm_full`, as every row is now."""
  return [dict(r, method="sptm_full") if r.get("method") == "dijkstra"
          else r for r in rows]


def markdown(rows: list[dict[str, Any]]) -> str:
  """A table per edge cost of `measure` rows (planning_cost.md)."""
  out = []
  for edge_cost in dict.fromkeys(r.get("edge_cost", "score") for r in rows):
    out += [f"{edge_cost} edge costs:", "",
            ("| nodes | method | nodes expanded / query | seconds / query | "
             "hops | path cost | path cost / Dijkstra's | success |"),
            "|---|---|---|---|---|---|---|---|"]
    for r in rows:
      if r.get("edge_cost", "score") != edge_cost:
        continue
      seconds = f"{r['seconds_per_query']:.2e}"
      if "seconds_per_query_jit_walk" in r:
        seconds += f" (jit walk {r['seconds_per_query_jit_walk']:.1e})"
      ratio = {"astar_phi": f"{r.get('path_cost_ratio', float('nan')):.3f}",
               "sptm_full": "1"}.get(r["method"], "—")
      fmt = lambda v: "—" if v is None else f"{v:.1f}"
      out.append(f"| {r['nodes']} | {r['method']} | "
                 f"{r['expanded_per_query']:.0f} | {seconds} | "
                 f"{fmt(r['path_length'])} | {fmt(r['path_cost'])} | {ratio} "
                 f"| {r['success_rate']:.2f} |")
    out.append("")
    for r in rows:
      if r.get("edge_cost", "score") == edge_cost and r["method"] == \
          "astar_phi" and "heuristic_scale" in r:
        out.append(
            f"- {r['nodes']} nodes: A* heuristic scale "
            f"{r['heuristic_scale']:.3g} (tolerance "
            f"{r['path_tolerance']:.0%}); consistent scale "
            f"{r['consistent_scale']:.3g}: {r['consistent_expanded_per_query']:.0f}"
            f" expanded, path x{r['consistent_path_cost_ratio']:.3f}; "
            f"unscaled: {r['unscaled_expanded_per_query']:.0f} expanded, path "
            f"x{r['unscaled_path_cost_ratio']:.3f}")
    speedups = {r["nodes"]: r for r in rows
                if r.get("edge_cost", "score") == edge_cost
                and "speedup_vs_dijkstra_full" in r}
    for r in rows:
      g = speedups.get(r["nodes"])
      if (g is not None and r.get("edge_cost", "score") == edge_cost
          and "seconds_per_query_early_scipy" in r):
        out.append(
            f"- {r['nodes']} nodes: Dijkstra stopped at the goal region "
            f"{r['seconds_per_query_early_scipy']:.2e} s/query (scipy, "
            f"{r['early_scipy_calls_per_query']:.1f} calls; heapq "
            f"{r['seconds_per_query_early_python']:.2e}); greedy "
            f"{g['speedup_vs_dijkstra_full']:.3g}x faster than the full "
            f"scipy Dijkstra, {g['speedup_vs_dijkstra_early']:.3g}x than "
            "the fastest early-stopping one")
    out.append("")
  return "\n".join(out)
