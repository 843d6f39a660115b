"""Graph timings: the host graph build, and planning cost at scale.

Entry `graph_build` times the host graph build, rerank -> symmetrize ->
from_neighbors.

This is the graph-building path of `eval.planning_cost.candidate_graph`
after the candidates are scored, timed on synthetic inputs shaped like the
real ones, so that it runs at any n without a trained metric: each node
has `num_candidates` distinct candidates near it in index order (as nearest
observations of one rollout are), a uniform score in [0, 2 * radius) for
each (about half fall inside the radius), and its previous and next frame
in rollouts of 10 as forced neighbours (-1 at a rollout's ends).

Entry `graph_build`: `seconds` (the whole build) and its split
`rerank_seconds`, `symmetrize_seconds` and `from_neighbors_seconds` (the
last includes the copies to the JAX device), from the fastest of `repeats`
builds; the first build is kept as `first_call_s`.

Entry `planning_cost` is `eval.planning_cost.measure` on one graph of
`cost_rollouts` x 10 frames (100 000 nodes by default) with a finished
run's local metric and Phi, as the Table 1 suite's planning-cost sweep runs
it for one size: its rows, and per edge cost greedy's seconds per query
against scipy's Dijkstra over every node and stopped at the goal region.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from p2v_jax import graph as graph_lib
from p2v_jax import neighbors
from p2v_jax import pipeline
from p2v_jax.data import sources
from p2v_jax.eval import planning_cost

Entry = dict[str, Any]
ROLLOUT_LEN = 10


def synthetic_candidates(n: int, num_candidates: int, radius: float,
                         seed: int) -> tuple[np.ndarray, np.ndarray,
                                             np.ndarray]:
  """Candidate lists, their scores and forced neighbours for n nodes.

  Args:
    n: nodes (at least 3).
    num_candidates: M wanted per node (capped where n is too small).
    radius: scores are uniform in [0, 2 * radius).
    seed: numpy seed.

  Returns:
    cand int32 [N, M'] (distinct per row, self excluded), scores float32
    [N, M'], forced int32 [N, 2] (previous and next frame, -1 for none).
  """
  rng = np.random.default_rng(seed)
  window = max(min(2 * num_candidates, (n - 1) // 2), 1)
  m = min(num_candidates, 2 * window)
  offsets = np.concatenate([np.arange(-window, 0), np.arange(1, window + 1)])
  picked = rng.permuted(np.tile(offsets, (n, 1)), axis=1)[:, :m]
  cand = ((np.arange(n)[:, None] + picked) % n).astype(np.int32)
  scores = rng.uniform(0.0, 2.0 * radius, (n, m)).astype(np.float32)
  node = np.arange(n)
  prev = np.where(node % ROLLOUT_LEN > 0, node - 1, -1)
  nxt = np.where(((node + 1) % ROLLOUT_LEN > 0) & (node + 1 < n), node + 1,
                 -1)
  return cand, scores, neighbors.trajectory_neighbors(prev, nxt)


def build_graph(cand: np.ndarray, scores: np.ndarray, forced: np.ndarray,
                num_neighbors: int, radius: float
                ) -> tuple[graph_lib.Graph, dict[str, float]]:
  """The host graph build of `candidate_graph`, each stage timed.

  Returns:
    (graph, {"rerank_seconds", "symmetrize_seconds",
    "from_neighbors_seconds", "seconds"}).
  """
  t0 = time.perf_counter()
  out = neighbors.rerank(cand, scores, forced, num_neighbors=num_neighbors,
                         radius=radius)
  t1 = time.perf_counter()
  idx, score, valid = graph_lib.symmetrize(out["idx"], out["score"],
                                           out["valid"], num_neighbors)
  t2 = time.perf_counter()
  graph = jax.block_until_ready(graph_lib.from_neighbors(idx, score, valid))
  t3 = time.perf_counter()
  return graph, {"rerank_seconds": t1 - t0, "symmetrize_seconds": t2 - t1,
                 "from_neighbors_seconds": t3 - t2, "seconds": t3 - t0}


def bench_graph_build(n: int, num_candidates: int, num_neighbors: int,
                      radius: float, repeats: int, seed: int = 0) -> Entry:
  """Times `build_graph` on `synthetic_candidates(n, ...)`: the fastest of
  `repeats` builds after a first one."""
  cand, scores, forced = synthetic_candidates(n, num_candidates, radius, seed)
  runs = []
  for _ in range(1 + max(repeats, 1)):
    graph, split = build_graph(cand, scores, forced, num_neighbors, radius)
    runs.append(split)
  best = min(runs[1:], key=lambda r: r["seconds"])
  return dict(
      name="graph_build", n=n, num_candidates=int(cand.shape[1]),
      num_neighbors=num_neighbors, radius=radius,
      edges=int(np.asarray(graph.mask).sum()), **best,
      nodes_per_s=n / best["seconds"], first_call_s=runs[0]["seconds"],
      inputs=("synthetic (graph_timings.synthetic_candidates): distinct "
              "candidates near each node, uniform scores in [0, 2 * "
              "radius), prev / next frame of rollouts of 10 forced"),
      note=("neighbors.rerank -> graph.symmetrize -> graph.from_neighbors "
            "(host numpy, then the copy to the JAX device), as in "
            "planning_cost.candidate_graph after scoring"),
      device=jax.devices()[0].platform, repeats=int(max(repeats, 1)),
      timing=(f"fastest of {max(repeats, 1)} builds after a first one; the "
              "split is that build's"))


def bench_graph_build_settings(settings: Any) -> Entry:
  """`graph_build` at settings.graph_n (or n) nodes (the benchmark config:
  graph_candidates, num_neighbors, radius, repeats, seed)."""
  s = settings
  return bench_graph_build(s.graph_n or s.n, s.graph_candidates,
                           s.num_neighbors, s.radius, s.repeats, s.seed)


def _trained_run(config, run_dir: str, log: Callable[[str], None]):
  """pipeline.TrainedRun of `config` in run_dir, trained there first if it
  holds no finished run."""
  if not os.path.exists(os.path.join(run_dir, "results.json")):
    log(f"[benchmark] training {run_dir} for planning_cost ...")
    pipeline.train_and_evaluate(config, run_dir, sources.make_dataset)
  return pipeline.load_trained(config, run_dir)


def bench_planning_cost(settings: Any, get_nav_config: Callable[[str], Any],
                        log: Callable[[str], None] = print) -> Entry:
  """`planning_cost.measure` on one graph of settings.cost_rollouts rollouts.

  Args:
    settings: the benchmark config (its cost_* fields).
    get_nav_config: experiments/configs/nav.py's get_config; the run's
      config is get_nav_config(settings.cost_config) without figures.
    log: progress lines.

  Returns:
    The entry: nodes, the measure rows (`rows`), and per edge cost
    (`by_edge_cost`) greedy's seconds per query and scipy's Dijkstra's,
    over every node and stopped at the goal region, with the speed-ups.
  """
  s = settings
  config = get_nav_config(s.cost_config)
  config.figures = False
  data_config = get_nav_config(s.cost_config)
  # as the Table 1 suite's sweep: seed 1000 + rollouts for each size
  data_config.seed = 1000 + s.cost_rollouts
  data_config.data.n_rollouts = s.cost_rollouts
  with tempfile.TemporaryDirectory() as tmp:
    trained = _trained_run(config, s.cost_run_dir or tmp, log)
    ds = sources.make_dataset(data_config)
    start = time.perf_counter()
    rows = planning_cost.measure(
        config, trained, ds, queries=s.cost_queries,
        num_candidates=s.cost_candidates, seed=config.eval.seed,
        timing_queries=s.cost_timing_queries,
        edge_costs=tuple(e for e in s.cost_edges.split(",") if e), log=log)
    seconds = time.perf_counter() - start
  by_edge_cost = {}
  for r in rows:
    keys = {"plan2vec_greedy": ("seconds_per_query",
                                "speedup_vs_dijkstra_full",
                                "speedup_vs_dijkstra_early"),
            "sptm_full": ("seconds_per_query_full_scipy",
                         "seconds_per_query_early_scipy",
                         "seconds_per_query_early_python",
                         "expanded_per_query")}.get(r["method"], ())
    head = by_edge_cost.setdefault(r["edge_cost"], {})
    head.update({f"{r['method']}_{k}": r[k] for k in keys})
  return dict(name="planning_cost", nodes=ds.num_frames,
              cost_config=s.cost_config, queries=s.cost_queries,
              timing_queries=s.cost_timing_queries,
              num_candidates=s.cost_candidates, by_edge_cost=by_edge_cost,
              rows=rows, seconds=seconds,
              note=("planning_cost.measure (graph build, calibration and "
                    "every search) for one graph; its rows as the Table 1 "
                    "suite writes them to planning_cost_all.json"),
              device=jax.devices()[0].platform, repeats=1,
              timing="one measure call; see each row's notes")
