"""What a benchmark config runs, in order, as one JSON-ready list of entries.

Entry names are a stable contract: REQUIRED_NAMES (stage_timings), then
GRAPH_NAMES (graph_timings: `graph_build`, the host graph build on
synthetic candidates; knn_timings: `knn_embedding`, the exact kNN of
knn_n embedding points, timed against faiss-cpu in the same run), then,
given an image dataset, IMAGE_NAMES (image_timings), then `pipeline_state`
given a pipeline to run. Each entry holds `name`, `device` and `repeats`
and its own timings (seconds, rates, FLOP counts). `config.only` runs some
entries alone, without the data of the others: the keys of STANDALONE
(matmul_f32, graph_build, knn_embedding), and `planning_cost`
(graph_timings: planning_cost.measure on one 100 000-node graph, training
its source run first where config.cost_run_dir holds none).

The config is experiments/configs/benchmark.py's. Data come from
p2v_jax.data.sources (data_gen, imported only when data are generated);
the navigation configs of the image networks, the timed pipeline and the
planning-cost run come in as `get_nav_config`, so this package imports
nothing from experiments/.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from p2v_jax import pipeline
from p2v_jax.data import sources
from p2v_jax.paper import graph_timings
from p2v_jax.paper import image_timings
from p2v_jax.paper import knn_timings
from p2v_jax.paper import stage_timings as stages
from p2v_jax.paper import torch_allpairs

Entry = dict[str, Any]
Log = Callable[[str], None]

REQUIRED_NAMES = ("matmul_f32", "local_metric_train_step_state",
                  "local_metric_allpairs_state", "plan2vec_update_state",
                  "greedy_plan_query", "dijkstra_query_scipy")
GRAPH_NAMES = ("graph_build", "knn_embedding")
IMAGE_NAMES = image_timings.IMAGE_NAMES

STANDALONE = {
    "matmul_f32": lambda s: stages.bench_matmul(
        s.matmul_size, max(s.repeats, s.matmul_min_repeats), s.seed),
    "graph_build": graph_timings.bench_graph_build_settings,
    "knn_embedding": knn_timings.bench_knn_embedding}


def _plain(value: Any) -> Any:
  """Numpy scalars -> Python numbers, so entries are JSON-serialisable."""
  if isinstance(value, (np.integer, np.bool_)):
    return value.item()
  if isinstance(value, np.floating):
    return float(value)
  return value


def _recorder(entries: list[Entry], log: Log | None) -> Callable[[Entry],
                                                                 None]:
  def record(entry: Entry) -> None:
    entries.append({k: _plain(v) for k, v in entry.items()})
    if log is not None:
      log(f"[benchmark] {entry['name']} done")
  return record


def run_only(settings: Any, names: list[str], log: Log | None = None,
             get_nav_config: Callable[[str], Any] | None = None
             ) -> list[Entry]:
  """The entries `names` (STANDALONE keys or `planning_cost`), in order.

  Raises:
    ValueError: a name that cannot run alone, or planning_cost without
      get_nav_config.
  """
  unknown = [name for name in names
             if name not in STANDALONE and name != "planning_cost"]
  if unknown:
    raise ValueError(f"cannot run {unknown} alone; choose from "
                     f"{sorted(STANDALONE) + ['planning_cost']}")
  if "planning_cost" in names and get_nav_config is None:
    raise ValueError("planning_cost needs get_nav_config")
  entries = []
  record = _recorder(entries, log)
  for name in names:
    if name == "planning_cost":
      record(graph_timings.bench_planning_cost(settings, get_nav_config,
                                               log or (lambda _: None)))
    elif name == "knn_embedding":  # long at 1M points: progress lines
      record(knn_timings.bench_knn_embedding(settings, log))
    else:
      record(STANDALONE[name](settings))
  return entries


def run_all(settings: Any, dataset: Any, log: Log | None = None,
            run_pipeline: Callable[[], dict[str, Any]] | None = None,
            image_dataset: Any = None, image_config: Any = None,
            render_timing: dict[str, Any] | None = None) -> list[Entry]:
  """Runs every benchmark; returns the entries in pipeline order.

  Args:
    settings: the benchmark config.
    dataset: the TrajectoryDataset of state frames to benchmark on.
    log: optional progress callback, given one line per finished entry.
    run_pipeline: optional callable running a whole pipeline and returning
      its results.json dict; adds a `pipeline_state` entry.
    image_dataset: optional TrajectoryDataset of uint8 image frames; adds
      the IMAGE_NAMES entries.
    image_config: the navigation image config whose networks those entries
      time (required with image_dataset).
    render_timing: the rendering timing for `render_image` (see
      image_timings.bench_render); None reads it from image_dataset.meta,
      which `generate(obs="image")` fills.

  Returns:
    One dict per entry of REQUIRED_NAMES and GRAPH_NAMES (then IMAGE_NAMES
    with image_dataset, then `pipeline_state` with run_pipeline).

  Raises:
    ValueError: bad image inputs (checked before anything runs).
  """
  if image_dataset is not None:
    render_timing = image_timings.check_image_inputs(
        image_dataset, image_config, render_timing)
  ctx = stages.Context(settings, dataset=dataset)
  entries = []
  record = _recorder(entries, log)
  record(STANDALONE["matmul_f32"](settings))
  ceiling = entries[0]["achieved_gflops"]
  record(stages.bench_local_metric_train(ctx))
  allpairs = stages.bench_allpairs(ctx)
  allpairs["fraction_of_matmul"] = allpairs["achieved_gflops"] / ceiling
  if settings.get("torch_peer", True) and torch_allpairs.available():
    allpairs.update(torch_allpairs.bench(
        ctx.metric, ctx.metric_params, dataset.obs, settings.num_neighbors,
        chunk_size=settings.get("torch_chunk_size", 128)))
    allpairs["speedup_vs_torch"] = (allpairs["pairs_per_s"]
                                    / allpairs["torch_pairs_per_s"])
  else:
    allpairs["torch_pairs_per_s"] = None  # torch not installed, or off
  record(allpairs)
  record(stages.bench_plan2vec(ctx))
  for entry in stages.bench_greedy_and_dijkstra(ctx):
    record(entry)
  record(STANDALONE["graph_build"](settings))
  record(knn_timings.bench_knn_embedding(settings, log, ceiling))
  if image_dataset is not None:
    for entry in image_timings.image_entries(settings, image_dataset,
                                             image_config, render_timing):
      if "achieved_gflops" in entry:
        entry["fraction_of_matmul"] = entry["achieved_gflops"] / ceiling
      record(entry)
  if run_pipeline is not None:
    record(stages.bench_pipeline(run_pipeline))
  return entries


def _image_inputs(settings: Any, get_nav_config: Callable[[str], Any]
                  ) -> dict[str, Any]:
  """run_all's image arguments: n rendered frames of the state rollouts
  (timed), and the image config with the benchmark's layout."""
  data_config = sources.nav_data_config(
      settings.layout, max(settings.n // 10, 1), settings.seed)
  data_config.obs = "image"
  start = time.perf_counter()
  image_dataset = sources.make_dataset(data_config)
  render_timing = image_timings.render_timing_from_meta(
      image_dataset.meta, image_dataset.num_frames)
  render_timing["wall_s"] = time.perf_counter() - start
  image_config = get_nav_config(settings.image_config)  # network sections
  image_config.layout = settings.layout
  return dict(image_dataset=image_dataset, image_config=image_config,
              render_timing=render_timing)


def run(settings: Any, get_nav_config: Callable[[str], Any],
        log: Log | None = None) -> list[Entry]:
  """Every entry the benchmark config asks for (see module docstring).

  Args:
    settings: the benchmark config.
    get_nav_config: experiments/configs/nav.py's get_config.
    log: optional progress callback.
  """
  only = [name for name in settings.only.split(",") if name]
  if only:
    return run_only(settings, only, log, get_nav_config)
  dataset = sources.make_dataset(sources.nav_data_config(
      settings.layout, max(settings.n // 10, 1), settings.seed))
  image_kw = _image_inputs(settings, get_nav_config) if settings.image \
      else {}

  def run_pipeline():
    config = get_nav_config(settings.pipeline_config)
    config.quiet, config.figures = True, False
    with tempfile.TemporaryDirectory() as workdir:
      return pipeline.train_and_evaluate(config, workdir,
                                         sources.make_dataset)

  return run_all(settings, dataset, log,
                 run_pipeline=run_pipeline if settings.pipeline else None,
                 **image_kw)


_HEADLINE = ("achieved_gflops", "steps_per_s", "pairs_per_s", "queries_per_s",
             "images_per_s", "nodes_per_s")


def format_table(entries: list[Entry]) -> str:
  """A short human-readable table of the entries."""
  rows = [("name", "throughput", "GFLOP/s", "compile_s", "extra")]
  for e in entries:
    rate = next((f"{e[k]:.4g} {k[:-6]}/s" for k in _HEADLINE[1:] if k in e),
                "-")
    extra = ""
    if e.get("faiss_exact_seconds") is not None:
      extra = (f"recall={e['recall']:.4f}, x{e['ratio_vs_faiss_exact']:.3g} "
               f"faiss exact, x{e['ratio_vs_faiss_hnsw']:.3g} faiss HNSW")
    elif "fraction_of_matmul" in e:
      extra = f"fraction_of_matmul={e['fraction_of_matmul']:.3f}"
      if "fraction_of_head_layers" in e:
        extra += f", of its own layers {e['fraction_of_head_layers']:.3f}"
      if e.get("speedup_vs_torch") is not None:
        extra += f", x{e['speedup_vs_torch']:.3g} PyTorch"
    elif "greedy_speedup_vs_dijkstra" in e:
      extra = f"speedup_vs_dijkstra={e['greedy_speedup_vs_dijkstra']:.3g}"
    elif "rerank_seconds" in e:
      extra = (f"seconds={e['seconds']:.3g} (rerank "
               f"{e['rerank_seconds']:.3g}, symmetrize "
               f"{e['symmetrize_seconds']:.3g})")
    elif "by_edge_cost" in e:
      extra = "; ".join(
          f"{cost}: greedy x{h['plan2vec_greedy_speedup_vs_dijkstra_full']:.3g}"
          f" full / x{h['plan2vec_greedy_speedup_vs_dijkstra_early']:.3g} "
          "early Dijkstra" for cost, h in e["by_edge_cost"].items())
    rows.append((e["name"], rate,
                 f"{e['achieved_gflops']:.4g}" if "achieved_gflops" in e
                 else "-",
                 f"{e['compile_s']:.3f}" if "compile_s" in e else "-", extra))
  widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
  return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip()
                   for r in rows)
