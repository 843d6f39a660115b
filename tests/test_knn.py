"""Tests of the exact embedding kNN (p2v_jax.knn) and of its benchmark entry
(knn_timings through timing_suite.run_only)."""

import importlib.util
import math

import numpy as np
import pytest

from experiments.configs import benchmark as benchmark_config
from p2v_jax import knn
from p2v_jax.paper import knn_timings
from p2v_jax.paper import timing_suite

HAS_FAISS = importlib.util.find_spec("faiss") is not None


def brute_force(x, k):
  """float64 numpy reference: (indices [N, k], squared distances [N, k])."""
  x = x.astype(np.float64)
  dist = np.sum((x[:, None] - x[None]) ** 2, axis=-1)
  np.fill_diagonal(dist, np.inf)
  order = np.argsort(dist, axis=1, kind="stable")[:, :k]
  return order, np.take_along_axis(dist, order, axis=1)


@pytest.mark.parametrize("n,k,kw", [
    (300, 32, {}),
    # several blocks, segments and query chunks, a padded last chunk and
    # padded keys, groups of 8
    (700, 5, dict(chunk=128, block=96, segment=2, group=8, slack=0)),
    (40, 32, dict(block=16, group=16)),  # fewer real groups than picked
])
def test_matches_brute_force(n, k, kw):
  x = knn_timings.mixture_points(n, 16, 7, seed=n) + 3.0  # off-centre
  idx, dist = knn.all_knn(x, k, **kw)
  ref_idx, ref_dist = brute_force(x, k)
  assert idx.shape == dist.shape == (n, k)
  assert idx.dtype == np.int32 and dist.dtype == np.float32
  np.testing.assert_allclose(dist, ref_dist, rtol=1e-5, atol=1e-5)
  assert np.all(np.diff(dist, axis=1) >= 0)
  assert not np.any(idx == np.arange(n)[:, None])
  # identical indices wherever the reference distances are not near-tied
  gap = np.diff(np.sort(np.sum((x[:, None].astype(np.float64)
                                - x[None]) ** 2, -1), axis=1), axis=1)
  untied = np.ones_like(ref_dist, bool)
  untied[:, :-1] &= gap[:, 1:k] > 1e-4  # no tie with the next one
  untied[:, 1:] &= gap[:, 1:k] > 1e-4  # nor with the previous one
  np.testing.assert_array_equal(idx[untied], ref_idx[untied])


def test_query_subset_and_integer_input():
  x = np.random.default_rng(0).integers(-5, 5, (200, 8))  # many ties
  rows = np.array([3, 150, 7])
  idx, dist = knn.all_knn(x, 4, queries=rows)
  _, ref_dist = brute_force(x, 4)
  np.testing.assert_allclose(dist, ref_dist[rows], atol=1e-4)
  assert idx.shape == (3, 4) and not np.any(idx == rows[:, None])


def test_compiles_once_for_equal_layouts(compile_log):
  rng = np.random.default_rng(1)
  # chunk min(1024, n) = 1024 and block n rounded up to 16 = 2000 for both
  assert (knn.layout(1990, 1024, 2048, 64, 16)
          == knn.layout(2000, 1024, 2048, 64, 16))
  first = rng.standard_normal((2000, 16)).astype(np.float32)
  second = rng.standard_normal((1990, 16)).astype(np.float32)
  with compile_log() as names:
    knn.all_knn(first, 8)
  assert sum("_knn_chunk" in name for name in names) == 1, names
  with compile_log() as names:
    knn.all_knn(second, 8)  # another N, the same padded shapes
    knn.all_knn(first, 8, queries=np.arange(1500))  # the same shapes
  assert not [name for name in names if "_knn_chunk" in name], names


@pytest.mark.parametrize("x,k,match", [
    (np.zeros((10,), np.float32), 3, r"must be \[N, d\]"),
    (np.zeros((10, 2, 2), np.float32), 3, r"must be \[N, d\]"),
    (np.zeros((10, 0), np.float32), 3, "d >= 1"),
    (np.zeros((10, 4), np.float32), 10, r"k must be in \[1, N\)"),
    (np.zeros((10, 4), np.float32), 0, r"k must be in \[1, N\)"),
    (np.array([[0.0, 1.0], [np.nan, 0.0], [1.0, 1.0]]), 1, "finite: 1 of 3"),
    (np.array([[0.0, np.inf], [1.0, 0.0], [1.0, 1.0]]), 1, "finite"),
])
def test_bad_input_raises(x, k, match):
  with pytest.raises(ValueError, match=match):
    knn.all_knn(x, k)


