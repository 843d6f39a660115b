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

from p2v_jax import distributed
from p2v_jax import mesh as mesh_lib
from p2v_jax.local_metric import LocalMetric, score_pairs

# Default all-pairs tiling: query rows per chunk, keys per block (any: same bits)
CHUNK_SIZE = 128
KEY_BLOCK = 256


def encode_all(metric: LocalMetric, params, obs: np.ndarray,
               chunk_size: int = 4096, mesh=None) -> Any:
  """Features of every node, in fixed-size padded chunks; leaves [N, ...].

  In a multi-process run this is collective (every process calls it):
  each process reads and encodes only the rows its devices hold
  (`mesh_lib.process_row_ranges` over `mesh`, default every device), and
  the features are gathered, so every process gets them all while reading
  a 1 / P share of `obs` (a memory-mapped file reads no more).
  """
  if jax.process_count() > 1:
    mesh = mesh or mesh_lib.data_mesh()
    lo, hi = mesh_lib.process_row_ranges(len(obs), mesh)[jax.process_index()]
    start = min(lo, len(obs) - 1)  # a process with no rows: one, dropped
    local = _encode_chunks(metric, params, obs[start:max(hi, start + 1)],
                           chunk_size)
    return jax.tree_util.tree_map(
        lambda leaf: jnp.asarray(mesh_lib.gather_process_rows(
            np.asarray(leaf)[:hi - lo], len(obs), mesh)), local)
  return _encode_chunks(metric, params, obs, chunk_size)


def _encode_chunks(metric: LocalMetric, params, obs: np.ndarray,
                   chunk_size: int) -> Any:
  n = len(obs)
  chunk_size = min(chunk_size, n)  # small sets: no padding to a full chunk
  parts = []
  for lo in range(0, n, chunk_size):
    block = obs[lo:lo + chunk_size]
    pad = chunk_size - len(block)
    if pad:
      block = np.concatenate([block, np.repeat(block[:1], pad, axis=0)])
    out = _encode_block(metric, params, block)
    parts.append(jax.tree_util.tree_map(lambda x, p=pad: x[:chunk_size - p],
                                        out))
  return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *parts)


@functools.partial(jax.jit, static_argnames=("metric",))
def _encode_block(metric: LocalMetric, params, obs: jax.Array) -> Any:
  """Jitted `metric.encode` of one chunk [C, ...]: leaves [C, ...]."""
  return metric.encode(params, obs)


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
  # self and forced columns as compares against the column index, not
  # scatters: one fused pass over [C, N] (~10 % of a chunk on CPU)
  column = jnp.arange(scores.shape[1])[None]
  scores = jnp.where(column == query_idx[:, None], jnp.inf, scores)
  is_forced = jnp.any(column[..., None] == forced[:, None, :], axis=-1)
  priority = jnp.where(scores >= min_score, scores, jnp.inf)
  priority = jnp.where(is_forced, -jnp.inf, priority)  # -1: matches none
  neg_priority, idx = jax.lax.top_k(-priority, num_neighbors)
  best_first = -neg_priority
  valid = best_first <= radius
  slot = jnp.arange(num_neighbors)[None]
  valid |= (slot < min_neighbors) & (best_first <= fallback_radius)
  score = jnp.take_along_axis(scores, idx, axis=1)
  idx = jnp.where(valid, idx, query_idx[:, None]).astype(jnp.int32)
  score = jnp.where(valid, score, jnp.inf)
  return idx, score, valid


def block_scores(metric: LocalMetric, params, query: Any, keys: Any,
                 key_valid: jax.Array, key_block: int) -> jax.Array:
  """Scores of C encoded queries against N_pad encoded keys: [C, N_pad].

  Keys are visited in blocks of `key_block` inside `lax.map`, so each
  block's [C, key_block, hidden] activations stay in cache (about 2.5x
  faster on CPU than one [C, N, hidden] pass); padded keys score +inf.
  """
  blocks = jax.tree_util.tree_map(
      lambda f: f.reshape(-1, key_block, *f.shape[1:]), keys)
  query = jax.tree_util.tree_map(lambda f: f[:, None], query)
  per_block = jax.lax.map(
      lambda block: metric.combine(
          params, query, jax.tree_util.tree_map(lambda f: f[None], block)),
      blocks)  # [num_blocks, C, key_block]
  c = jax.tree_util.tree_leaves(query)[0].shape[0]
  scores = jnp.moveaxis(per_block, 0, 1).reshape(c, -1)
  return jnp.where(key_valid[None], scores, jnp.inf)


