"""Tests of the benchmark entries (p2v_jax.paper.*_timings, timing_suite) and
of the experiments.benchmark binary."""

import json
import math
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import scipy.sparse
import scipy.sparse.csgraph

from experiments.configs import benchmark as benchmark_config
from experiments.configs import nav
from p2v_jax import local_metric as lm
from p2v_jax import nets
from p2v_jax.data.dataset import TrajectoryDataset
from p2v_jax.eval import planning_cost
from p2v_jax.paper import graph_timings
from p2v_jax.paper import image_timings
from p2v_jax.paper import stage_timings
from p2v_jax.paper import timing_suite as benchmark

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMOKE_N = 500
# Fields that must be strictly positive wherever they appear.
POSITIVE = ("achieved_gflops", "steps_per_s", "pairs_per_s", "queries_per_s",
            "seconds_per_query", "first_call_s", "steady_s",
            "greedy_speedup_vs_dijkstra", "fraction_of_matmul",
            "images_per_s", "render_s", "seconds", "flops_per_call",
            "flops_per_step", "encoder_flops_per_image", "nodes_per_s",
            "rerank_seconds", "symmetrize_seconds", "from_neighbors_seconds")
ALL_NAMES = (benchmark.REQUIRED_NAMES + benchmark.GRAPH_NAMES
             + benchmark.IMAGE_NAMES)


def smoke_settings(n=SMOKE_N):
  settings = benchmark_config.get_config("smoke")
  settings.n = n
  return settings


@pytest.fixture(scope="module")
def entries():  # used by slow tests only
  # the binary's own path (experiments.benchmark calls timing_suite.run):
  # its datasets, rendered frames and image config, without the pipeline
  settings = smoke_settings()
  settings.pipeline = False
  return benchmark.run(settings, nav.get_config)


def _by_name(entries):
  return {e["name"]: e for e in entries}


@pytest.mark.slow
def test_every_required_entry_once(entries):
  names = [e["name"] for e in entries]
  assert sorted(names) == sorted(ALL_NAMES)


@pytest.mark.slow
def test_numbers_are_finite_and_positive(entries):
  for entry in entries:
    assert entry["device"] == jax.devices()[0].platform
    assert isinstance(entry["repeats"], int) and entry["repeats"] >= 1
    for key, value in entry.items():
      if isinstance(value, (int, float)) and not isinstance(value, bool):
        assert math.isfinite(value), (entry["name"], key, value)
        assert value >= 0, (entry["name"], key, value)
      if key in POSITIVE:
        assert value > 0, (entry["name"], key, value)


@pytest.mark.slow
def test_required_fields(entries):
  e = _by_name(entries)
  assert e["matmul_f32"]["n"] == 2048
  for name in ("local_metric_train_step_state", "plan2vec_update_state"):
    assert {"steps_per_s", "achieved_gflops", "compile_s",
            "flops_note"} <= set(e[name])
  allpairs = e["local_metric_allpairs_state"]
  assert allpairs["n"] == SMOKE_N
  assert {"pairs_per_s", "achieved_gflops", "compile_s",
          "fraction_of_matmul"} <= set(allpairs)
  assert 0 < allpairs["fraction_of_matmul"] < 2
  assert allpairs["head_layers_gflops"] > 0
  assert allpairs["fraction_of_head_layers"] == pytest.approx(
      allpairs["achieved_gflops"] / allpairs["head_layers_gflops"])
  assert allpairs["pairs_per_s"] == pytest.approx(
      SMOKE_N**2 / allpairs["steady_s"])
  assert allpairs["achieved_gflops"] == pytest.approx(
      allpairs["pairs_per_s"] * allpairs["pair_flops"] / 1e9)
  greedy = e["greedy_plan_query"]
  assert greedy["queries"] == 500 and greedy["horizon"] == 50
  for name in ("greedy_plan_query", "dijkstra_query_scipy"):
    assert e[name]["seconds_per_query"] == pytest.approx(
        1 / e[name]["queries_per_s"])
  assert greedy["greedy_speedup_vs_dijkstra"] == pytest.approx(
      e["dijkstra_query_scipy"]["seconds_per_query"]
      / greedy["seconds_per_query"])


def test_head_layers_gflops_runs_the_metric_layers():
  net, params = nets.init_network(
      lambda rngs: nets.StatePairMetric(2, np.zeros((1, 2)), np.ones((1, 2)),
                                        embed=8, hidden=(16, 16),
                                        rngs=rngs), 0)
  rate = stage_timings.head_layers_gflops(lm.LocalMetric(net), params,
                                          rows=512, repeats=2)
  assert math.isfinite(rate) and rate > 0
  conv, conv_params = nets.init_network(
      lambda rngs: nets.SiameseMetric(latent=4, rngs=rngs), 0)
  with pytest.raises(TypeError, match="SiameseMetric"):
    stage_timings.head_layers_gflops(lm.LocalMetric(conv), conv_params, 8, 1)


