"""Entry `knn_embedding`: the exact all-points kNN of p2v_jax.knn against
faiss-cpu, on the same points in the same run.

Points: `knn_n` float32 rows of dimension `knn_dim` from a seeded Gaussian
mixture (`mixture_points`: `knn_clusters` centres ~ N(0, I), each point its
centre plus N(0, s^2 I) noise, s ~ U(0.2, 0.6) per cluster). Queries: every
row, or `knn_queries` rows drawn without replacement (all rows stay keys).

Timed, back to back: ours (`knn.all_knn`, after a one-chunk first call
that compiles; host set-up included), faiss `IndexFlatL2` (add + search,
exact), and faiss `IndexHNSWFlat(d, knn_hnsw_m)` (build with
efConstruction = `knn_hnsw_ef_construction`, then search with efSearch =
`knn_hnsw_ef_search`; both times kept). faiss gets every core. faiss
searches k + 1 neighbours and drops the row itself (or its last one when
the row is missing from them).

`recall` is the mean fraction of our k neighbours that are among the exact
k neighbours, the exact ones being faiss IndexFlatL2's (or, without faiss,
our own, so 1.0 by construction; `recall_reference` says which). faiss is
an optional extra (`pip install -e ".[bench]"`): without it the faiss
fields are None (JSON null) and a log line says so. The stable keys are
`n`, `seconds`, `recall`, `faiss_exact_seconds`, `faiss_hnsw_seconds`.

Every piece also records its process CPU seconds (`*cpu_seconds`, all
threads): where another process shares the cores, wall times swing with
its load while CPU seconds mostly do not, so `cpu_ratio_vs_faiss_exact`
is the steadier comparison; `load_average` (1 min, at the start and the
end) says how busy the machine was.
"""

from __future__ import annotations

import importlib.util
import os
import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from p2v_jax import knn
from p2v_jax.paper import stage_timings as stages

Entry = dict[str, Any]
Log = Callable[[str], None]


def mixture_points(n: int, dim: int, clusters: int, seed: int) -> np.ndarray:
  """float32 [n, dim] Gaussian-mixture points (see the module docstring)."""
  rng = np.random.default_rng(seed)
  centers = rng.normal(0.0, 1.0, (clusters, dim)).astype(np.float32)
  scale = rng.uniform(0.2, 0.6, clusters).astype(np.float32)
  label = rng.integers(0, clusters, n)
  noise = rng.standard_normal((n, dim), dtype=np.float32)
  return centers[label] + scale[label, None] * noise


def drop_self(found: np.ndarray, rows: np.ndarray) -> np.ndarray:
  """[Q, k + 1] neighbour lists -> [Q, k]: each row's own index removed,
  or its last neighbour where the row is not in its list."""
  own = found == rows[:, None]
  own[~own.any(axis=1), -1] = True
  own &= np.cumsum(own, axis=1) == 1  # only the first, should it repeat
  return found[~own].reshape(len(found), found.shape[1] - 1)


def recall(found: np.ndarray, exact: np.ndarray) -> float:
  """Mean over rows of |found & exact| / k (rows of distinct indices)."""
  both = np.sort(np.concatenate([found, exact], axis=1), axis=1)
  return float(np.mean(np.sum(both[:, 1:] == both[:, :-1], axis=1))
               / found.shape[1])


class _Clock:
  """Wall and process CPU seconds since it was made."""

  def __init__(self):
    self.wall, self.cpu = time.perf_counter(), time.process_time()

  def read(self) -> tuple[float, float]:
    return (time.perf_counter() - self.wall, time.process_time() - self.cpu)


def _faiss_search(index: Any, x: np.ndarray, rows: np.ndarray, k: int
                  ) -> tuple[np.ndarray, float, float]:
  """(neighbours [Q, k] without self, search wall and CPU seconds)."""
  clock = _Clock()
  _, found = index.search(x[rows], k + 1)
  return drop_self(found, rows), *clock.read()