def pad_keys(features: Any, key_block: int) -> tuple[Any, jax.Array]:
  """Pads encoded keys to a multiple of `key_block`: (features, valid)."""
  n = jax.tree_util.tree_leaves(features)[0].shape[0]
  pad = (-n) % key_block
  padded = jax.tree_util.tree_map(
      lambda f: jnp.pad(f, [(0, pad)] + [(0, 0)] * (f.ndim - 1)), features)
  return padded, jnp.arange(n + pad) < n


@functools.partial(jax.jit, static_argnames=("metric", "key_block"))
def _nearest_chunk(metric: LocalMetric, params, query: Any, keys: Any,
                   key_valid: jax.Array, *,
                   key_block: int) -> tuple[jax.Array, jax.Array]:
  """Closest of N_pad keys to each of C queries: argmin int [C], min [C]."""
  scores = block_scores(metric, params, query, keys, key_valid, key_block)
  return jnp.argmin(scores, axis=1), jnp.min(scores, axis=1)


def nearest_nodes(metric: LocalMetric, params, query_obs: np.ndarray,
                  node_obs: np.ndarray, chunk_size: int = CHUNK_SIZE,
                  key_block: int = KEY_BLOCK) -> tuple[np.ndarray, np.ndarray]:
  """For each query observation, the node its local metric scores closest.

  Returns:
    idx int32 [P], score float32 [P].
  """
  query_features, _ = encode_all(metric, params, query_obs)
  _, key_features = encode_all(metric, params, node_obs)
  keys, key_valid = pad_keys(key_features, key_block)
  p = len(query_obs)
  idx, score = np.empty(p, np.int32), np.empty(p, np.float32)
  for lo in range(0, p, chunk_size):
    rows = np.arange(lo, min(lo + chunk_size, p))
    pad = chunk_size - len(rows)
    q = jax.tree_util.tree_map(
        lambda f, r=rows, pd=pad: jnp.pad(
            f[r], [(0, pd)] + [(0, 0)] * (f.ndim - 1)), query_features)
    i, sc = jax.device_get(_nearest_chunk(metric, params, q, keys, key_valid,
                                          key_block=key_block))
    idx[rows], score[rows] = i[:len(rows)], sc[:len(rows)]
  return idx, score


@functools.partial(jax.jit, static_argnames=(
    "metric", "num_neighbors", "radius", "key_block", "min_score",
    "min_neighbors", "fallback_radius"))
def search_chunk(metric: LocalMetric, params, features: tuple[Any, Any],
                 key_valid: jax.Array, query_idx: jax.Array,
                 forced: jax.Array, *, num_neighbors: int, radius: float,
                 key_block: int, min_score: float = -np.inf,
                 min_neighbors: int = 0, fallback_radius: float = -np.inf
                 ) -> tuple[jax.Array, jax.Array, jax.Array]:
  """Neighbours of C query rows against all (padded) keys.

  Args:
    features: (query features [N, ...], key features [N_pad, ...]) from
      `encode_all`, keys padded by `pad_keys`.
    key_valid: bool [N_pad], which keys are real.
    query_idx: int32 [C] rows to search; forced: int32 [C, F] (see
      `select_neighbors`, as are the band arguments).

  Keys are scored in blocks of `key_block` (`block_scores`). One compile
  per (metric, K, band, block) and shapes; repeated searches reuse it.

  Returns:
    idx int32 [C, K], score float32 [C, K], valid bool [C, K].
  """
  query_features, key_features = features
  query = jax.tree_util.tree_map(lambda f: f[query_idx], query_features)
  scores = block_scores(metric, params, query, key_features, key_valid,
                        key_block)
  return select_neighbors(scores, query_idx, forced, num_neighbors, radius,
                          min_score, min_neighbors, fallback_radius)


def make_chunk_search(metric: LocalMetric, num_neighbors: int, radius: float,
                      key_block: int, min_score: float = -np.inf,
                      min_neighbors: int = 0,
                      fallback_radius: float = -np.inf):
  """`chunk(params, features, key_valid, query_idx [C], forced [C, F])`:
  `search_chunk` with its static arguments bound (no compile of its own)."""
  return functools.partial(
      search_chunk, metric, num_neighbors=num_neighbors, radius=radius,
      key_block=key_block, min_score=min_score, min_neighbors=min_neighbors,
      fallback_radius=fallback_radius)


