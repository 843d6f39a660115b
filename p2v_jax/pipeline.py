"""The whole Plan2Vec pipeline for one config: `train_and_evaluate`.

data -> local metric -> neighbour search -> graph -> Plan2Vec -> baselines
(baselines/registry.py, `config.eval.baselines`) -> evaluation -> figures.
Every stage leaves its result in the workdir (dataset.npz, orbax
checkpoints, graph.npz, vae_embedding.npy, embedding.npy, results.json), so
a run that is killed and started again with the same command resumes where
it stopped and ends with the same numbers. Training reads only `obs`,
`traj_id` and `t`; `pos` is given to evaluation, figures and the oracle
baseline alone.
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import functools
import json
import os
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
import optax

from p2v_jax import candidates as candidates_lib
from p2v_jax import files
from p2v_jax.eval import clean_v1 as evaluation
from p2v_jax import graph as graph_lib
from p2v_jax import heads
from p2v_jax import local_metric as lm_lib
from p2v_jax import distributed
from p2v_jax import mesh as mesh_lib
from p2v_jax import models
from p2v_jax import neighbors as nbr_lib
from p2v_jax import objectives
from p2v_jax import plan2vec as p2v_lib
from p2v_jax.baselines import registry
from p2v_jax.checkpoint import Checkpointer
from p2v_jax.data import pairs as pairs_lib
from p2v_jax.data.dataset import DataError, TrajectoryDataset
from p2v_jax.metric_writer import CompileStats, MetricWriter
from p2v_jax.training import run_resumable

DatasetFactory = Callable[[ml_collections.ConfigDict], TrajectoryDataset]


def log(msg: str) -> None:
  if jax.process_index() == 0:
    print(msg, file=sys.stderr, flush=True)


# Config keys added after runs were made, with the value those runs used:
# a workdir whose config.json lacks one is still current at that value.
ADDED_SINCE = {"graph.search": "all_pairs", "graph.num_candidates": 256,
               "controller.max_episodes": 0, "plan2vec.head": "l2",
               "plan2vec.iqe_component": 8,
               "plan2vec.objective": "value_iteration",
               "plan2vec.expectile_tau": 0.7, "plan2vec.distill_sources": 256,
               "plan2vec.qrl_cap": 0.0, "plan2vec.qrl_penalty": 100.0,
               "eval.planner": "greedy", "eval.planners": [],
               "eval.lookahead": 2, "mesh_groups": 0}


def write_config(config: ml_collections.ConfigDict, workdir: str,
                 check_only: bool = False,
                 ignore: tuple[str, ...] = ()) -> None:
  """Writes config.json; refuses a workdir that holds another config.

  `ignore`: "group.field" (or top-level "field") keys allowed to differ
  (test-time settings that do not change what was trained)."""
  path = os.path.join(workdir, "config.json")
  text = config.to_json_best_effort(sort_keys=True, indent=2)
  if os.path.exists(path):
    with open(path) as f:
      old = json.load(f)
    new = json.loads(text)
    for key, default in ADDED_SINCE.items():
      # a workdir written before the key existed ran with its default
      group, _, field = key.rpartition(".")
      old_group = old.get(group, {}) if group else old
      new_group = new.get(group, {}) if group else new
      if field not in old_group and new_group.get(field) == default:
        new_group.pop(field)
    for key in ignore:
      group, _, field = key.rpartition(".")
      for side in (old, new):
        (side.get(group, {}) if group else side).pop(field, None)
    if old != new:
      changed = sorted(k for k in set(old) | set(new)
                       if old.get(k) != new.get(k))
      raise ValueError(f"{path}: this workdir holds a run of a different "
                       f"config (differs in {changed}); use a new --workdir")
  elif not check_only:
    files.write_text(path, text)


def load_dataset(config, workdir: str,
                 make_dataset: DatasetFactory | None) -> TrajectoryDataset:
  """The run's dataset. In a multi-process run image frames stay in the
  file, memory-mapped (`TrajectoryDataset.load(map_frames=True)`): each
  process reads the rows its devices train on and encode
  (`neighbors.encode_all`, `mesh.by_process_rows`), not the whole file.
  A dataset the run generates is generated and saved by process 0 alone;
  the others wait for the file."""
  map_frames = distributed.process_count() > 1
  if config.data_path:
    return TrajectoryDataset.load(config.data_path, map_frames=map_frames)
  path = os.path.join(workdir, "dataset.npz")
  if os.path.exists(path):
    return TrajectoryDataset.load(path, map_frames=map_frames)
  if make_dataset is None:
    raise DataError(f"{path}: no dataset; set config.data_path or pass "
                    "make_dataset")
  if not map_frames:
    ds = make_dataset(config)
    ds.save(path)
    return ds
  # several processes: process 0 renders and saves the dataset, the others
  # wait for the file (they would render the same frames) and all map it
  if distributed.is_writer():
    make_dataset(config).save(path)
  distributed.barrier("dataset_saved")
  return TrajectoryDataset.load(path, map_frames=True)


def load_heldout(config, workdir: str,
                 make_heldout: DatasetFactory) -> TrajectoryDataset:
  """Fresh rollouts for `clean-v1-heldout`, cached in workdir/heldout.npz."""
  path = os.path.join(workdir, "heldout.npz")
  if os.path.exists(path):
    return TrajectoryDataset.load(path)
  ds = make_heldout(config)
  ds.save(path)
  return ds


def without_ground_truth(ds: TrajectoryDataset) -> TrajectoryDataset:
  """The view of a dataset that training is allowed to see."""
  return dataclasses.replace(ds, pos=None, segments=None)


def learning_rate(peak: float, schedule: str, steps: int):
  if schedule == "constant":
    return peak
  if schedule == "cosine":
    return optax.cosine_decay_schedule(peak, steps)
  raise ValueError(f"lr_schedule must be 'constant' or 'cosine', got "
                   f"{schedule!r}")


def train_local_metric(config, train_ds: TrajectoryDataset, workdir: str,
                       writer: MetricWriter, mesh=None):
  """Trains on 90 % of the trajectories (on `mesh`, p2v_jax/mesh.py, when
  given); accuracy on the held-out rest."""
  c = config.local_metric
  train_ids, held_ids = pairs_lib.split_trajectories(
      train_ds, c.holdout_fraction, config.seed)
  # several processes: each compares and scores only its own rows' frames
  by_process = distributed.process_count() > 1
  map_rows = (functools.partial(mesh_lib.by_process_rows, mesh=mesh)
              if by_process else None)
  tables = pairs_lib.build_pair_tables(train_ds, train_ids, c.max_k,
                                       map_rows=map_rows)
  metric, params = models.build_local_metric(config, train_ds.obs,
                                             config.seed)
  optimizer = optax.adam(c.learning_rate)
  state = mesh_lib.replicate(lm_lib.init_state(params, optimizer), mesh)
  chunk = lm_lib.make_train_chunk(metric, optimizer, c.batch_size,
                                  c.steps_per_call, config.seed,
                                  stepwise=train_ds.is_image, mesh=mesh,
                                  mesh_groups=config.get("mesh_groups", 0))
  data = lm_lib.PairData.from_tables(train_ds.obs, tables, mesh)
  ckpt = Checkpointer(os.path.join(workdir, "checkpoints", "local_metric"))
  state = run_resumable(
      stage="local_metric", state=state,
      chunk_fn=lambda s: chunk(s, data), total_steps=c.steps,
      steps_per_call=c.steps_per_call, checkpointer=ckpt, writer=writer,
      checkpoint_every=c.checkpoint_every, quiet=config.quiet)
  ckpt.close()
  params = _off_mesh(state.params, mesh)
  held_tables = pairs_lib.build_pair_tables(
      train_ds, held_ids, c.max_k, identical_tol=tables.identical_tol,
      map_rows=map_rows)
  ev = pairs_lib.evaluation_pairs(train_ds, held_tables,
                                  c.eval_pairs_per_class, config.seed + 1)
  if by_process:
    scores = lm_lib.score_encoded_pairs(
        metric, params, nbr_lib.encode_all(metric, params, train_ds.obs,
                                           mesh=mesh),
        ev["first"], ev["second"])
  else:
    scores = lm_lib.score_pairs(metric, params, train_ds.obs,
                                ev["first"], ev["second"])
  accuracy = lm_lib.accuracy_by_class(scores, ev["label"], ev["code"],
                                      c.max_k)
  accuracy["identical_fraction_of_steps"] = float(
      np.mean(tables.pos_label == 0))
  return metric, params, accuracy


def search_graph(config, metric, params, train_ds: TrajectoryDataset,
                 mesh=None) -> dict[str, Any]:
  """Neighbours of every node by `config.graph.search`: "all_pairs" (the
  paper's batched search) or "candidates" (the `num_candidates` nearest
  observations in L2, reranked by the local metric)."""
  c = config.graph
  forced = nbr_lib.trajectory_neighbors(train_ds.prev_index(),
                                        train_ds.next_index())
  search = c.get("search", "all_pairs")
  if search == "candidates":
    return candidates_lib.candidate_neighbors(
        metric, params, train_ds.obs, forced,
        num_candidates=c.num_candidates, num_neighbors=c.num_neighbors,
        radius=c.radius)
  if search != "all_pairs":
    raise ValueError(f"graph.search must be 'all_pairs' or 'candidates', "
                     f"got {search!r}")
  return nbr_lib.search_neighbors(
      metric, params, train_ds.obs, forced, num_neighbors=c.num_neighbors,
      radius=c.radius, min_score=c.min_score,
      min_neighbors=c.min_neighbors, fallback_radius=c.fallback_radius,
      chunk_size=c.chunk_size, key_block=c.key_block,
      progress=not config.quiet, mesh=mesh)


def build_graph(config, metric, params, train_ds: TrajectoryDataset,
                workdir: str, mesh=None) -> tuple[graph_lib.Graph, float]:
  """Neighbour search (`search_graph`), cached in workdir/graph.npz."""
  c = config.graph
  path = os.path.join(workdir, "graph.npz")
  seconds = float("nan")
  if os.path.exists(path):
    with np.load(path, allow_pickle=False) as f:
      idx, score, valid = f["idx"], f["score"], f["valid"]
  else:
    out = search_graph(config, metric, params, train_ds, mesh)
    idx, score, valid, seconds = (out["idx"], out["score"], out["valid"],
                                  out["seconds"])
    if c.symmetrize:
      idx, score, valid = graph_lib.symmetrize(idx, score, valid,
                                               c.num_neighbors)
    files.savez(path, idx=idx, score=score, valid=valid)
  return graph_lib.from_neighbors(idx, score, valid, c.min_cost,
                                  c.cost_offset), seconds


def train_plan2vec(config, inputs: np.ndarray, graph: graph_lib.Graph,
                   workdir: str, writer: MetricWriter, mesh=None):
  """Value iteration on the graph; `inputs` [N, F] from models.phi_inputs."""
  c = config.plan2vec
  head, objective = c.get("head", "l2"), c.get("objective", "value_iteration")
  heads.check_head(head, c.latent, c.get("iqe_component", 8))
  objectives.check_objective(objective)
  net, params = models.build_embedding(config, inputs, config.seed + 7)
  optimizer = optax.adam(learning_rate(c.learning_rate, c.lr_schedule,
                                       c.steps))
  state = mesh_lib.replicate(p2v_lib.init_state(params, optimizer), mesh)
  table = None
  if objective == "distillation":
    table = tuple(jnp.asarray(a) for a in objectives.shortest_path_table(
        graph, c.get("distill_sources", 256), config.seed + 13))
  qrl_cap = c.get("qrl_cap", 0.0)
  if objective == "qrl" and qrl_cap <= 0:
    qrl_cap = 1.5 * objectives.largest_path_cost(graph, config.seed + 13)
    log(f"[plan2vec] qrl_cap = {qrl_cap:.3f} (1.5 x the graph's largest "
        "path cost from 32 sources)")
  chunk = p2v_lib.make_train_chunk(
      net, optimizer, uniform_batch=c.uniform_batch,
      rollout_agents=c.rollout_agents, rollout_horizon=c.rollout_horizon,
      epsilon=c.epsilon, her_fraction=c.her_fraction,
      target_tau=c.target_tau, steps_per_call=c.steps_per_call,
      refresh_every=c.refresh_every, seed=config.seed,
      huber_delta=c.huber_delta, mesh=mesh, head=head,
      iqe_component=c.get("iqe_component", 8), objective=objective,
      expectile_tau=c.get("expectile_tau", 0.7), qrl_cap=qrl_cap,
      qrl_penalty=c.get("qrl_penalty", 100.0),
      mesh_groups=config.get("mesh_groups", 0))
  if inputs.ndim > 2:  # a conv Phi's frames: split by rows over the mesh,
    # each process reading its own (the batch's frames are gathered in jit)
    obs = mesh_lib.split_rows(inputs, mesh)
    graph, table = mesh_lib.replicate((graph, table), mesh)
  else:
    obs, graph, table = mesh_lib.replicate(
        (jnp.asarray(inputs), graph, table), mesh)
  ckpt = Checkpointer(os.path.join(workdir, "checkpoints", "plan2vec"))
  state = run_resumable(
      stage="plan2vec", state=state,
      chunk_fn=lambda s: chunk(s, obs, graph, table), total_steps=c.steps,
      steps_per_call=c.steps_per_call, checkpointer=ckpt, writer=writer,
      checkpoint_every=c.checkpoint_every, quiet=config.quiet)
  ckpt.close()
  return net, _off_mesh(state.params, mesh)


def _off_mesh(params, mesh):
  """A stage's trained parameters as host arrays when it trained on a mesh:
  what follows (evaluation, the closed loop's controller) runs on one
  device in each process and must not mix mesh-placed and device-placed
  arrays."""
  return params if mesh is None else distributed.to_host(params)


STAGES = ("data", "local_metric", "graph", "plan2vec", "eval")


def train_and_evaluate(config: ml_collections.ConfigDict, workdir: str,
                       make_dataset: DatasetFactory | None = None,
                       stop_after: str = "eval",
                       make_heldout: DatasetFactory | None = None
                       ) -> dict[str, Any]:
  """Runs (or resumes) the pipeline; writes and returns results.json.

  `stop_after` ends the run after one of STAGES (its outputs stay in the
  workdir for the next call to resume from); the returned dict then holds
  what was computed so far. JAX's persistent compilation cache is on
  (`config.compile_cache`: a folder, "off", or "" for
  files.default_compile_cache_dir()); results.json's `compile` says how long
  this run spent compiling.
  """
  if stop_after not in STAGES:
    raise ValueError(f"stop_after must be one of {STAGES}, got "
                     f"{stop_after!r}")
  files.enable_compile_cache(config.get("compile_cache") or None)
  with CompileStats() as compile_stats:
    return _run_stages(config, workdir, make_dataset, stop_after,
                       make_heldout, compile_stats)


def _run_stages(config, workdir, make_dataset, stop_after, make_heldout,
                compile_stats: CompileStats) -> dict[str, Any]:
  # pylint: disable-next=import-outside-toplevel
  from p2v_jax.eval import closed_loop
  if (config.eval.get("closed_loop_episodes", 0)
      and config.get("family", "navigation") != "navigation"):
    raise ValueError(
        f"eval.closed_loop_episodes={config.eval.closed_loop_episodes}: "
        f"closed-loop-v1 executes plans in the navigation simulator, and "
        f"family {config.family!r} has none (set it to 0)")
  if (config.eval.get("closed_loop_episodes", 0)
      and config.plan2vec.get("input") == "pixels"):
    raise ValueError(
        f"eval.closed_loop_episodes={config.eval.closed_loop_episodes}: the "
        f"closed-loop agent observes the local metric's conv features, and "
        f"plan2vec.input='pixels' gives Phi the frames (set it to 0)")
  os.makedirs(workdir, exist_ok=True)
  # a run may resume (or be re-evaluated) with other closed-loop settings:
  # they change nothing trained (results.json records the config used)
  write_config(config, workdir, check_only=True, ignore=closed_loop.TEST_TIME)
  writer = MetricWriter(os.path.join(workdir, "metrics.jsonl"))
  timings = {}
  resident = {}  # stage -> bytes of memory-mapped frames this process read
  frames_file = []

  def timed(name, fn):
    distributed.barrier(name)  # every process sees the same files
    start = time.perf_counter()
    out = fn()
    timings[name] = round(time.perf_counter() - start, 3)
    log(f"[{name}] done in {timings[name]:.1f}s")
    if frames_file:
      resident[name] = files.mapped_bytes(frames_file[0])
    return out

  ds = timed("data", lambda: load_dataset(config, workdir, make_dataset))
  if isinstance(ds.obs, np.memmap):
    frames_file.append(ds.obs.filename)
    resident["data"] = files.mapped_bytes(ds.obs.filename)
  write_config(config, workdir,  # after the data loaded: bad input leaves none
               ignore=closed_loop.TEST_TIME)
  train_ds = without_ground_truth(ds)
  log(f"[data] {ds.num_frames} frames, "
      f"{len(np.unique(ds.traj_id))} trajectories")
  partial = {"timings_s": timings}
  if stop_after == "data":
    return partial
  mesh = mesh_lib.data_mesh(config.get("devices", 0))
  if mesh.devices.size == 1:
    mesh = None  # one device: exactly the single-device path
  metric, lm_params, accuracy = timed(
      "local_metric", lambda: train_local_metric(config, train_ds, workdir,
                                                 writer, mesh))
  log(f"[local_metric] held-out accuracy {accuracy}")
  partial["local_metric"] = accuracy
  if stop_after == "local_metric":
    return partial
  graph, search_seconds = timed(
      "graph", lambda: build_graph(config, metric, lm_params, train_ds,
                                   workdir, mesh))
  graph_stats = graph_lib.summary(graph, train_ds.traj_id)
  graph_stats["search_seconds"] = search_seconds
  log(f"[graph] {graph_stats}")
  partial["graph"] = graph_stats
  if stop_after == "graph":
    return partial
  inputs = models.phi_inputs(config, metric, lm_params, train_ds.obs)
  net, params = timed(
      "plan2vec", lambda: train_plan2vec(config, inputs, graph, workdir,
                                         writer, mesh))
  if stop_after == "plan2vec":
    return partial
  baselines = timed("baselines", lambda: registry.fit_all(
      config.eval.baselines, config=config, dataset=ds,
      train_dataset=train_ds, metric=metric, lm_params=lm_params,
      workdir=workdir, mesh=mesh))
  results = timed("eval", lambda: evaluation.evaluate_run(
      config, ds, graph, net, params, inputs, workdir, baselines))
  if config.eval.heldout:
    if make_heldout is None:
      raise ValueError("eval.heldout needs a make_heldout dataset factory")
    heldout = load_heldout(config, workdir, make_heldout)
    default = config.eval.get("planner", "greedy")
    names = list(dict.fromkeys([default, *results["planners"]]))
    rates = timed("eval_heldout", lambda: evaluation.evaluate_heldout_planners(
        config, heldout, metric, lm_params, net, params, graph, ds, inputs,
        names))
    results["heldout_success_rate"] = rates[default]
    for name, scores in results["planners"].items():
      scores["heldout_success_rate"] = rates[name]
  if config.eval.get("closed_loop_episodes", 0):
    results["closed_loop"] = timed("eval_closed_loop", lambda: closed_loop
                                   .evaluate(config, ds, metric, lm_params,
                                             net, params, inputs, graph,
                                             workdir, writer))
    log(f"[closed_loop] {results['closed_loop']}")
  results.update(files.provenance(config))  # commit, dirty, config, versions
  results["dataset_sha256"] = files.npz_content_sha256(
      config.data_path or os.path.join(workdir, "dataset.npz"))
  results.update(mesh_lib.describe(mesh))  # devices, processes
  if frames_file:  # memory-mapped frames: how much of them each process read
    stages = list(resident)
    results["frames_read"] = {
        "frames_bytes": int(ds.obs.nbytes), "after_stage": stages,
        "bytes_by_process": distributed.gather_from_processes(
            np.asarray([resident[k] for k in stages], np.int64)).tolist()}
  results["mesh_groups"] = config.get("mesh_groups", 0)
  results.update(graph=graph_stats, local_metric=accuracy,
                 compile=compile_stats.summary(),
                 timings_s=dict(timings, total=round(sum(timings.values()),
                                                      3)))
  files.write_text(os.path.join(workdir, "results.json"),
                    json.dumps(results, indent=2, sort_keys=True))
  if config.figures:
    # matplotlib only when figures are asked for
    # pylint: disable-next=import-outside-toplevel
    from p2v_jax.plots import run_figures
    run_figures.write_figures(config, ds, graph, metric, lm_params, workdir)
  return results


@dataclasses.dataclass(frozen=True)
class TrainedRun:
  """What a finished run left in its workdir, restored (see load_trained)."""

  dataset: TrajectoryDataset
  metric: lm_lib.LocalMetric
  lm_params: Any
  graph: graph_lib.Graph
  net: Any
  params: Any
  inputs: np.ndarray  # [N, F] what Phi reads for every node


def load_trained(config: ml_collections.ConfigDict,
                 workdir: str, ignore: tuple[str, ...] = ()) -> TrainedRun:
  """Restores the local metric, graph and Phi of a finished run.

  The workdir must hold a finished run of this config (results.json
  present; keys in `ignore` may differ, see `write_config`); nothing is
  retrained: each stage restores its last checkpoint.
  """
  if not os.path.exists(os.path.join(workdir, "results.json")):
    raise ValueError(f"{workdir}: no finished run (results.json missing)")
  write_config(config, workdir, check_only=True, ignore=ignore)
  writer = MetricWriter(os.path.join(workdir, "metrics.jsonl"),
                        enabled=False)
  ds = load_dataset(config, workdir, None)
  train_ds = without_ground_truth(ds)
  metric, lm_params, _ = train_local_metric(config, train_ds, workdir,
                                            writer)
  graph, _ = build_graph(config, metric, lm_params, train_ds, workdir)
  inputs = models.phi_inputs(config, metric, lm_params, train_ds.obs)
  net, params = train_plan2vec(config, inputs, graph, workdir, writer)
  return TrainedRun(ds, metric, lm_params, graph, net, params, inputs)
