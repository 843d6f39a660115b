"""`clean-v1` evaluation of a trained run, its baselines, and its figures.

This is the only part of the pipeline that reads `pos` (ground truth): to
score episodes, for the oracle baseline (labelled as such) and for plots.
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from p2v_jax.eval import metrics as eval_metrics
from p2v_jax import graph as graph_lib
from p2v_jax import files
from p2v_jax import graph_search
from p2v_jax import models
from p2v_jax import neighbors as nbr_lib
from p2v_jax import plan2vec as p2v_lib
from p2v_jax import planning
from p2v_jax.data.dataset import TrajectoryDataset
from p2v_jax.local_metric import LocalMetric, score_pairs


@dataclasses.dataclass(frozen=True)
class LocalMetricGoalCost:
  """SPTM 1-step: the local-metric score f(n, g) as the goal cost."""

  metric: LocalMetric

  def __call__(self, cand, goals, aux):
    params, query_features, key_features = aux
    query = jax.tree_util.tree_map(lambda f: f[cand], query_features)
    key = jax.tree_util.tree_map(lambda f: f[goals][:, None], key_features)
    return self.metric.combine(params, query, key)


def position_cost(cand, goals, pos):
  """Oracle: true straight-line distance (context only; uses ground truth).
  For segments [N, S, 2], the mean distance over segments."""
  d = jnp.linalg.norm(pos[cand] - pos[goals][:, None], axis=-1)
  return d.mean(-1) if pos.ndim == 3 else d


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


def evaluate_run(config, ds: TrajectoryDataset, graph: graph_lib.Graph,
                 metric: LocalMetric, lm_params, net, params,
                 inputs: np.ndarray, workdir: str) -> dict[str, Any]:
  """Scores Plan2Vec and the baselines on the same graph and test pairs.

  `inputs` [N, F] is what Phi reads (models.phi_inputs of every node).
  """
  c = config.eval
  truth = ground_truth(ds)
  radius = success_radius(c, ds, truth)
  embedding = np.asarray(
      p2v_lib.embed_nodes(net, params, jnp.asarray(inputs)), np.float32)
  files.save_npy(os.path.join(workdir, "embedding.npy"), embedding)
  pairs = evaluation_pairs(c, ds, truth, radius)
  starts, goals = jnp.asarray(pairs[:, 0]), jnp.asarray(pairs[:, 1])
  optimal = planning.fewest_hops_to_goal(graph, pairs[:, 0], pairs[:, 1],
                                         truth, radius)

  def run(goal_cost, aux):
    paths = np.asarray(planning.greedy_walks(
        graph, aux, starts, goals, goal_cost=goal_cost, horizon=c.horizon))
    return planning.evaluate(paths, pairs, truth, optimal,
                             radius), paths

  main, paths = run(planning.embedding_cost, jnp.asarray(embedding))
  main.update(beyond_success(config, ds, graph, embedding, pairs, paths,
                             optimal, radius))
  main["success_radius"] = radius
  extra = {}
  baselines, by_length = {}, {}

  def record(name, walked):
    ok, _ = planning.score_walks(walked, pairs[:, 1], truth,
                                 radius)
    baselines[name] = float(ok.mean())
    by_length[name] = eval_metrics.success_by_plan_length(ok, optimal)

  for name in c.baselines:
    if name == "sptm_1step":
      features = nbr_lib.encode_all(metric, lm_params, ds.obs)
      record(name, run(LocalMetricGoalCost(metric), (lm_params, *features))[1])
    elif name == "random":
      # every learned part untrained: for images, the conv encoder too
      rmetric, rlm_params = models.build_local_metric(config, ds.obs,
                                                      config.seed + 1000)
      rinputs = models.phi_inputs(config, rmetric, rlm_params, ds.obs)
      rnet, rparams = models.build_embedding(config, rinputs,
                                             config.seed + 1000)
      remb = p2v_lib.embed_nodes(rnet, rparams, jnp.asarray(rinputs))
      record(name, run(planning.embedding_cost, remb)[1])
    elif name == "oracle":
      record(name, run(position_cost, jnp.asarray(truth))[1])
    elif name in ("dijkstra", "sptm_full"):
      reached = optimal <= c.horizon
      baselines[name] = float(np.mean(reached))
      by_length[name] = eval_metrics.success_by_plan_length(reached, optimal)
    elif name == "vae":
      vae_emb, vae_info = vae_embedding(config, ds, workdir)
      record(name, run(planning.embedding_cost, jnp.asarray(vae_emb))[1])
      extra["vae"] = vae_info
    else:
      raise ValueError(f"unknown baseline {name!r}")
  files.save_npy(os.path.join(workdir, "eval_paths.npy"), paths[:20])
  return {
      "domain": config.layout, "obs": config.obs, "method": "plan2vec",
      "protocol": "clean-v1", "seed": config.seed, **main,
      "baselines": baselines, "baselines_by_plan_length": by_length,
      **extra,
      "baseline_notes": {
          "vae": "greedy on L2 in a VAE's latent space (encoder mean), "
                 "trained on the same observations",
          "oracle": "greedy on true distance: uses ground truth, context only",
          "dijkstra": "full search (fewest hops) on the same learned graph, "
                      "success within the horizon",
          "sptm_1step": "greedy on the local metric score f(n, g)",
          "sptm_full": "Dijkstra on the same learned graph (full search; its "
                       "cost is expanded_per_query.sptm_full)",
          "random": "Phi with untrained weights, same architecture"},
  }


def vae_embedding(config, ds: TrajectoryDataset,
                  workdir: str) -> tuple[np.ndarray, dict[str, Any]]:
  """The VAE baseline's latent means of every node, trained on `obs` only.

  Cached in workdir (vae_embedding.npy, vae.json) so a resumed evaluation
  does not retrain; also writes figures/vae_samples.png (reconstructions
  and prior samples) for images.
  """
  from p2v_jax.baselines import vae as vae_lib  # pylint: disable=import-outside-toplevel
  emb_path = os.path.join(workdir, "vae_embedding.npy")
  info_path = os.path.join(workdir, "vae.json")
  if os.path.exists(emb_path) and os.path.exists(info_path):
    with open(info_path) as f:
      return np.load(emb_path), json.load(f)
  c = config.eval
  result = vae_lib.train_vae(ds.obs, latent=c.vae_latent,
                             steps=c.vae_steps or None, seed=config.seed)
  emb = vae_lib.encode_all(result, ds.obs)
  info = {"latent": c.vae_latent, "steps": result.steps,
          "train_seconds": round(result.train_time_s, 1),
          "heldout": result.metrics, "heldout_at_init": result.init_metrics}
  if ds.is_image and config.figures:
    from p2v_jax.plots import figures as viz  # pylint: disable=import-outside-toplevel
    rng = np.random.default_rng(0)
    frames = ds.obs[rng.choice(ds.num_frames, 8, replace=False)]
    viz.plot_vae_samples(os.path.join(workdir, "figures", "vae_samples.png"),
                         frames, vae_lib.reconstructions(result, frames),
                         vae_lib.samples(result, 8, seed=config.seed))
  files.save_npy(emb_path, emb)
  files.write_json(info_path, info)
  return emb, info


def beyond_success(config, ds: TrajectoryDataset, graph: graph_lib.Graph,
                   embedding: np.ndarray, pairs: np.ndarray,
                   paths: np.ndarray, optimal: np.ndarray,
                   radius: float) -> dict[str, Any]:
  """SPL, success against plan length, the rank correlation of
  ||Phi(x) - Phi(g)|| with the true shortest-path length, and the planning
  cost of greedy vs full search (SPTM full = Dijkstra) on a few test pairs."""
  c = config.eval
  truth = ground_truth(ds)
  success, hops = planning.score_walks(paths, pairs[:, 1], truth,
                                       radius)
  out = {"spl": eval_metrics.spl(success, hops, optimal),
         "success_by_plan_length": eval_metrics.success_by_plan_length(
             success, optimal)}
  if c.true_path_radius > 0:
    sources = pairs[:c.rank_sources, 0]
    true = eval_metrics.true_path_lengths(ds.pos, sources,
                                          c.true_path_radius)
    learned = np.linalg.norm(embedding[sources][:, None] - embedding[None],
                             axis=-1)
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


def heldout_goal_cost(cand, goal_ids, aux):
  """||Phi(n) - Phi(goal frame)|| where goals are frames, not nodes."""
  node_emb, goal_emb = aux
  return p2v_lib.safe_norm(node_emb[cand] - goal_emb[goal_ids][:, None])


def evaluate_heldout(config, heldout: TrajectoryDataset, metric: LocalMetric,
                     lm_params, net, params, graph: graph_lib.Graph,
                     ds: TrajectoryDataset, inputs: np.ndarray) -> float:
  """`clean-v1-heldout`: start and goal frames never seen in training.

  The agent places the start frame on the graph at the node its local
  metric scores closest (no ground truth), embeds the goal frame with Phi,
  and walks greedily; success is the true distance from its node to the
  goal frame's position.
  """
  c = config.eval
  rng = np.random.default_rng(c.seed + 1)
  pairs = rng.integers(0, heldout.num_frames, (c.episodes, 2))
  start_frames = heldout.obs[pairs[:, 0]]
  start_nodes, _ = nbr_lib.nearest_nodes(metric, lm_params, start_frames,
                                         ds.obs)
  node_emb = p2v_lib.embed_nodes(net, params, jnp.asarray(inputs))
  goal_inputs = models.phi_inputs(config, metric, lm_params,
                                  heldout.obs[pairs[:, 1]])
  goal_emb = p2v_lib.embed_nodes(net, params, jnp.asarray(goal_inputs))
  paths = np.asarray(planning.greedy_walks(
      graph, (node_emb, goal_emb), jnp.asarray(start_nodes),
      jnp.arange(c.episodes), goal_cost=heldout_goal_cost,
      horizon=c.horizon))
  dist = np.linalg.norm(ds.pos[paths] - heldout.pos[pairs[:, 1]][:, None],
                        axis=-1)
  return float(np.mean((dist < c.success_radius).any(axis=1)))


def write_sequence_figures(config, ds: TrajectoryDataset,
                           graph: graph_lib.Graph, metric: LocalMetric,
                           lm_params, workdir: str) -> None:
  """Rope / StreetLearn figures: neighbours per node split into same- and
  other-trajectory neighbours (paper Fig. 8) and a visual plan strip with
  trajectory / step above and the local-metric score of each step below
  (Fig. 9)."""
  from p2v_jax.plots import figures as viz  # pylint: disable=import-outside-toplevel
  out = os.path.join(workdir, "figures")
  idx, mask = jax.device_get((graph.idx, graph.mask))
  same = (ds.traj_id[idx] == ds.traj_id[:, None]) & mask
  viz.plot_neighbor_histogram(os.path.join(out, "neighbors_per_node.png"),
                              same.sum(1), (mask & ~same).sum(1),
                              threshold=config.graph.radius)
  paths = np.load(os.path.join(workdir, "eval_paths.npy"))
  truth = ground_truth(ds)
  pairs = evaluation_pairs(config.eval, ds, truth,
                           success_radius(config.eval, ds, truth))
  ok, hops = planning.score_walks(paths, pairs[:len(paths), 1], truth,
                                  success_radius(config.eval, ds, truth))
  pick = int(np.argmax(ok)) if ok.any() else 0
  walk = paths[pick][:hops[pick] + 1] if ok[pick] else paths[pick]
  walk = walk[np.concatenate([[True], walk[1:] != walk[:-1]])][:12]
  goal = int(pairs[pick, 1])
  frames = np.concatenate([walk, [goal]])
  scores = score_pairs(metric, lm_params, ds.obs, walk[:-1].astype(np.int32),
                       walk[1:].astype(np.int32)) if len(walk) > 1 else []
  below = [f"f={s:.2f}" for s in np.asarray(scores)] + ["", "goal"]
  above = [f"traj {ds.traj_id[i]} / t {ds.t[i]}" for i in frames]
  viz.plot_plan_strip(os.path.join(out, "plan_strip.png"), ds.obs[frames],
                      above, below[:len(frames)],
                      title=("reached" if ok[pick] else "not reached") +
                      f" in {len(walk) - 1} hops")


def write_figures(config, ds: TrajectoryDataset, graph: graph_lib.Graph,
                  metric: LocalMetric, lm_params, workdir: str) -> None:
  """Paper figures 3a, 3c, 4, 5 and sample plans into workdir/figures/."""
  from p2v_jax.plots import figures as viz  # matplotlib only when figures are asked for

  if config.domain != "navigation":
    write_sequence_figures(config, ds, graph, metric, lm_params, workdir)
    if config.domain == "rope":
      return
  out = os.path.join(workdir, "figures")
  walls = np.asarray(ds.meta.get("walls", np.zeros((0, 2, 2))), np.float64)
  if walls.size == 0:
    walls = np.zeros((0, 2, 2))
  rng = np.random.default_rng(0)
  n = ds.num_frames
  nxt = ds.next_index()
  has = np.nonzero(nxt >= 0)[0]
  near_a = rng.choice(has, min(3000, len(has)))
  rand_a, rand_b = rng.integers(0, n, (2, 3000))
  first = np.concatenate([near_a, rand_a]).astype(np.int32)
  second = np.concatenate([nxt[near_a], rand_b]).astype(np.int32)
  scores = score_pairs(metric, lm_params, ds.obs, first, second)
  true_dist = np.linalg.norm(ds.pos[first] - ds.pos[second], axis=1)
  viz.plot_local_metric_vs_distance(
      os.path.join(out, "local_metric_vs_distance.png"), true_dist, scores,
      threshold=config.graph.radius)
  src, dst, _ = graph_lib.edge_list(graph)
  viz.plot_graph(os.path.join(out, "graph.png"), ds.pos, src, dst,
                 ds.traj_id[src] != ds.traj_id[dst], walls=walls)
  embedding = np.load(os.path.join(workdir, "embedding.npy"))
  goal = int(planning.test_pairs(n, 1, config.eval.seed)[0, 1])
  value = np.linalg.norm(embedding - embedding[goal], axis=1)
  viz.plot_value_map(os.path.join(out, "value_map.png"), ds.pos, value,
                     ds.pos[goal], walls=walls,
                     title="learned cost-to-go ||Phi(x) - Phi(g)||")
  viz.plot_embedding(os.path.join(out, "embedding.png"), embedding, ds.pos,
                     walls=walls)
  paths = np.load(os.path.join(workdir, "eval_paths.npy"))[:8]
  goals = planning.test_pairs(n, config.eval.episodes,
                              config.eval.seed)[:len(paths), 1]
  success, hops = planning.score_walks(paths, goals, ds.pos,
                                       config.eval.success_radius)
  trimmed = [p[:h + 1] if ok else p for p, ok, h in zip(paths, success, hops)]
  viz.plot_plans(os.path.join(out, "plans.png"), ds.pos, trimmed, goals,
                 success, walls=walls)
  if ds.is_image:
    idx, cost, mask = jax.device_get((graph.idx, graph.cost, graph.mask))
    queries = rng.choice(n, 5, replace=False)
    order = np.argsort(np.where(mask[queries], cost[queries], np.inf), 1)
    nbrs = np.take_along_axis(np.where(mask[queries], idx[queries], -1),
                              order, 1)[:, :6]
    nbr_cost = np.take_along_axis(cost[queries], order, 1)[:, :6]
    viz.plot_frame_neighbors(
        os.path.join(out, "frame_neighbors.png"), ds.obs, queries, nbrs,
        nbr_cost, [f"traj {ds.traj_id[q]} / t {ds.t[q]}" for q in queries])
