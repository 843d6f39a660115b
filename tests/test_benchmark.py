"""Tests of p2v_jax.benchmark and the experiments.benchmark binary."""

import json
import math
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import pytest

from experiments import common
from p2v_jax import benchmark

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMOKE_N = 500
# Fields that must be strictly positive wherever they appear.
POSITIVE = ("achieved_gflops", "steps_per_s", "pairs_per_s", "queries_per_s",
            "seconds_per_query", "first_call_s", "steady_s",
            "greedy_speedup_vs_dijkstra", "fraction_of_matmul")


@pytest.fixture(scope="module")
def entries():
  settings = benchmark.smoke_settings(n=SMOKE_N)
  dataset = common.make_dataset(common.nav_data_config(
      settings.layout, SMOKE_N // 10, settings.seed))
  return benchmark.run_all(settings, dataset)


def _by_name(entries):
  return {e["name"]: e for e in entries}


def test_every_required_entry_once(entries):
  names = [e["name"] for e in entries]
  assert sorted(names) == sorted(benchmark.REQUIRED_NAMES)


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


def test_json_and_table(entries):
  json.dumps(entries, allow_nan=False)
  table = benchmark.format_table(entries)
  for name in benchmark.REQUIRED_NAMES:
    assert name in table


def test_time_chunks_threads_state():
  chunk = jax.jit(lambda s, x: (s + x, {"m": s}))
  first, steady, compile_s, state = benchmark.time_chunks(
      chunk, jnp.zeros(()), (1.0,), repeats=3)
  assert float(state) == 4.0
  assert first > 0 and steady > 0 and compile_s >= 0


def test_binary_writes_json_list(tmp_path):
  out = tmp_path / "bench.json"
  subprocess.run(
      [sys.executable, "-m", "experiments.benchmark", "--smoke", "--nopipeline",
       f"--n={SMOKE_N}", f"--out={out}"],
      cwd=REPO_ROOT, check=True, capture_output=True, timeout=120)
  result = json.loads(out.read_text())
  assert isinstance(result, list)
  names = {e["name"] for e in result}
  assert {"matmul_f32", "local_metric_allpairs_state"} <= names
  assert os.listdir(tmp_path) == ["bench.json"]  # no temp file left
