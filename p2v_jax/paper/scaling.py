"""How each stage's time and peak memory grow with the data (scaling curves).

`measure_point(dataset, ...)` times the stages whose cost depends on the
number of frames N, on one data mesh, in this process: the all-pairs
neighbour search (O(N^2) pairs), the host graph build, a Plan2Vec step
(its target refresh embeds all N nodes), the exact kNN of the embedding
(p2v_jax/knn.py, O(N^2)), one batched greedy query and one scipy
Dijkstra. A sampler thread reads this process's resident memory every
5 ms, so each stage gets its own peak (RSS of the whole process, the
JAX runtime included). The local metric's train step is left out: its
batch, hence its cost, does not depend on N.

`fit_exponents` fits time ~ a N^b per stage over the largest sizes and
`extrapolate` turns those fits into a time at another N and device count,
assuming perfect data-parallel division (stated beside every estimate:
forced CPU devices on a 2-core machine cannot measure real speed-ups).
"""

from __future__ import annotations

from collections.abc import Callable
import contextlib
import math
import os
import threading
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
import scipy.sparse.csgraph

from p2v_jax import graph as graph_lib
from p2v_jax import knn as knn_lib
from p2v_jax import local_metric as lm
from p2v_jax import mesh as mesh_lib
from p2v_jax import neighbors
from p2v_jax import nets
from p2v_jax import plan2vec as p2v
from p2v_jax import planning
from p2v_jax.paper import graph_timings

STAGES = ("neighbor_search", "graph_build", "plan2vec_step",
          "knn_embedding", "greedy_query", "dijkstra_query")
_PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_bytes() -> int:
  """Resident memory of this process now."""
  with open("/proc/self/statm") as f:
    return int(f.read().split()[1]) * _PAGE


@contextlib.contextmanager
def peak_rss(out: dict[str, Any], key: str, every_s: float = 0.005):
  """Records in out[key] the largest RSS (MiB) seen while the block runs."""
  peak = [rss_bytes()]
  done = threading.Event()

  def sample():
    while not done.wait(every_s):
      peak[0] = max(peak[0], rss_bytes())

  thread = threading.Thread(target=sample, daemon=True)
  thread.start()
  try:
    yield
  finally:
    done.set()
    thread.join()
    out[key] = round(max(peak[0], rss_bytes()) / 2**20, 1)


def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
  start = time.perf_counter()
  value = jax.block_until_ready(fn())
  return time.perf_counter() - start, value