def bench_knn_embedding(settings: Any, log: Log | None = None,
                        ceiling_gflops: float | None = None) -> Entry:
  """The `knn_embedding` entry (see the module docstring).

  Args:
    settings: the benchmark config (its knn_* fields, seed, matmul_size,
      matmul_min_repeats).
    log: optional progress lines.
    ceiling_gflops: the matmul_f32 entry's rate; None measures it here.

  Returns:
    The entry dict.
  """
  s = settings
  log = log or (lambda _: None)
  load_start = os.getloadavg()[0]
  n, dim, k = s.knn_n, s.knn_dim, s.knn_k
  x = mixture_points(n, dim, s.knn_clusters, s.seed)
  rows = np.arange(n)
  if 0 < s.knn_queries < n:
    rows = np.sort(np.random.default_rng(s.seed + 1).choice(
        n, s.knn_queries, replace=False))
  q = len(rows)
  kw = dict(chunk=s.knn_chunk, block=s.knn_block, segment=s.knn_segment,
            group=s.knn_group, slack=s.knn_slack)
  shape = knn.layout(n, s.knn_chunk, s.knn_block, s.knn_segment,
                     s.knn_group)
  log(f"[knn_embedding] {q} queries over {n} points of dim {dim}, k={k}; "
      f"layout {shape}")

  start = time.perf_counter()
  knn.all_knn(x, k, queries=rows[:shape["chunk"]], **kw)  # compiles
  first_call_s = time.perf_counter() - start
  clock = _Clock()
  ours, _ = knn.all_knn(x, k, queries=rows, log=log, **kw)
  seconds, cpu_seconds = clock.read()
  calls = -(-q // shape["chunk"])
  compile_s = max(first_call_s - seconds / calls, 0.0)
  log(f"[knn_embedding] ours: {seconds:.1f} s (first call {first_call_s:.1f}"
      " s)")

  faiss_fields: Entry = dict(
      faiss_version=None, faiss_threads=None, faiss_exact_seconds=None,
      faiss_exact_search_seconds=None, faiss_exact_cpu_seconds=None,
      faiss_hnsw_seconds=None, faiss_hnsw_build_seconds=None,
      faiss_hnsw_search_seconds=None, faiss_hnsw_cpu_seconds=None,
      faiss_hnsw_recall=None, ratio_vs_faiss_exact=None,
      cpu_ratio_vs_faiss_exact=None, ratio_vs_faiss_hnsw=None)
  exact = ours
  reference = "ours (faiss not installed)"
  if importlib.util.find_spec("faiss") is None:
    log("[knn_embedding] faiss is not installed (pip install -e "
        "'.[bench]'): faiss fields are null, recall is against our own "
        "search")
  else:
    import faiss  # pylint: disable=import-outside-toplevel
    threads = len(os.sched_getaffinity(0))
    faiss.omp_set_num_threads(threads)
    clock = _Clock()
    flat = faiss.IndexFlatL2(dim)
    flat.add(x)
    exact, search_s, _ = _faiss_search(flat, x, rows, k)
    exact_s, exact_cpu_s = clock.read()
    del flat
    reference = "faiss IndexFlatL2"
    log(f"[knn_embedding] faiss exact: {exact_s:.1f} s; building HNSW ...")
    clock = _Clock()
    hnsw = faiss.IndexHNSWFlat(dim, s.knn_hnsw_m)
    hnsw.hnsw.efConstruction = s.knn_hnsw_ef_construction
    hnsw.add(x)
    build_s, build_cpu_s = clock.read()
    hnsw.hnsw.efSearch = s.knn_hnsw_ef_search
    approx, hnsw_search_s, hnsw_search_cpu_s = _faiss_search(hnsw, x, rows,
                                                             k)
    del hnsw
    log(f"[knn_embedding] faiss HNSW: build {build_s:.1f} s, search "
        f"{hnsw_search_s:.1f} s")
    faiss_fields.update(
        faiss_version=faiss.__version__, faiss_threads=threads,
        faiss_exact_seconds=exact_s, faiss_exact_search_seconds=search_s,
        faiss_exact_cpu_seconds=exact_cpu_s,
        faiss_hnsw_seconds=build_s + hnsw_search_s,
        faiss_hnsw_build_seconds=build_s,
        faiss_hnsw_search_seconds=hnsw_search_s,
        faiss_hnsw_cpu_seconds=build_cpu_s + hnsw_search_cpu_s,
        faiss_hnsw_recall=recall(approx, exact),
        ratio_vs_faiss_exact=seconds / exact_s,
        cpu_ratio_vs_faiss_exact=cpu_seconds / exact_cpu_s,
        ratio_vs_faiss_hnsw=seconds / (build_s + hnsw_search_s))

  if ceiling_gflops is None:
    ceiling_gflops = stages.bench_matmul(
        s.matmul_size, max(s.repeats, s.matmul_min_repeats),
        s.seed)["achieved_gflops"]
  gflops = 2.0 * dim * q * n / seconds / 1e9
  return dict(
      name="knn_embedding", n=n, d=dim, k=k, queries=q,
      seconds=seconds, cpu_seconds=cpu_seconds, queries_per_s=q / seconds,
      compile_s=compile_s,
      first_call_s=first_call_s, recall=recall(ours, exact),
      recall_reference=reference, **faiss_fields,
      hnsw_m=s.knn_hnsw_m, hnsw_ef_construction=s.knn_hnsw_ef_construction,
      hnsw_ef_search=s.knn_hnsw_ef_search, achieved_gflops=gflops,
      fraction_of_matmul=gflops / ceiling_gflops, **kw,
      layout=shape, clusters=s.knn_clusters,
      load_average=[load_start, os.getloadavg()[0]],
      points=(f"seeded Gaussian mixture (seed {s.seed}): {s.knn_clusters} "
              "centres ~ N(0, I), per-cluster noise scale ~ U(0.2, 0.6)"),
      note=("ours: p2v_jax.knn.all_knn, exact (group minima, then re-rank), "
            "host set-up included; faiss: IndexFlatL2 add + search and "
            "IndexHNSWFlat build + search, k + 1 neighbours with the row "
            "itself dropped; achieved_gflops counts 2 d flops per "
            "(query, key) pair"),
      device=jax.devices()[0].platform, repeats=1,
      timing=("one timed search each, back to back, after one compiling "
              "one-chunk call of ours"))
