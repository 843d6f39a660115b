"""Candidates + rerank for the channel-stacked image metric, checked
against exact all-pairs on a random subset of query rows. With
`once_per_pair` both sides use the order-canonical score f(min(i, j),
max(i, j)) (the stacked network is not symmetric), so recall measures the
candidate stage alone.

Scoring all N^2 pairs through a conv net that sees both frames is ~N^2 conv
passes; instead pixel-space nearest neighbours (one matrix product per
chunk) propose M candidates per node and only those N*M pairs go through
the stacked network. `recall` is the fraction of the edges exact all-pairs
finds (on `rows` random nodes) that the candidate stage also finds.
"""

from __future__ import annotations

import os
import time

import numpy as np

from p2v_jax import candidates
from p2v_jax import files
from p2v_jax import neighbors as nbr_lib
from p2v_jax import pipeline
from p2v_jax.data.dataset import TrajectoryDataset
from p2v_jax.local_metric import score_pairs
from p2v_jax.metric_writer import MetricWriter


def run(config, ds: TrajectoryDataset, workdir: str, rows: int,
        num_candidates: int, seed: int = 0, pool: int = 1,
        once_per_pair: bool = False) -> dict:
  """Trains the stacked metric (resumable in workdir), then measures."""
  os.makedirs(workdir, exist_ok=True)
  writer = MetricWriter(os.path.join(workdir, "metrics.jsonl"))
  train_ds = pipeline.without_ground_truth(ds)
  start = time.perf_counter()
  metric, params, accuracy = pipeline.train_local_metric(
      config, train_ds, workdir, writer)
  train_s = time.perf_counter() - start
  forced = nbr_lib.trajectory_neighbors(ds.prev_index(), ds.next_index())
  c = config.graph

  start = time.perf_counter()
  cand = nbr_lib.pixel_candidates(ds.obs, num_candidates, pool=pool)
  candidate_s = time.perf_counter() - start
  start = time.perf_counter()
  scores = nbr_lib.score_candidates(metric, params, ds.obs, cand,
                                    once_per_pair=once_per_pair)
  found = nbr_lib.rerank(cand, scores, forced, num_neighbors=c.num_neighbors,
                         radius=c.radius)
  rerank_s = time.perf_counter() - start

  rng = np.random.default_rng(seed)
  sample = np.sort(rng.choice(ds.num_frames, rows, replace=False))
  n = ds.num_frames
  start = time.perf_counter()
  all_nodes = np.tile(np.arange(n, dtype=np.int32), (rows, 1))
  first = np.repeat(sample, n).astype(np.int32)
  second = all_nodes.reshape(-1)
  if once_per_pair:  # the same order-canonical score f(min, max) as found
    first, second = np.minimum(first, second), np.maximum(first, second)
  exact_scores = score_pairs(metric, params, ds.obs, first,
                             second).reshape(rows, n)
  exact_scores[np.arange(rows), sample] = np.inf  # no self-edges
  exact = nbr_lib.rerank(all_nodes, exact_scores, forced[sample],
                         num_neighbors=c.num_neighbors, radius=c.radius)
  exact_s = time.perf_counter() - start
  recall = candidates.edge_recall(found["idx"][sample], found["valid"][sample],
                               exact["idx"], exact["valid"])
  return {"nodes": n, "num_candidates": num_candidates, "rows": rows,
          "pool": pool, "once_per_pair": once_per_pair,
          "scored_pairs": _unordered_pairs(cand) if once_per_pair
                          else cand.size,
          "recall": recall, "local_metric": accuracy,
          "train_s": train_s, "candidate_s": candidate_s,
          "rerank_s": rerank_s, "search_s": candidate_s + rerank_s,
          "exact_rows_s": exact_s,
          "mean_degree": float(found["valid"].sum(1).mean())}


def _unordered_pairs(cand: np.ndarray) -> int:
  """How many distinct {i, j} the candidate lists [N, M] propose."""
  n, m = cand.shape
  first = np.repeat(np.arange(n, dtype=np.int64), m)
  second = cand.reshape(-1).astype(np.int64)
  return len(np.unique(np.minimum(first, second) * n
                           + np.maximum(first, second)))


def check(config, workdir: str, make_dataset) -> dict:
  """`run` for a rerank config (experiments/configs/rerank.py) on the data
  of `config.pipeline`; also writes the result to WORKDIR/recall.json."""
  out = run(config.pipeline, make_dataset(config.pipeline), workdir,
            config.rows, config.num_candidates, seed=config.seed,
            pool=config.pool, once_per_pair=config.once_per_pair)
  files.write_json(os.path.join(workdir, "recall.json"), out)
  return out
