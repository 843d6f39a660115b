"""Batched neighbour search with the learned local metric.

Every node is encoded once (`metric.encode` -> query and key features); the
all-pairs pass then scores fixed-shape chunks of C query rows against all N
keys, so the whole pass compiles once (the last chunk is padded). Each row
keeps up to K neighbours with min_score <= score <= radius (smallest
scores first; min_score > -inf gives the paper's band f in N(1, eps)) and
always keeps its trajectory-adjacent frames.
"""

from __future__ import annotations

import functools
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from p2v_jax.local_metric import LocalMetric


def encode_all(metric: LocalMetric, params, obs: np.ndarray,
               chunk_size: int = 4096) -> Any:
  """Features of every node, in fixed-size padded chunks; leaves [N, ...]."""
  fn = _jitted_encode(metric)
  n = len(obs)
  parts = []
  for lo in range(0, n, chunk_size):
    block = obs[lo:lo + chunk_size]
    pad = chunk_size - len(block)
    if pad:
      block = np.concatenate([block, np.repeat(block[:1], pad, axis=0)])
    out = fn(params, block)
    parts.append(jax.tree_util.tree_map(lambda x, p=pad: x[:chunk_size - p],
                                        out))
  return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *parts)


@functools.lru_cache(maxsize=None)
def _jitted_encode(metric: LocalMetric):
  return jax.jit(metric.encode)


def select_neighbors(scores: jax.Array, query_idx: jax.Array,
                     forced: jax.Array, num_neighbors: int,
                     radius: float, min_score: float = -np.inf,
                     min_neighbors: int = 0, fallback_radius: float = -np.inf
                     ) -> tuple[jax.Array, jax.Array, jax.Array]:
  """Picks neighbours of C query rows from their scores against N nodes.

  Args:
    scores: float32 [C, N], smaller = closer.
    query_idx: int32 [C], the node index of each row (its self-pair is
      excluded).
    forced: int32 [C, F], nodes that must be kept (trajectory neighbours);
      -1 for none.
    num_neighbors: K, the most neighbours a row keeps.
    radius: keep only scores <= radius (forced nodes are always kept).
    min_score: and only scores >= min_score (a band, e.g. 1 +- eps).
    min_neighbors, fallback_radius: a row with fewer than `min_neighbors`
      edges tops up with its best remaining candidates whose score is at most
      `fallback_radius` (for sparse data, where a fixed radius strands nodes).

  Returns:
    idx int32 [C, K], score float32 [C, K], valid bool [C, K]; invalid slots
    point at the query node itself.
  """
  if scores.ndim != 2 or forced.ndim != 2 or query_idx.ndim != 1:
    raise ValueError(f"bad ranks: {scores.shape}, {query_idx.shape}, "
                     f"{forced.shape}")
  c, n = scores.shape
  rows = jnp.arange(c)[:, None]
  scores = scores.at[rows[:, 0], query_idx].set(jnp.inf)
  forced = jnp.where(forced < 0, n, forced)  # out of range -> dropped
  priority = jnp.where(scores >= min_score, scores, jnp.inf)
  priority = priority.at[rows, forced].set(-jnp.inf, mode="drop")
  neg_priority, idx = jax.lax.top_k(-priority, num_neighbors)
  best_first = -neg_priority
  valid = best_first <= radius
  slot = jnp.arange(num_neighbors)[None]
  valid |= (slot < min_neighbors) & (best_first <= fallback_radius)
  score = jnp.take_along_axis(scores, idx, axis=1)
  idx = jnp.where(valid, idx, query_idx[:, None]).astype(jnp.int32)
  score = jnp.where(valid, score, jnp.inf)
  return idx, score, valid


