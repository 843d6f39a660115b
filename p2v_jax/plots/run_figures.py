"""The figures of one finished run, into workdir/figures/ (the pipeline
imports this module, and with it matplotlib, only when figures are asked
for)."""

from __future__ import annotations

import os

import jax
import numpy as np

from p2v_jax import graph as graph_lib
from p2v_jax import planning
from p2v_jax.data.dataset import TrajectoryDataset
from p2v_jax.eval import clean_v1
from p2v_jax.local_metric import LocalMetric, score_pairs
from p2v_jax.plots import figures as viz


def write_sequence_figures(config, ds: TrajectoryDataset,
                           graph: graph_lib.Graph, metric: LocalMetric,
                           lm_params, workdir: str) -> None:
  """Rope / StreetLearn figures: neighbours per node split into same- and
  other-trajectory neighbours (paper Fig. 8) and a visual plan strip with
  trajectory / step above and the local-metric score of each step below
  (Fig. 9)."""
  out = os.path.join(workdir, "figures")
  idx, mask = jax.device_get((graph.idx, graph.mask))
  same = (ds.traj_id[idx] == ds.traj_id[:, None]) & mask
  viz.plot_neighbor_histogram(os.path.join(out, "neighbors_per_node.png"),
                              same.sum(1), (mask & ~same).sum(1),
                              threshold=config.graph.radius)
  paths = np.load(os.path.join(workdir, "eval_paths.npy"))
  truth, radius, pairs = clean_v1.scoring_setup(config.eval, ds)
  ok, hops = planning.score_walks(paths, pairs[:len(paths), 1], truth,
                                  radius)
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
  if config.family != "navigation":
    write_sequence_figures(config, ds, graph, metric, lm_params, workdir)
    if config.family == "rope":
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
  truth, radius, pairs = clean_v1.scoring_setup(config.eval, ds)
  goals = pairs[:len(paths), 1]
  success, hops = planning.score_walks(paths, goals, truth, radius)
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