def measure_point(obs: np.ndarray, prev: np.ndarray, nxt: np.ndarray, *,
                  stages: tuple[str, ...] = STAGES, mesh=None,
                  search_max: int = 30_000, knn_max: int = 100_000,
                  num_neighbors: int = 64, seed: int = 0,
                  p2v_steps: int = 5, log: Callable[[str], None] | None = None
                  ) -> dict[str, dict[str, Any]]:
  """Each stage's seconds and peak RSS on states `obs` [N, 2].

  Args:
    obs: float32 [N, D] state frames; prev / nxt: int [N] their trajectory
      neighbours (-1 for none).
    stages: which of STAGES to run; the search runs only for N <=
      search_max and the kNN for N <= knn_max (beyond, those stages are
      recorded as skipped).
    mesh: the data mesh of the search and the Plan2Vec step (None: one
      device).
    num_neighbors: K of the graph (synthetic candidates when the search
      is skipped or N > search_max).
    p2v_steps: Plan2Vec steps per timed call.

  Returns:
    {stage: {"seconds", "first_call_s", "peak_rss_mib", ...}}; "seconds"
    is the steady call (the first call compiles) where a stage runs twice,
    per query for the two query stages.
  """
  log = log or (lambda line: None)
  n = obs.shape[0]
  out: dict[str, dict[str, Any]] = {}
  forced = neighbors.trajectory_neighbors(prev, nxt)
  metric_net, metric_params = nets.init_network(
      lambda r: nets.StatePairMetric(obs.shape[1], obs.mean(0), obs.std(0),
                                     rngs=r), seed)
  metric = lm.LocalMetric(metric_net)

  found = None
  if "neighbor_search" in stages:
    row: dict[str, Any] = {"n": n}
    if n <= search_max:
      def search():
        return neighbors.search_neighbors(
            metric, metric_params, obs, forced, num_neighbors=num_neighbors,
            radius=1.0, chunk_size=128 * (1 if mesh is None
                                          else mesh.devices.size),
            mesh=mesh)
      with peak_rss(row, "peak_rss_mib"):
        first, found = _timed(search)
        steady = first
        if n <= search_max // 3:  # cheap enough to run again
          steady, found = _timed(search)
      row.update(seconds=steady, first_call_s=first,
                 pairs_per_s=n * n / steady)
    else:
      row["skipped"] = f"N > search_max = {search_max}"
    out["neighbor_search"] = row
    log(f"[scaling] N={n} neighbor_search {row.get('seconds', 'skipped')}")

  row = {"n": n}
  with peak_rss(row, "peak_rss_mib"):
    if found is not None:
      start = time.perf_counter()
      idx, score, valid = graph_lib.symmetrize(
          found["idx"], found["score"], found["valid"], num_neighbors)
      graph = jax.block_until_ready(
          graph_lib.from_neighbors(idx, score, valid))
      row.update(seconds=time.perf_counter() - start,
                 inputs="the search's lists")
    else:
      cand, scores, forced_syn = graph_timings.synthetic_candidates(
          n, num_neighbors, 1.0, seed)
      graph, split = graph_timings.build_graph(cand, scores, forced_syn,
                                               num_neighbors, 1.0)
      row.update(seconds=split["seconds"],
                 inputs="synthetic candidates (graph_timings)")
  if "graph_build" in stages:
    out["graph_build"] = row
    log(f"[scaling] N={n} graph_build {row['seconds']:.3f}")

  net, params = nets.init_network(
      lambda r: nets.StateEmbedding(obs.shape[1], obs.mean(0), obs.std(0),
                                    latent=64, rngs=r), seed)
  # the kNN's and the walks' embedding (before the Plan2Vec step donates
  # these parameters)
  embedding = np.asarray(p2v.embed_nodes(net, params, jnp.asarray(obs)))
  if "plan2vec_step" in stages:
    row = {"n": n, "steps_per_call": p2v_steps}
    optimizer = optax.adam(1e-3)
    chunk = p2v.make_train_chunk(
        net, optimizer, uniform_batch=256, rollout_agents=32,
        rollout_horizon=8, epsilon=0.2, her_fraction=0.5, target_tau=1.0,
        steps_per_call=p2v_steps, refresh_every=1, seed=seed,
        huber_delta=1.0, mesh=mesh)
    state = mesh_lib.replicate(p2v.init_state(params, optimizer), mesh)
    obs_d, graph_d = mesh_lib.replicate((jnp.asarray(obs), graph), mesh)
    with peak_rss(row, "peak_rss_mib"):
      first, (state, _) = _timed(lambda: chunk(state, obs_d, graph_d))
      steady, (state, _) = _timed(lambda: chunk(state, obs_d, graph_d))
    row.update(seconds=steady / p2v_steps, first_call_s=first,
               note="seconds per step; every step re-embeds all N nodes")
    out["plan2vec_step"] = row
    log(f"[scaling] N={n} plan2vec_step {row['seconds']:.4f}")

  if "knn_embedding" in stages:
    row = {"n": n, "k": 32, "dim": int(embedding.shape[1])}
    if n <= knn_max:
      with peak_rss(row, "peak_rss_mib"):
        seconds, _ = _timed(lambda: knn_lib.all_knn(embedding, 32))
      row["seconds"] = seconds  # one call (compile ~2 s included)
    else:
      row["skipped"] = f"N > knn_max = {knn_max}"
    out["knn_embedding"] = row
    log(f"[scaling] N={n} knn_embedding {row.get('seconds', 'skipped')}")

  queries = planning.test_pairs(n, 500, seed + 1)
  if "greedy_query" in stages:
    row = {"n": n, "queries": 500, "horizon": 50}
    emb_d = jnp.asarray(embedding)
    starts, goals = jnp.asarray(queries[:, 0]), jnp.asarray(queries[:, 1])

    def walks():
      return planning.greedy_walks(graph, emb_d, starts, goals,
                                   goal_cost=planning.embedding_cost,
                                   horizon=50)
    with peak_rss(row, "peak_rss_mib"):
      first, _ = _timed(walks)
      steady, _ = _timed(walks)
    row.update(seconds=steady / 500, first_call_s=first,
               note="seconds per query of one batched call of 500")
    out["greedy_query"] = row
  if "dijkstra_query" in stages:
    row = {"n": n, "sources": 5}
    with peak_rss(row, "peak_rss_mib"):
      csr = graph_lib.to_csr(graph, "cost")
      start = time.perf_counter()
      for src in queries[:5, 0]:
        scipy.sparse.csgraph.dijkstra(csr, directed=True, indices=[src])
      row["seconds"] = (time.perf_counter() - start) / 5
    row["note"] = "scipy single-source Dijkstra to every node, prebuilt CSR"
    out["dijkstra_query"] = row
  return out


def fit_exponents(points: list[dict[str, Any]], min_n: int = 10_000
                  ) -> dict[str, dict[str, float]]:
  """time ~ a N^b per stage, least squares in log-log over the points with
  N >= min_n (all points if fewer than two are that large).

  `points`: [{"n", "stages": {stage: {"seconds", ...}}}] of one device.
  """
  fits = {}
  for stage in STAGES:
    xy = [(p["n"], p["stages"][stage]["seconds"]) for p in points
          if stage in p["stages"] and "seconds" in p["stages"][stage]]
    large = [(x, y) for x, y in xy if x >= min_n]
    use = large if len(large) >= 2 else xy
    if len(use) < 2:
      continue
    lx, ly = np.log([x for x, _ in use]), np.log([y for _, y in use])
    slope, intercept = np.polyfit(lx, ly, 1)
    fits[stage] = {"exponent": float(slope), "coefficient": float(
        math.exp(intercept)), "fitted_on_n": [int(x) for x, _ in use]}
  return fits


def extrapolate(fit: dict[str, float], n: float, devices: int = 1) -> float:
  """Seconds of a stage at `n` on `devices`, perfectly divided."""
  return fit["coefficient"] * n ** fit["exponent"] / devices