def test_bad_queries_and_layout_raise():
  x = np.zeros((20, 3), np.float32)
  with pytest.raises(ValueError, match="queries"):
    knn.all_knn(x, 3, queries=np.array([0, 20]))
  with pytest.raises(ValueError, match="queries"):
    knn.all_knn(x, 3, queries=np.array([0.5]))
  with pytest.raises(ValueError, match="multiple of group"):
    knn.all_knn(x, 3, block=20, group=16)


def test_progress_log():
  lines = []
  x = np.random.default_rng(2).standard_normal((300, 4)).astype(np.float32)
  knn.all_knn(x, 3, chunk=64, log=lines.append, log_every_s=0.0)
  assert len(lines) == 5 and lines[-1].startswith("[knn] 300/300 queries")


def test_drop_self_and_recall():
  found = np.array([[5, 0, 1], [2, 3, 4], [7, 2, 2]])
  np.testing.assert_array_equal(
      knn_timings.drop_self(found, np.array([0, 9, 2])),
      [[5, 1], [2, 3], [7, 2]])
  assert knn_timings.recall(np.array([[1, 2], [3, 4]]),
                            np.array([[2, 1], [3, 5]])) == 0.75


def test_benchmark_entry_through_run_only():
  settings = benchmark_config.get_config("smoke")
  settings.knn_n, settings.knn_dim, settings.knn_clusters = 600, 16, 20
  settings.matmul_size = 256  # the ceiling's matmul: cheap here
  lines = []
  entries = timing_suite.run_only(settings, ["knn_embedding"], lines.append)
  assert [e["name"] for e in entries] == ["knn_embedding"]
  entry = entries[0]
  assert {"n", "seconds", "recall", "faiss_exact_seconds",
          "faiss_hnsw_seconds"} <= set(entry)
  assert (entry["n"], entry["d"], entry["k"], entry["queries"]) == (
      600, 16, 32, 600)
  assert entry["seconds"] > 0 and entry["recall"] == 1.0
  assert entry["cpu_seconds"] > 0 and len(entry["load_average"]) == 2
  assert 0 < entry["fraction_of_matmul"] and entry["compile_s"] >= 0
  if HAS_FAISS:
    assert entry["recall_reference"] == "faiss IndexFlatL2"
    for key in ("faiss_exact_seconds", "faiss_hnsw_build_seconds",
                "faiss_hnsw_search_seconds", "faiss_exact_cpu_seconds",
                "cpu_ratio_vs_faiss_exact"):
      assert isinstance(entry[key], float) and entry[key] > 0, key
    assert entry["faiss_hnsw_seconds"] == pytest.approx(
        entry["faiss_hnsw_build_seconds"] + entry["faiss_hnsw_search_seconds"])
    assert 0.5 < entry["faiss_hnsw_recall"] <= 1.0
  else:
    assert entry["faiss_exact_seconds"] is None
    assert entry["faiss_hnsw_seconds"] is None
    assert any("faiss is not installed" in line for line in lines)
  for value in entry.values():
    if isinstance(value, float):
      assert math.isfinite(value)


def test_benchmark_entry_without_faiss(monkeypatch):
  find_spec = importlib.util.find_spec
  monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: (
      None if name == "faiss" else find_spec(name, *a)))
  settings = benchmark_config.get_config("smoke")
  settings.knn_n, settings.knn_dim = 300, 8
  lines = []
  entry = knn_timings.bench_knn_embedding(settings, lines.append,
                                          ceiling_gflops=1.0)
  assert entry["recall"] == 1.0 and entry["seconds"] > 0
  assert entry["recall_reference"].startswith("ours")
  for key in ("faiss_exact_seconds", "faiss_hnsw_seconds",
              "faiss_hnsw_recall", "ratio_vs_faiss_exact"):
    assert entry[key] is None, key
  assert any("faiss is not installed" in line for line in lines)


def test_benchmark_entry_subsamples_queries():
  settings = benchmark_config.get_config("smoke")
  settings.knn_n, settings.knn_dim, settings.knn_queries = 400, 8, 50
  entry = knn_timings.bench_knn_embedding(settings, ceiling_gflops=1.0)
  assert (entry["n"], entry["queries"], entry["recall"]) == (400, 50, 1.0)


def test_config_fields():
  full, smoke = (benchmark_config.get_config(""),
                 benchmark_config.get_config("smoke"))
  assert (full.knn_n, full.knn_dim, full.knn_k) == (100_000, 64, 32)
  assert smoke.knn_n == 2000
  assert "knn_embedding" in timing_suite.STANDALONE
  assert "knn_embedding" in timing_suite.GRAPH_NAMES