@pytest.mark.slow
def test_graph_build_fields(entries):
  build = _by_name(entries)["graph_build"]
  assert (build["n"], build["num_candidates"], build["num_neighbors"]) == (
      SMOKE_N, 64, 128)
  assert build["seconds"] == pytest.approx(
      build["rerank_seconds"] + build["symmetrize_seconds"]
      + build["from_neighbors_seconds"])
  assert build["nodes_per_s"] == pytest.approx(SMOKE_N / build["seconds"])
  assert build["edges"] > 2 * SMOKE_N


def test_synthetic_candidates_look_like_real_ones():
  cand, scores, forced = graph_timings.synthetic_candidates(200, 16, 1.0, 3)
  assert cand.shape == scores.shape == (200, 16) and forced.shape == (200, 2)
  assert all(len(set(row)) == 16 for row in cand.tolist())  # distinct
  assert not np.any(cand == np.arange(200)[:, None])  # no self
  assert 0.0 <= scores.min() and scores.max() < 2.0
  np.testing.assert_array_equal(forced[:3], [[-1, 1], [0, 2], [1, 3]])
  np.testing.assert_array_equal(forced[9:11], [[8, -1], [-1, 11]])


def test_run_only_and_its_errors():
  settings = smoke_settings(n=300)
  entries = benchmark.run_only(settings, ["graph_build"])
  assert [e["name"] for e in entries] == ["graph_build"]
  assert entries[0]["n"] == 300
  settings.graph_n = 250
  assert benchmark.run_only(settings, ["graph_build"])[0]["n"] == 250
  with pytest.raises(ValueError, match="alone"):
    benchmark.run_only(settings, ["plan2vec_update_state"])
  with pytest.raises(ValueError, match="get_nav_config"):
    benchmark.run_only(settings, ["planning_cost"])


def test_config_args():
  full, smoke = benchmark_config.get_config(""), benchmark_config.get_config(
      "smoke")
  assert (full.n, full.repeats, full.only) == (10000, 3, "")
  assert (smoke.n, smoke.repeats) == (1000, 1)
  assert full.cost_rollouts * 10 == 100000
  with pytest.raises(ValueError, match="smoke"):
    benchmark_config.get_config("tiny")


def _random_graph(seed, n=300, degree=6):
  rng = np.random.default_rng(seed)
  src = np.repeat(np.arange(n), degree)
  dst = rng.integers(0, n, n * degree)
  cost = rng.choice([0.05, 0.5, 1.0, 3.0], n * degree)
  mat = scipy.sparse.csr_matrix((cost, (src, dst)), shape=(n, n))
  mat.sum_duplicates()
  return rng, mat


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_early_dijkstra_matches_full_dijkstra(seed):
  rng, mat = _random_graph(seed)
  n = mat.shape[0]
  max_edge = float(mat.data.max())
  for _ in range(20):
    start = int(rng.integers(n))
    region = rng.choice(n, int(rng.integers(1, 4)), replace=False)
    full = scipy.sparse.csgraph.dijkstra(mat, indices=start)
    cost, calls = planning_cost.early_dijkstra(mat, start, region, max_edge)
    assert cost == pytest.approx(full[region].min())
    assert calls >= (0 if start in region else 1)
  # unreachable: node n - 1 has no in-edges; a sink start reaches nothing
  mat = mat.tolil()
  mat[:, n - 1] = 0
  mat[0, :] = 0
  mat = mat.tocsr()
  mat.eliminate_zeros()
  assert planning_cost.early_dijkstra(mat, 1, np.array([n - 1]),
                                      max_edge)[0] == np.inf
  assert planning_cost.early_dijkstra(mat, 0, np.array([5]), max_edge) == (
      np.inf, 0)
  assert planning_cost.early_dijkstra(mat, 5, np.array([5]), max_edge) == (
      0.0, 0)


def test_markdown_reports_early_dijkstra():
  base = dict(nodes=1000, edge_cost="unit", expanded_per_query=10.0,
              seconds_per_query=1e-3, path_length=5.0, path_cost=5.0,
              success_rate=1.0)
  rows = [dict(base, method="plan2vec_greedy", speedup_vs_dijkstra_full=40.0,
               speedup_vs_dijkstra_early=12.5),
          dict(base, method="sptm_full", seconds_per_query_early_scipy=2e-3,
               seconds_per_query_early_python=9e-3,
               early_scipy_calls_per_query=4.0)]
  text = planning_cost.markdown(rows)
  assert "Dijkstra stopped at the goal region 2.00e-03 s/query" in text
  assert "40x faster than the full scipy Dijkstra, 12.5x" in text


