"""`clean-v1` evaluation of a trained run and of its fitted baselines.

Evaluation only scores: the baselines arrive fitted (baselines/registry.py)
and the figures are drawn by plots/run_figures.py. This is the only part of
the pipeline that reads `pos` (ground truth): to score episodes, and (with
figures and the oracle baseline, labelled as such) for context, and
(eval/feasibility.py) the layout's walls, rope segments or street graph to
check that each hop of Plan2Vec's walks could be taken.
"""

from __future__ import annotations

from collections.abc import Sequence
import os
import time
from typing import Any

import jax.numpy as jnp
import numpy as np

from p2v_jax.eval import feasibility
from p2v_jax.eval import metrics as eval_metrics
from p2v_jax import graph as graph_lib
from p2v_jax import files
from p2v_jax import graph_search
from p2v_jax import heads
from p2v_jax import models
from p2v_jax import neighbors as nbr_lib
from p2v_jax import plan2vec as p2v_lib
from p2v_jax import planners
from p2v_jax import planning
from p2v_jax.baselines.base import Fitted
from p2v_jax.data.dataset import TrajectoryDataset
from p2v_jax.local_metric import LocalMetric


def success_radius(eval_config, ds: TrajectoryDataset,
                   truth: np.ndarray) -> float:
  """The radius of the goal region, by `eval.success_rule`:

  - "radius": `success_radius` (navigation: 0.04 in arena units);
  - "step_quantile": the `success_quantile` of the ground-truth distance
    between consecutive frames, "within about one step of the goal", for
    domains (rope) with no natural unit of distance;
  - "node_spacing": `success_spacings` x the dataset's meta["node_spacing"]
    (StreetLearn: the goal's panorama and its neighbours).
  """
  rule = eval_config.success_rule
  if rule == "radius":
    return float(eval_config.success_radius)
  if rule == "step_quantile":
    nxt = ds.next_index()
    has = nxt >= 0
    step = planning.truth_distance(truth[has], truth[nxt[has]],
                                   truth.ndim == 3)
    return float(np.quantile(step, eval_config.success_quantile))
  if rule == "node_spacing":
    if "node_spacing" not in ds.meta:
      raise ValueError("eval.success_rule='node_spacing' needs "
                       "meta['node_spacing'] in the dataset")
    return float(eval_config.success_spacings * ds.meta["node_spacing"])
  raise ValueError(f"unknown eval.success_rule {rule!r}")


def evaluation_pairs(eval_config, ds: TrajectoryDataset, truth: np.ndarray,
                     radius: float) -> np.ndarray:
  """int32 [episodes, 2] (start, goal) test pairs: uniform (`clean-v1`), or
  with `max_goal_steps > 0` goals drawn uniformly among the nodes at most
  that many true steps from the start and outside its goal region (Table 2:
  steps of node spacing along the ground-truth graph; evaluation only)."""
  c = eval_config
  if c.max_goal_steps <= 0:
    return planning.test_pairs(ds.num_frames, c.episodes, c.seed)
  spacing = float(ds.meta["node_spacing"])
  rng = np.random.default_rng(c.seed)
  starts = rng.integers(0, ds.num_frames, c.episodes)
  steps = eval_metrics.true_path_lengths(truth, starts,
                                         1.5 * spacing) / spacing
  pairs = np.empty((c.episodes, 2), np.int32)
  for i, (start, row) in enumerate(zip(starts, steps)):
    far = planning.truth_distance(truth, truth[start], False) >= radius
    choice = np.nonzero((row <= c.max_goal_steps) & far)[0]
    if len(choice) == 0:
      raise ValueError(f"no goal within {c.max_goal_steps} steps of node "
                       f"{start}")
    pairs[i] = start, rng.choice(choice)
  return pairs


def ground_truth(ds: TrajectoryDataset) -> np.ndarray:
  """What success is scored on: rope segments [N, S, 2] where the dataset
  has them, else positions [N, 2]."""
  if ds.segments is not None:
    return ds.segments
  if ds.pos is None:
    raise ValueError("clean-v1 evaluation needs ground truth ('pos' or "
                     "'segments') in the dataset (used for scoring only)")
  return ds.pos


def scoring_setup(eval_config, ds: TrajectoryDataset
                  ) -> tuple[np.ndarray, float, np.ndarray]:
  """What every planner is scored on: (ground truth [N, 2] or [N, S, 2],
  success radius, int32 [episodes, 2] test pairs)."""
  truth = ground_truth(ds)
  radius = success_radius(eval_config, ds, truth)
  return truth, radius, evaluation_pairs(eval_config, ds, truth, radius)