@functools.lru_cache(maxsize=None)
def make_chunk_search(metric: LocalMetric, num_neighbors: int, radius: float,
                      key_block: int, min_score: float = -np.inf,
                      min_neighbors: int = 0,
                      fallback_radius: float = -np.inf):
  """Jitted `chunk(params, features, key_valid, query_idx [C], forced [C,F])`.

  Keys are scored in blocks of `key_block` inside `lax.map`, so each block's
  [C, key_block, hidden] activations stay in cache (about 2.5x faster on CPU
  than one [C, N, hidden] pass). Cached per (metric, K, band, block), so
  repeated searches reuse one compile.
  """

  def chunk(params, features, key_valid, query_idx, forced):
    query_features, key_features = features
    query = jax.tree_util.tree_map(lambda f: f[query_idx][:, None],
                                   query_features)
    blocks = jax.tree_util.tree_map(
        lambda f: f.reshape(-1, key_block, *f.shape[1:]), key_features)
    block_scores = jax.lax.map(
        lambda block: metric.combine(
            params, query, jax.tree_util.tree_map(lambda f: f[None], block)),
        blocks)  # [num_blocks, C, key_block]
    scores = jnp.moveaxis(block_scores, 0, 1).reshape(query_idx.shape[0], -1)
    scores = jnp.where(key_valid[None], scores, jnp.inf)
    return select_neighbors(scores, query_idx, forced, num_neighbors, radius,
                            min_score, min_neighbors, fallback_radius)

  return jax.jit(chunk)


def search_neighbors(metric: LocalMetric, params, obs: np.ndarray,
                     forced: np.ndarray, *, num_neighbors: int, radius: float,
                     min_score: float = -np.inf, min_neighbors: int = 0,
                     fallback_radius: float = -np.inf, chunk_size: int = 128, key_block: int = 256,
                     progress: bool = False) -> dict[str, np.ndarray]:
  """All-pairs neighbour search over the dataset.

  Args:
    forced: int32 [N, F] nodes each row must keep (e.g. prev/next frame), -1
      for none.

  Returns:
    dict of idx int32 [N, K], score float32 [N, K], valid bool [N, K] and
    `seconds` (wall time of the pass, encoding included).
  """
  n = len(obs)
  k = min(num_neighbors, n - 1)
  start = time.perf_counter()
  features = encode_all(metric, params, obs)
  key_pad = (-n) % key_block
  key_valid = jnp.arange(n + key_pad) < n
  features = jax.tree_util.tree_map(
      lambda f: jnp.pad(f, [(0, key_pad)] + [(0, 0)] * (f.ndim - 1)),
      features)
  chunk_fn = make_chunk_search(metric, k, radius, key_block, min_score,
                               min_neighbors, fallback_radius)
  out_idx = np.empty((n, k), np.int32)
  out_score = np.empty((n, k), np.float32)
  out_valid = np.empty((n, k), bool)
  forced = np.asarray(forced, np.int32)
  last_print = start
  for lo in range(0, n, chunk_size):
    rows = np.arange(lo, min(lo + chunk_size, n), dtype=np.int32)
    pad = chunk_size - len(rows)
    q = np.pad(rows, (0, pad))
    f = np.pad(forced[rows], ((0, pad), (0, 0)), constant_values=-1)
    idx, score, valid = jax.device_get(
        chunk_fn(params, features, key_valid, q, f))
    m = len(rows)
    out_idx[rows], out_score[rows], out_valid[rows] = (
        idx[:m], score[:m], valid[:m])
    now = time.perf_counter()
    if progress and now - last_print > 5.0:
      last_print = now
      print(f"[neighbors] {rows[-1] + 1}/{n} rows, "
            f"{(rows[-1] + 1) * n / (now - start) / 1e6:.2f} M pairs/s",
            file=sys.stderr, flush=True)
  return dict(idx=out_idx, score=out_score, valid=out_valid,
              seconds=time.perf_counter() - start)


def trajectory_neighbors(prev_index: np.ndarray,
                         next_index: np.ndarray) -> np.ndarray:
  """int32 [N, 2]: each frame's previous and next frame (-1 where none)."""
  return np.stack([prev_index, next_index], axis=1).astype(np.int32)