def search_neighbors(metric: LocalMetric, params, obs: np.ndarray,
                     forced: np.ndarray, *, num_neighbors: int, radius: float,
                     min_score: float = -np.inf, min_neighbors: int = 0,
                     fallback_radius: float = -np.inf,
                     chunk_size: int = CHUNK_SIZE, key_block: int = KEY_BLOCK,
                     progress: bool = False, mesh=None
                     ) -> dict[str, np.ndarray]:
  """All-pairs neighbour search over the dataset.

  Args:
    forced: int32 [N, F] nodes each row must keep (e.g. prev/next frame), -1
      for none.
    mesh: a `data` mesh (p2v_jax/mesh.py): each chunk's query rows are
      split over its devices, keys and parameters replicated (memory
      O(chunk_size / devices x N) per device); `chunk_size` must divide by
      the device count. The same neighbours as on one device.

  Returns:
    dict of idx int32 [N, K], score float32 [N, K], valid bool [N, K] and
    `seconds` (wall time of the pass, encoding included).
  """
  n = len(obs)
  k = min(num_neighbors, n - 1)
  start = time.perf_counter()
  query_features, key_features = encode_all(metric, params, obs)
  key_features, key_valid = pad_keys(key_features, key_block)
  features = (query_features, key_features)
  if mesh is not None:
    if chunk_size % mesh.devices.size:
      raise ValueError(f"search_neighbors: chunk_size {chunk_size} does not "
                       f"divide over {mesh.devices.size} devices")
    params, features, key_valid = mesh_lib.replicate(
        (params, features, key_valid), mesh)
  chunk_fn = make_chunk_search(metric, k, radius, key_block, min_score,
                               min_neighbors, fallback_radius)
  out_idx = np.empty((n, k), np.int32)
  out_score = np.empty((n, k), np.float32)
  out_valid = np.empty((n, k), bool)
  forced = np.asarray(forced, np.int32)
  last_print = start

  def store(rows, result):  # rows on other processes' devices are gathered
    nonlocal last_print
    idx, score, valid = distributed.to_host(result)
    m = len(rows)
    out_idx[rows], out_score[rows], out_valid[rows] = (
        idx[:m], score[:m], valid[:m])
    now = time.perf_counter()
    if progress and distributed.is_writer() and now - last_print > 5.0:
      last_print = now
      print(f"[neighbors] {rows[-1] + 1}/{n} rows, "
            f"{(rows[-1] + 1) * n / (now - start) / 1e6:.2f} M pairs/s",
            file=sys.stderr, flush=True)

  pending = None  # the chunk in flight: the next is dispatched before its copy
  for lo in range(0, n, chunk_size):
    rows = np.arange(lo, min(lo + chunk_size, n), dtype=np.int32)
    pad = chunk_size - len(rows)
    q = np.pad(rows, (0, pad))
    f = np.pad(forced[rows], ((0, pad), (0, 0)), constant_values=-1)
    if mesh is not None:
      q, f = jax.device_put((q, f), mesh_lib.rows(mesh))
    result = chunk_fn(params, features, key_valid, q, f)
    if pending is not None:
      store(*pending)
    pending = rows, result
  if pending is not None:
    store(*pending)
  return dict(idx=out_idx, score=out_score, valid=out_valid,
              seconds=time.perf_counter() - start)


def trajectory_neighbors(prev_index: np.ndarray,
                         next_index: np.ndarray) -> np.ndarray:
  """int32 [N, 2]: each frame's previous and next frame (-1 where none)."""
  return np.stack([prev_index, next_index], axis=1).astype(np.int32)


@functools.partial(jax.jit, static_argnames=("num_candidates",))
def _pixel_knn_chunk(query: jax.Array, keys: jax.Array, key_sq: jax.Array,
                     query_idx: jax.Array, *, num_candidates: int
                     ) -> tuple[jax.Array, jax.Array]:
  """Nearest keys [N, D] to C queries [C, D] in L2, self excluded:
  idx int32 [C, M], squared distance [C, M]."""
  # ||q - k||^2 = |q|^2 + |k|^2 - 2 q.k : one matrix product per chunk
  d = (jnp.sum(query**2, 1)[:, None] + key_sq[None]
       - 2.0 * query @ keys.T)
  d = d.at[jnp.arange(query.shape[0]), query_idx].set(jnp.inf)
  neg, idx = jax.lax.top_k(-d, num_candidates)
  return idx.astype(jnp.int32), -neg