def evaluate_run(config, ds: TrajectoryDataset, graph: graph_lib.Graph,
                 net, params, inputs: np.ndarray, workdir: str,
                 baselines: dict[str, Fitted]) -> dict[str, Any]:
  """Scores Plan2Vec and the fitted baselines on the same graph and pairs.

  Writes embedding.npy (Phi of every node) and eval_paths.npy (Plan2Vec's
  first 20 walks) into `workdir`.

  Args:
    inputs: [N, F] what Phi reads (models.phi_inputs of every node).
    baselines: name -> Fitted, from baselines.registry.fit_all.

  Returns:
    results.json's evaluation entries; `baselines` holds each baseline's
    success rate under its name; feasible_hop_fraction and
    feasible_success_rate check Plan2Vec's hops by ground truth
    (walk_feasibility).
  """
  c = config.eval
  truth, radius, pairs = scoring_setup(c, ds)
  embedding = np.asarray(p2v_lib.embed_every_node(net, params, inputs),
                         np.float32)
  files.save_npy(os.path.join(workdir, "embedding.npy"), embedding)
  starts, goals = jnp.asarray(pairs[:, 0]), jnp.asarray(pairs[:, 1])
  optimal = planning.fewest_hops_to_goal(graph, pairs[:, 0], pairs[:, 1],
                                         truth, radius)

  def walk(goal_cost, aux):
    return np.asarray(planning.greedy_walks(
        graph, aux, starts, goals, goal_cost=goal_cost, horizon=c.horizon))

  def scored(planner):
    start = time.perf_counter()
    paths = plan_walks(config, planner, graph, embedding, pairs)
    seconds = time.perf_counter() - start
    out = planning.evaluate(paths, pairs, truth, optimal, radius)
    out.update(walk_feasibility(config, ds, paths, pairs, truth, radius))
    return paths, dict(out, seconds=round(seconds, 3))

  paths, main = scored(c.get("planner", "greedy"))
  main.update(beyond_success(config, ds, truth, graph, embedding, pairs,
                             paths, optimal, radius))
  main["success_radius"] = radius
  main["planner"] = c.get("planner", "greedy")
  main["head"] = dict(name=config.plan2vec.get("head", "l2"),
                      **heads.diagnostics(heads.from_config(config.plan2vec),
                                          embedding, seed=c.seed))
  main["planners"] = {name: scored(name)[1]
                      for name in c.get("planners", ())}
  success, by_length, notes, extra = {}, {}, {}, {}
  for name, fitted in baselines.items():
    if fitted.full_search:
      ok = optimal <= c.horizon
    else:
      ok, _ = planning.score_walks(walk(fitted.goal_cost, fitted.aux),
                                   pairs[:, 1], truth, radius)
    success[name] = float(np.mean(ok))
    by_length[name] = eval_metrics.success_by_plan_length(ok, optimal)
    notes[name] = fitted.note
    extra.update(fitted.results)
  files.save_npy(os.path.join(workdir, "eval_paths.npy"), paths[:20])
  return {
      "domain": config.layout, "obs": config.obs, "method": "plan2vec",
      "protocol": "clean-v1", "seed": config.seed, **main,
      "baselines": success, "baselines_by_plan_length": by_length,
      **extra, "baseline_notes": notes,
  }


def plan_walks(config, planner: str, graph: graph_lib.Graph,
               node_emb: np.ndarray, pairs: np.ndarray | None = None, *,
               starts: np.ndarray | None = None,
               goal_emb: np.ndarray | None = None) -> np.ndarray:
  """`planner`'s walks with the run's head: int [episodes, horizon + 1],
  for test pairs [episodes, 2] of nodes, or from `starts` to goal frames
  embedded as `goal_emb` [episodes, d]."""
  c = config.eval
  if pairs is not None:
    starts, goals = pairs[:, 0], pairs[:, 1]
  else:
    goals = None
  return planners.plan_walks(
      planner, graph, node_emb, starts, goals,
      distance=heads.from_config(config.plan2vec), horizon=c.horizon,
      lookahead=c.get("lookahead", 2), goal_emb=goal_emb)


def hop_rule(config, ds: TrajectoryDataset) -> feasibility.HopRule:
  """The ground-truth hop rule of `config.family` (feasibility module
  docstring); raises ValueError where the dataset lacks what it needs."""
  family = config.get("family", "navigation")
  nxt = ds.next_index()
  if family == "navigation":
    if ds.pos is None or "walls" not in ds.meta:
      raise ValueError("hop feasibility for navigation needs 'pos' and the "
                       "layout's walls (meta['walls'], written by "
                       "data_gen.navigation) in the dataset")
    # pylint: disable-next=import-outside-toplevel
    from data_gen.layouts import AGENT_HALF
    return feasibility.navigation_rule(ds.pos, nxt, ds.meta["walls"],
                                       AGENT_HALF)
  if family == "rope":
    if ds.segments is None:
      raise ValueError("hop feasibility for rope needs 'segments' in the "
                       "dataset")
    return feasibility.rope_rule(ds.segments, nxt)
  if family == "streetlearn":
    if ds.pos is None or "node_spacing" not in ds.meta:
      raise ValueError("hop feasibility for streetlearn needs 'pos' and "
                       "meta['node_spacing'] in the dataset")
    return feasibility.streetlearn_rule(ds.pos, ds.meta["node_spacing"])
  raise ValueError(f"no ground-truth hop feasibility for family {family!r} "
                   "(navigation, rope or streetlearn)")