@pytest.mark.slow
def test_image_fields(entries):
  e = _by_name(entries)
  render = e["render_image"]
  assert render["n"] == SMOKE_N and render["image_size"] == 64
  assert render["images_per_s"] == pytest.approx(SMOKE_N / render["render_s"])
  train = e["local_metric_train_step_image"]
  assert (train["batch"], train["steps_per_call"], train["stepwise"]) == (
      128, 10, True)
  assert {"steps_per_s", "achieved_gflops", "compile_s", "flops_note",
          "fraction_of_matmul"} <= set(train)
  assert train["flops_per_step"] == 3 * 2 * 128 * train[
      "encoder_flops_per_image"]
  assert train["achieved_gflops"] == pytest.approx(
      train["steps_per_s"] * train["flops_per_step"] / 1e9)
  search = e["image_neighbor_search"]
  assert search["n"] == SMOKE_N and search["pair_flops"] == 3 * 32
  assert search["pairs_per_s"] == pytest.approx(SMOKE_N**2
                                                / search["seconds"])
  assert search["flops_per_call"] == (
      SMOKE_N * search["encoder_flops_per_image"]
      + SMOKE_N**2 * search["pair_flops"])
  assert search["achieved_gflops"] == pytest.approx(
      search["flops_per_call"] / search["seconds"] / 1e9)
  update = e["plan2vec_update_image"]
  assert update["n"] == SMOKE_N and update["input_features"] == 32
  assert {"steps_per_s", "achieved_gflops", "compile_s",
          "fraction_of_matmul"} <= set(update)
  assert "no convolution" in update["flops_note"]
  matmul = e["matmul_f32"]["achieved_gflops"]
  for name in ("local_metric_train_step_image", "image_neighbor_search",
               "plan2vec_update_image"):
    assert e[name]["fraction_of_matmul"] == pytest.approx(
        e[name]["achieved_gflops"] / matmul)


def test_image_inputs_checked_before_running():
  settings = smoke_settings()
  frames = TrajectoryDataset(
      obs=np.zeros((10, 64, 64), np.uint8),
      traj_id=np.zeros(10, np.int32), t=np.arange(10, dtype=np.int32))
  # dataset=None: the checks fail before any state benchmark would run
  with pytest.raises(ValueError, match="image_config"):
    benchmark.run_all(settings, None, image_dataset=frames)
  with pytest.raises(ValueError, match="render timing"):
    benchmark.run_all(settings, None, image_dataset=frames,
                      image_config=nav.get_config("c_maze_image"))
  stacked = nav.get_config("c_maze_image")
  stacked.local_metric.arch = "stacked"
  with pytest.raises(ValueError, match="siamese"):
    benchmark.run_all(settings, None, image_dataset=frames,
                      image_config=stacked, render_timing=dict(
                          images=10, render_s=0.1))


def test_bench_render_from_a_caller_timing():
  entry = image_timings.bench_render(dict(images=200, render_s=0.5, setup_s=0.1,
                                      wall_s=0.8, image_size=64))
  assert entry["name"] == "render_image"
  assert entry["images_per_s"] == pytest.approx(400.0)
  assert (entry["n"], entry["wall_s"], entry["setup_s"]) == (200, 0.8, 0.1)


@pytest.mark.slow
def test_json_and_table(entries):
  json.dumps(entries, allow_nan=False)
  table = benchmark.format_table(entries)
  for name in ALL_NAMES:
    assert name in table


def test_time_chunks_threads_state():
  chunk = jax.jit(lambda s, x: (s + x, {"m": s}))
  first, steady, compile_s, state = stage_timings.time_chunks(
      chunk, jnp.zeros(()), (1.0,), repeats=3)
  assert float(state) == 4.0
  assert first > 0 and steady > 0 and compile_s >= 0


@pytest.mark.slow
def test_binary_writes_json_list(tmp_path, entries):
  # the binary is a thin main over timing_suite.run, which the `entries`
  # fixture runs in-process; here its flags and its output file, on
  # entries that need no dataset
  render = _by_name(entries)["render_image"]
  assert render["wall_s"] >= render["render_s"]
  out = tmp_path / "bench.json"
  # The tests' settings in the child too: strict rank promotion, and the
  # persistent compile cache.
  env = dict(os.environ, JAX_NUMPY_RANK_PROMOTION="raise",
             JAX_COMPILATION_CACHE_DIR=jax.config.jax_compilation_cache_dir
             or os.path.join(REPO_ROOT, ".jax_cache"),
             JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
             JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")
  subprocess.run(
      [sys.executable, "-m", "experiments.benchmark",
       "--config=experiments/configs/benchmark.py:smoke",
       "--config.only=matmul_f32,graph_build", "--config.graph_n=300",
       f"--out={out}"],
      cwd=REPO_ROOT, check=True, capture_output=True, timeout=120, env=env)
  result = json.loads(out.read_text())
  assert isinstance(result, list)
  assert [e["name"] for e in result] == ["matmul_f32", "graph_build"]
  assert result[1]["n"] == 300
  gflops = result[0]["achieved_gflops"]
  assert math.isfinite(gflops) and gflops > 0
  assert os.listdir(tmp_path) == ["bench.json"]  # no temp file left