def pool_images(obs: np.ndarray, pool: int) -> np.ndarray:
  """Mean over `pool` x `pool` pixel blocks: [N, H, W(, C)] ->
  float32 [N, H/pool, W/pool(, C)] (pool 1: a float copy)."""
  x = np.asarray(obs, np.float32)
  if pool == 1:
    return x
  n, h, w = x.shape[:3]
  if h % pool or w % pool:
    raise ValueError(f"pool {pool} does not divide the image size {h}x{w}")
  x = x.reshape(n, h // pool, pool, w // pool, pool, *x.shape[3:])
  return x.mean(axis=(2, 4))


def pixel_candidates(obs: np.ndarray, num_candidates: int,
                     chunk_size: int = 512, pool: int = 1) -> np.ndarray:
  """The `num_candidates` nearest frames in pixel space (L2), self
  excluded, by chunked matrix products: int32 [N, M].

  Images are compared after `pool` x `pool` mean pooling (pool 4: 16x16
  for 64x64 frames, 16x fewer flops); states (ndim 2) as they are.
  """
  if obs.ndim > 2:
    obs = pool_images(obs, pool)
  flat = jnp.asarray(obs.reshape(len(obs), -1), jnp.float32) / 255.0
  key_sq = jnp.sum(flat**2, 1)
  n = len(obs)
  out = np.empty((n, num_candidates), np.int32)
  for lo in range(0, n, chunk_size):
    rows = np.arange(lo, min(lo + chunk_size, n))
    q = np.pad(rows, (0, chunk_size - len(rows)))
    idx, _ = _pixel_knn_chunk(flat[q], flat, key_sq, jnp.asarray(q),
                              num_candidates=num_candidates)
    out[rows] = np.asarray(idx)[:len(rows)]
  return out


def score_candidates(metric: LocalMetric, params, obs: np.ndarray,
                     cand: np.ndarray, batch_size: int = 2048,
                     once_per_pair: bool = False) -> np.ndarray:
  """Local-metric scores of each row against its candidates: [N, M].

  Pairs go through `metric.scores` in fixed-size batches on the host (no
  `lax.map`: XLA-CPU convolutions inside loops are slow, see
  local_metric.make_train_chunk). With `once_per_pair`, a pair proposed
  from both ends (i in j's candidates and j in i's) is scored once, as
  f(min, max), and that score used for both: the graph is symmetrised
  afterwards anyway.
  """
  n, m = cand.shape
  first = np.repeat(np.arange(n, dtype=np.int32), m)
  second = cand.reshape(-1).astype(np.int32)
  if not once_per_pair:
    return score_pairs(metric, params, obs, first, second,
                       batch_size).reshape(n, m)
  lo, hi = np.minimum(first, second), np.maximum(first, second)
  keys = lo.astype(np.int64) * n + hi
  unique, inverse = np.unique(keys, return_inverse=True)
  scores = score_pairs(metric, params, obs, (unique // n).astype(np.int32),
                       (unique % n).astype(np.int32), batch_size)
  return np.asarray(scores)[inverse].reshape(n, m)


def rerank(cand: np.ndarray, scores: np.ndarray, forced: np.ndarray, *,
           num_neighbors: int, radius: float) -> dict[str, np.ndarray]:
  """Neighbours from scored candidates, in `search_neighbors`' layout.

  Each row keeps its forced (trajectory) neighbours first, in their order,
  then its candidates with score <= radius by ascending score (a stable
  sort, so ties keep their candidate order), skipping forced ones and
  repeats, up to K in all (a row with more than K forced neighbours keeps
  its first K). A kept node's score is its candidate score (as in
  `select_neighbors`; for a node listed twice, that of its last listing),
  or `radius` for a forced node that is not among the candidates. Numpy
  over all rows at once; no loop over nodes.

  Args:
    cand: int [N, M] candidate nodes of each row.
    scores: float [N, M] their scores, smaller = closer.
    forced: int [N, F] nodes each row must keep, -1 for none.
    num_neighbors: K.
    radius: candidates above it (or NaN) are dropped.

  Returns:
    dict of idx int32 [N, K], score float32 [N, K], valid bool [N, K];
    invalid slots point at the row's own node with an infinite score.
  """
  cand = np.asarray(cand)
  forced = np.asarray(forced)
  raw = np.asarray(scores, np.float32)
  n, _m = cand.shape
  k = num_neighbors
  # Forced neighbours: the valid ones, moved to the front in their order.
  front = np.argsort(forced < 0, axis=1, kind="stable")
  forced = np.take_along_axis(forced, front, 1)
  num_forced = np.minimum(np.sum(forced >= 0, axis=1), k)[:, None]  # [N, 1]
  # Candidates by ascending score within the radius; the rest are out.
  within = np.where(raw <= radius, raw, np.inf)
  order = np.argsort(within, axis=1, kind="stable")
  cand_idx = np.take_along_axis(cand, order, 1)
  ok = np.isfinite(np.take_along_axis(within, order, 1))
  for col in forced.T:  # F columns (a few): no loop over nodes
    ok &= ~((cand_idx == col[:, None]) & (col[:, None] >= 0))
  last_raw = raw
  if np.any(np.diff(np.sort(cand, axis=1), axis=1) == 0):  # listed twice
    ok &= ~_repeats(cand_idx)
    last_raw = _last_listing(cand, raw)
  rank = np.cumsum(ok, axis=1) - 1  # among the kept candidates
  cand_slot = np.where(ok & (rank < k - num_forced), num_forced + rank, k)
  forced_slot = np.arange(forced.shape[1])[None]
  forced_slot = np.where(forced_slot < num_forced, forced_slot, k)

  # Slot k collects everything dropped and is cut off at the end.
  slots = np.concatenate([forced_slot, cand_slot], 1)
  out_idx = np.repeat(np.arange(n, dtype=np.int32)[:, None], k + 1, 1)
  out_score = np.full((n, k + 1), np.inf, np.float32)
  out_valid = np.zeros((n, k + 1), bool)
  np.put_along_axis(out_idx, slots, np.concatenate([forced, cand_idx], 1), 1)
  np.put_along_axis(out_score, slots, np.concatenate(
      [_forced_scores(cand, last_raw, forced, radius),
       np.take_along_axis(last_raw, order, 1)], 1), 1)
  np.put_along_axis(out_valid, slots, True, 1)
  return dict(idx=np.ascontiguousarray(out_idx[:, :k]),
              score=np.ascontiguousarray(out_score[:, :k]),
              valid=np.ascontiguousarray(out_valid[:, :k]))


def _repeats(values: np.ndarray) -> np.ndarray:
  """bool [N, M]: True where a row's value appeared earlier in the row."""
  by_value = np.argsort(values, axis=1, kind="stable")
  sorted_values = np.take_along_axis(values, by_value, 1)
  later = np.zeros(values.shape, bool)
  later[:, 1:] = sorted_values[:, 1:] == sorted_values[:, :-1]
  out = np.empty(values.shape, bool)
  np.put_along_axis(out, by_value, later, 1)
  return out


def _last_listing(cand: np.ndarray, raw: np.ndarray) -> np.ndarray:
  """float32 [N, M]: each listing's score `raw` replaced by that of the
  last listing of the same node in its row of `cand` [N, M]."""
  m = raw.shape[1]
  by_value = np.argsort(cand, axis=1, kind="stable")
  value = np.take_along_axis(cand, by_value, 1)
  is_last = np.ones(value.shape, bool)
  is_last[:, :-1] = value[:, :-1] != value[:, 1:]
  run_end = np.where(is_last, np.arange(m)[None], m)
  run_end = np.minimum.accumulate(run_end[:, ::-1], axis=1)[:, ::-1]
  sorted_raw = np.take_along_axis(raw, by_value, 1)
  out = np.empty_like(raw)
  np.put_along_axis(out, by_value, np.take_along_axis(sorted_raw, run_end, 1),
                    1)
  return out


def _forced_scores(cand: np.ndarray, raw: np.ndarray, forced: np.ndarray,
                   radius: float) -> np.ndarray:
  """float32 [N, F]: the score of each forced node at its last listing
  among the row's candidates, or `radius` where it is not listed."""
  m = cand.shape[1]
  out = np.full(forced.shape, radius, np.float32)
  for f, col in enumerate(forced.T):  # F columns (a few)
    listed = cand == col[:, None]  # [N, M]
    last = m - 1 - np.argmax(listed[:, ::-1], axis=1)
    found = np.take_along_axis(raw, last[:, None], 1)[:, 0]
    out[:, f] = np.where(listed.any(1), found, out[:, f])
  return out

