"""Tests of p2v_jax.paper.stage_timings and the experiments.benchmark binary."""

import json
import math
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from p2v_jax.data import sources as common
from experiments.configs import nav
from p2v_jax.paper import stage_timings as benchmark
from p2v_jax.data.dataset import TrajectoryDataset

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMOKE_N = 500
# Fields that must be strictly positive wherever they appear.
POSITIVE = ("achieved_gflops", "steps_per_s", "pairs_per_s", "queries_per_s",
            "seconds_per_query", "first_call_s", "steady_s",
            "greedy_speedup_vs_dijkstra", "fraction_of_matmul",
            "images_per_s", "render_s", "seconds", "flops_per_call",
            "flops_per_step", "encoder_flops_per_image")
ALL_NAMES = (benchmark.REQUIRED_NAMES + benchmark.GRAPH_NAMES
             + benchmark.IMAGE_NAMES)


def _image_data_config(settings):
  config = common.nav_data_config(settings.layout, SMOKE_N // 10,
                                  settings.seed)
  config.obs = "image"
  return config


@pytest.fixture(scope="module")
def entries():
  settings = benchmark.smoke_settings(n=SMOKE_N)
  dataset = common.make_dataset(common.nav_data_config(
      settings.layout, SMOKE_N // 10, settings.seed))
  image_dataset = common.make_dataset(_image_data_config(settings))
  return benchmark.run_all(settings, dataset, image_dataset=image_dataset,
                           image_config=nav.get_config("c_maze_image"))


def _by_name(entries):
  return {e["name"]: e for e in entries}


def test_every_required_entry_once(entries):
  names = [e["name"] for e in entries]
  assert sorted(names) == sorted(ALL_NAMES)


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


def test_image_fields(entries):
  e = _by_name(entries)
  render = e["render_image"]
  assert render["n"] == SMOKE_N and render["image_size"] == 64
  assert render["images_per_s"] == pytest.approx(SMOKE_N / render["render_s"])
  train = e["local_metric_train_step_image"]
  assert (train["batch"], train["steps_per_call"], train["unroll"]) == (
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
  settings = benchmark.smoke_settings(n=SMOKE_N)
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
  entry = benchmark.bench_render(dict(images=200, render_s=0.5, setup_s=0.1,
                                      wall_s=0.8, image_size=64))
  assert entry["name"] == "render_image"
  assert entry["images_per_s"] == pytest.approx(400.0)
  assert (entry["n"], entry["wall_s"], entry["setup_s"]) == (200, 0.8, 0.1)


def test_json_and_table(entries):
  json.dumps(entries, allow_nan=False)
  table = benchmark.format_table(entries)
  for name in ALL_NAMES:
    assert name in table


def test_time_chunks_threads_state():
  chunk = jax.jit(lambda s, x: (s + x, {"m": s}))
  first, steady, compile_s, state = benchmark.time_chunks(
      chunk, jnp.zeros(()), (1.0,), repeats=3)
  assert float(state) == 4.0
  assert first > 0 and steady > 0 and compile_s >= 0


def test_binary_writes_json_list(tmp_path):
  out = tmp_path / "bench.json"
  # The tests' settings in the child too: strict rank promotion, and the
  # persistent compile cache that the `entries` fixture (same shapes) filled.
  env = dict(os.environ, JAX_NUMPY_RANK_PROMOTION="raise",
             JAX_COMPILATION_CACHE_DIR=jax.config.jax_compilation_cache_dir
             or os.path.join(REPO_ROOT, ".jax_cache"),
             JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
             JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")
  subprocess.run(
      [sys.executable, "-m", "experiments.benchmark", "--smoke", "--nopipeline",
       f"--n={SMOKE_N}", f"--out={out}"],
      cwd=REPO_ROOT, check=True, capture_output=True, timeout=120, env=env)
  result = json.loads(out.read_text())
  assert isinstance(result, list)
  names = {e["name"] for e in result}
  assert {"matmul_f32", "local_metric_allpairs_state"} <= names
  assert set(benchmark.IMAGE_NAMES) <= names
  by_name = _by_name(result)
  render = by_name["render_image"]
  assert render["n"] == SMOKE_N and render["wall_s"] >= render["render_s"]
  for name in benchmark.IMAGE_NAMES:
    for key in ("images_per_s", "steps_per_s", "pairs_per_s",
                "achieved_gflops"):
      if key in by_name[name]:
        value = by_name[name][key]
        assert math.isfinite(value) and value > 0, (name, key, value)
  assert os.listdir(tmp_path) == ["bench.json"]  # no temp file left