def walk_feasibility(config, ds: TrajectoryDataset, paths: np.ndarray,
                     pairs: np.ndarray, truth: np.ndarray,
                     radius: float) -> dict[str, float]:
  """feasible_hop_fraction and feasible_success_rate of walks `paths`
  (int [episodes, horizon + 1]) on test pairs `pairs` [episodes, 2]."""
  success, hops = planning.score_walks(paths, pairs[:, 1], truth, radius)
  feasible = feasibility.hop_feasibility(paths, hop_rule(config, ds))
  return feasibility.summarize(paths, feasible, success, hops)


def beyond_success(config, ds: TrajectoryDataset, truth: np.ndarray,
                   graph: graph_lib.Graph, embedding: np.ndarray,
                   pairs: np.ndarray, paths: np.ndarray,
                   optimal: np.ndarray, radius: float) -> dict[str, Any]:
  """SPL, success against plan length, the rank correlation of
  ||Phi(x) - Phi(g)|| with the true shortest-path length, and the planning
  cost of greedy vs full search (SPTM full = Dijkstra) on a few test pairs."""
  c = config.eval
  success, hops = planning.score_walks(paths, pairs[:, 1], truth,
                                       radius)
  out = {"spl": eval_metrics.spl(success, hops, optimal),
         "success_by_plan_length": eval_metrics.success_by_plan_length(
             success, optimal)}
  if c.true_path_radius > 0:
    sources = pairs[:c.rank_sources, 0]
    true = eval_metrics.true_path_lengths(ds.pos, sources,
                                          c.true_path_radius)
    learned = learned_distances(config, embedding, sources)
    out["rank_correlation"] = eval_metrics.rank_correlation(learned, true)
  csr = graph_search.Csr.from_graph(graph)
  cost = {"plan2vec_greedy": [], "astar_phi": [], "sptm_full": []}
  for start, goal in pairs[:c.cost_queries]:
    h = np.linalg.norm(embedding - embedding[goal], axis=1)
    region = planning.truth_distance(truth, truth[goal],
                                     truth.ndim == 3) < radius
    for name, res in (
        ("plan2vec_greedy", graph_search.greedy_descent(
            csr, start, region, h, c.horizon)),
        ("astar_phi", graph_search.astar(csr, start, region, h)),
        ("sptm_full", graph_search.astar(csr, start, region))):
      cost[name].append(res.expanded)
  out["expanded_per_query"] = {k: float(np.mean(v)) for k, v in cost.items()}
  return out


def learned_distances(config, embedding: np.ndarray, sources: np.ndarray
                      ) -> np.ndarray:
  """d(source, n) by the run's head for every node: float [S, N]."""
  if config.plan2vec.get("head", "l2") == "l2":
    return np.linalg.norm(embedding[sources][:, None] - embedding[None],
                          axis=-1)
  distance = heads.from_config(config.plan2vec)
  emb = jnp.asarray(embedding)
  return np.stack([np.asarray(heads.from_source(distance, emb[s], emb))
                   for s in sources])


def evaluate_heldout_planners(config, heldout: TrajectoryDataset,
                              metric: LocalMetric, lm_params, net, params,
                              graph: graph_lib.Graph, ds: TrajectoryDataset,
                              inputs: np.ndarray,
                              planners: Sequence[str]) -> dict[str, float]:
  """`clean-v1-heldout`: start and goal frames never seen in training.

  The agent places the start frame on the graph at the node its local
  metric scores closest (no ground truth), embeds the goal frame with Phi,
  and walks by each of `planners`; success is the true distance from its
  node to the goal frame's position. Returns {planner: success rate}, all
  on the same held-out pairs: the start nodes, Phi of every node and the
  goal embeddings are computed once for all planners.
  """
  c = config.eval
  rng = np.random.default_rng(c.seed + 1)
  pairs = rng.integers(0, heldout.num_frames, (c.episodes, 2))
  start_frames = heldout.obs[pairs[:, 0]]
  start_nodes, _ = nbr_lib.nearest_nodes(metric, lm_params, start_frames,
                                         ds.obs)
  node_emb = np.asarray(p2v_lib.embed_every_node(net, params, inputs))
  goal_inputs = models.phi_inputs(config, metric, lm_params,
                                  heldout.obs[pairs[:, 1]])
  goal_emb = np.asarray(
      p2v_lib.embed_nodes(net, params, jnp.asarray(goal_inputs)))
  rates = {}
  for name in planners:
    paths = plan_walks(config, name, graph, node_emb,
                       starts=np.asarray(start_nodes), goal_emb=goal_emb)
    dist = np.linalg.norm(ds.pos[paths] - heldout.pos[pairs[:, 1]][:, None],
                          axis=-1)
    rates[name] = float(np.mean((dist < c.success_radius).any(axis=1)))
  return rates
