"""The executed columns of `experiments.beyond`: OGBench PointMaze.

On these columns a planner is scored by what the agent does in OGBench's
simulator (its 5 evaluation tasks x `eval.episodes_per_task` episodes, its
noise, success rule and step limit; p2v_jax/ogbench_pipeline.py), not by
a path on the learned graph. Per column and seed the shared stages (data,
local metric, cover, graph and the inverse-dynamics controller, which
never reads Phi) run once in WORKDIR/<column>/seed<k>/base; every (head,
objective) trains its own Phi in WORKDIR/<column>/seed<k>/<head>-<objective>
from a copy of them, and each planner drives the agent there:

  greedy, lookahead, subgoal  agent.mode "greedy": each hop chosen by
                              p2v_jax/planners.py's rule on Phi's distance;
  astar                       agent.mode "plan": the least-cost path on the
                              learned graph, replanned as the agent moves
                              (Dijkstra's paths, which A* returns with a
                              consistent heuristic).

Feasible-only success: every step of an executed episode is a physics step
of the simulator (walls and teleporters included), so no success rests on
an infeasible hop and feasible-only success equals success (feasible hop
fraction 1). Path ratio is not defined here (JSON null): there is no
ground-truth shortest path in simulator steps to divide by; the runs'
results.json keep each planner's mean episode steps instead.
"""

from __future__ import annotations

import os
from typing import Any

import ml_collections
import numpy as np

from p2v_jax import files
from p2v_jax import heads
from p2v_jax import ogbench_pipeline

# what the agent does for each planner of the table
PLANNER_SETTINGS = {
    "greedy": dict(mode="greedy", planner="greedy"),
    "lookahead": dict(mode="greedy", planner="lookahead"),
    "subgoal": dict(mode="greedy", planner="subgoal"),
    "astar": dict(mode="plan", planner="greedy"),
}
SHARED_FILES = ("graph.npz", "graph_nodes.npy", "keypoints.npz")
SHARED_CHECKPOINTS = ("local_metric", "controller")
SHARED_STAGES = ("data", "local_metric", "coverage", "graph", "controller")


def column_config(config: ml_collections.ConfigDict
                  ) -> ml_collections.ConfigDict:
  """What every executed beyond run shares: no validation goals (the
  tasks are the table), no figures."""
  config.quiet, config.figures = True, False
  config.eval.validation_episodes = 0
  return config


def base_run(config, base: str, log) -> dict[str, float]:
  """The shared stages of one column and seed; their timings, kept in
  base/timings.json from the first time they ran."""
  def run():
    timings = {}
    ogbench_pipeline.ensure_dataset(config)
    ogbench_pipeline.train(config, base, timings, shared_only=True)
    timings = {k: timings[k] for k in SHARED_STAGES}
    log(f"  base {base}: {timings}")
    return timings
  return files.reuse_or_run(os.path.join(base, "timings.json"), run)


def _share(base: str, run_dir: str) -> None:
  """Copies (hard-links where it can) the base's graph, cover and
  checkpoints into a new run folder, so the pipeline restores them."""
  files.share_files(base, run_dir, SHARED_FILES, tuple(
      os.path.join("checkpoints", name) for name in SHARED_CHECKPOINTS))


def planner_config(config, planner: str) -> ml_collections.ConfigDict:
  """`config` with the agent set to drive by `planner`."""
  if planner not in PLANNER_SETTINGS:
    raise ValueError(f"planner must be one of {sorted(PLANNER_SETTINGS)}, "
                     f"got {planner!r}")
  test = ml_collections.ConfigDict(config.to_dict())
  for key, value in PLANNER_SETTINGS[planner].items():
    test.agent[key] = value
  return test


def run_combination(config, base: str, run_dir: str,
                    planners: tuple[str, ...]) -> dict[str, Any]:
  """One Phi (config.plan2vec's head and objective) on the base's graph,
  every planner executed on OGBench's tasks; RUN_DIR/results.json with
  the keys `beyond.rows_of` reads ("config", "planners", "head",
  "timings_s"), and `dataset` (path, sha256: `files.npz_content_sha256`,
  as the OGBench pipeline's results.json)."""
  unknown = [p for p in planners if p not in PLANNER_SETTINGS]
  if unknown:
    raise ValueError(f"planners {unknown}: the executed columns know "
                     f"{sorted(PLANNER_SETTINGS)}")
  _share(base, run_dir)

  def run():
    timings = {}
    trained = ogbench_pipeline.train(config, run_dir, timings)
    scores = {}
    for planner in planners:
      spent = {}
      out = ogbench_pipeline.evaluate(planner_config(config, planner),
                                      trained, spent)
      scores[planner] = dict(
          success_rate=out["success_rate"],
          feasible_success_rate=out["success_rate"],
          feasible_hop_fraction=1.0, path_ratio=None,
          seconds=spent["eval"], per_task=out["per_task"],
          success_ci95=out["success_ci95"], mean_steps=out["mean_steps"],
          planner_fraction=out["planner_fraction"])
    agent = trained.agent
    diagnostics = heads.diagnostics(agent.distance,
                                    np.asarray(agent.node_emb),
                                    seed=config.seed)
    path = ogbench_pipeline.dataset_path(config)
    return dict(files.provenance(config), planners=scores,
                dataset=dict(path=os.path.abspath(path),
                             sha256=files.npz_content_sha256(path)),
                head=dict(name=config.plan2vec.head, **diagnostics),
                timings_s=timings, nodes=trained.nodes,
                graph=trained.graph_stats)
  return files.reuse_or_run(os.path.join(run_dir, "results.json"), run)
