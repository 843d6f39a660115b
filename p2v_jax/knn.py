"""Exact k-nearest neighbours (squared Euclidean) of every embedding row.

`all_knn(x)` finds, for each of the N rows of x [N, d], the k other rows
closest to it. Query rows go through one jitted function in fixed-size
chunks of C rows (the last chunk padded), so a search compiles once for its
padded shapes. Inside, keys stream past in blocks of B rows (`lax.scan`),
each block's distances coming from one matrix product,
|q - k|^2 = |q|^2 + |k|^2 - 2 q.k. Memory per call is O(C x B) for a
block's distances plus O(C x R B / m) for a segment's group minima (below),
never N^2.

Selecting the k best of every [C, B] block with `lax.top_k` costs XLA-CPU
several times the block's matrix product, so the search selects in two
exact stages instead:

  1. groups: each block's B keys form B / m groups of m keys (`group`),
     and only each group's smallest distance is kept, a cheap elementwise
     minimum. Every R blocks (`segment`), those group minima are merged into
     a running top-(k + 1 + slack) of groups (`lax.top_k` over m times
     fewer values than there are distances).
  2. re-rank: the members of those k + 1 + slack groups are scored again,
     directly as sum((q - k)^2), the row itself is dropped and the best k
     kept.

This is exact, not a heuristic: a row's j-th nearest key (counting the row
itself, which stage 1 does not mask) lies in a group whose minimum is at
most that key's distance, and at most j - 1 other groups can have a smaller
minimum (each holds a key nearer than it), so its group is among the k + 1
groups of smallest minimum. `slack` extra groups absorb float rounding of
stage 1's distances where two keys are nearly equidistant from a row.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

Log = Callable[[str], None]


def _group_minima(dist: jax.Array, group: int) -> jax.Array:
  """[C, B] -> [C, B / m]: column j is the minimum of columns j + t B / m,
  t < m (as a tree of elementwise minima of [C, B / m] slices, which XLA-CPU
  vectorises better than a reduction over a reshaped axis)."""
  width = dist.shape[1] // group
  parts = [dist[:, t * width:(t + 1) * width] for t in range(group)]
  while len(parts) > 1:
    paired = [jnp.minimum(a, b) for a, b in zip(parts[::2], parts[1::2])]
    parts = paired + parts[len(paired) * 2:]
  return parts[0]


@functools.partial(jax.jit, static_argnames=("k", "group", "slack"))
def _knn_chunk(query: jax.Array, query_idx: jax.Array, keys: jax.Array,
               key_bias: jax.Array, group_keys: jax.Array,
               group_pos: jax.Array, *, k: int, group: int, slack: int
               ) -> tuple[jax.Array, jax.Array]:
  """k nearest keys of C query rows: (squared distance, index), each [C, k].

  Args:
    query: float32 [C, d] query rows.
    query_idx: int32 [C], each row's own key index (excluded).
    keys: float32 [S, R, B, d], all keys in S segments of R blocks of B.
    key_bias: float32 [S, R, B], |key|^2, +inf for padded keys.
    group_keys: float32 [G, m, d], the keys of each of the G = S R B / m
      groups (group j of block b: keys b B + t B / m + j, t < m).
    group_pos: int32 [G, m], their key indices, -1 for padding.
    k: neighbours per row; group: m; slack: extra groups re-ranked.

  Returns:
    distances float32 [C, k] ascending and indices int32 [C, k].
  """
  c = query.shape[0]
  _, r, b, _ = keys.shape
  per_block = b // group
  # the row itself is not masked (it takes one group); `slack` more groups
  # absorb float rounding of the first stage's distances at near-ties
  picks = k + 1 + slack

  def block_minima(_, xs):
    block, bias = xs  # [B, d], [B]
    # |q - k|^2 - |q|^2: the row's constant |q|^2 changes no ranking
    dist = bias[None] - 2.0 * (query @ block.T)
    return None, _group_minima(dist, group)

  def segment(carry, xs):
    best_min, best_group = carry  # [C, picks] group minima and group ids
    seg_keys, seg_bias, seg = xs
    _, minima = jax.lax.scan(block_minima, None, (seg_keys, seg_bias))
    minima = jnp.moveaxis(minima, 0, 1).reshape(c, r * per_block)
    merged = jnp.concatenate([best_min, minima], axis=1)
    neg, pos = jax.lax.top_k(-merged, picks)
    kept = jnp.take_along_axis(best_group, jnp.minimum(pos, picks - 1), 1)
    ids = jnp.where(pos < picks, kept, seg * r * per_block + pos - picks)
    return (-neg, ids), None

  init = (jnp.full((c, picks), jnp.inf, jnp.float32),
          jnp.full((c, picks), -1, jnp.int32))  # -1: no group yet
  segments = jnp.arange(keys.shape[0], dtype=jnp.int32)
  (_, best_group), _ = jax.lax.scan(segment, init,
                                    (keys, key_bias, segments))

  def rerank(_, ids):  # one of the picked groups of every row: [C]
    members = group_keys[jnp.maximum(ids, 0)]  # [C, m, d]
    dist = jnp.sum(jnp.square(members - query[:, None]), axis=-1)
    pos = jnp.where(ids[:, None] < 0, -1, group_pos[jnp.maximum(ids, 0)])
    dist = jnp.where((pos < 0) | (pos == query_idx[:, None]), jnp.inf, dist)
    return None, (dist, pos)

  _, (dist, pos) = jax.lax.scan(rerank, None, best_group.T)  # [picks, C, m]
  dist = jnp.moveaxis(dist, 0, 1).reshape(c, -1)
  pos = jnp.moveaxis(pos, 0, 1).reshape(c, -1)
  neg, best = jax.lax.top_k(-dist, k)
  return -neg, jnp.take_along_axis(pos, best, axis=1)


def _round_up(value: int, multiple: int) -> int:
  return -(-value // multiple) * multiple


def check_embeddings(x: np.ndarray, k: int) -> np.ndarray:
  """x as a float32 [N, d] array, after checking it.

  Raises:
    ValueError: x not of rank 2, empty, not finite, or k not in [1, N).
  """
  x = np.asarray(x)
  if x.ndim != 2:
    raise ValueError(f"embeddings must be [N, d], got shape {x.shape}")
  n, d = x.shape
  if d < 1:
    raise ValueError(f"embeddings must have d >= 1, got shape {x.shape}")
  if not 1 <= k < n:
    raise ValueError(f"k must be in [1, N) = [1, {n}), got k={k}")
  x = x.astype(np.float32, copy=False)
  if not np.all(np.isfinite(x)):
    bad = int(np.sum(~np.isfinite(x).all(axis=1)))
    raise ValueError(f"embeddings must be finite: {bad} of {n} rows hold "
                     "NaN or inf")
  return x


def layout(n: int, chunk: int, block: int, segment: int,
           group: int) -> dict[str, int]:
  """The padded shapes of a search over n rows: C, B, R, S, n_pad.

  C = min(chunk, n) query rows per call; B = `block` keys per block, or n
  rounded up to m if that is fewer; R = `segment` blocks per segment or
  fewer, to pad less; S segments, n_pad = S R B >= n keys. Searches with
  equal layouts (and k, m, slack) share one compile.

  Raises:
    ValueError: block or segment not positive, block not a multiple of m.
  """
  if group < 1 or segment < 1 or block < group or block % group:
    raise ValueError(f"need group >= 1, segment >= 1 and block a multiple "
                     f"of group; got block={block}, segment={segment}, "
                     f"group={group}")
  b = min(block, _round_up(n, group))
  blocks = -(-n // b)
  s = -(-blocks // segment)  # segments of at most `segment` blocks, ...
  r = -(-blocks // s)  # ... as even as they go: under s blocks of padding
  return dict(chunk=min(chunk, n), block=b, segment=r, segments=s,
              n_pad=s * r * b)


def all_knn(x: np.ndarray, k: int = 32, *, chunk: int = 1024,
            block: int = 2048, segment: int = 64, group: int = 16,
            slack: int = 8, queries: np.ndarray | None = None, log: Log | None = None,
            log_every_s: float = 60.0) -> tuple[np.ndarray, np.ndarray]:
  """Exact k nearest neighbours (squared L2) of rows of x among all rows.

  Args:
    x: float [N, d] embeddings (finite).
    k: neighbours per row, 1 <= k < N.
    chunk: query rows per jitted call (C; the last chunk is padded).
    block: keys per matrix product (B, a multiple of group).
    segment: blocks per running top-k merge (R).
    group: keys per group of the first stage (m; see the module docstring).
    slack: groups re-ranked beyond the k + 1 needed, against float rounding
      of the first stage's distances at near-ties (cost: slack m distances
      per row).
    queries: optional int [Q] rows to search (default: all N); every row
      is still a key.
    log: optional progress callable, given a line about every
      `log_every_s` seconds and at the end.

  Returns:
    indices int32 [Q, k] and distances float32 [Q, k] (squared Euclidean),
    ascending in distance per row; a row is never its own neighbour.

  Raises:
    ValueError: see check_embeddings; bad queries or block sizes.
  """
  x = check_embeddings(x, k)
  n, d = x.shape
  rows = np.arange(n) if queries is None else np.asarray(queries)
  if rows.ndim != 1 or (rows.size and not (
      np.issubdtype(rows.dtype, np.integer) and 0 <= rows.min()
      and rows.max() < n)):
    raise ValueError(f"queries must be int [Q] in [0, {n}), got "
                     f"{rows.dtype} {rows.shape}")
  shape = layout(n, chunk, block, segment, group)
  c, b, r, s = (shape[key] for key in ("chunk", "block", "segment",
                                       "segments"))
  x = x - x.mean(axis=0)  # distances are shift-free; less cancellation
  padded = np.zeros((shape["n_pad"], d), np.float32)
  padded[:n] = x
  bias = np.full(shape["n_pad"], np.inf, np.float32)
  bias[:n] = np.einsum("ij,ij->i", x, x, dtype=np.float64)
  # group j of block i: keys i B + t B / m + j for t < m
  order = np.arange(shape["n_pad"]).reshape(-1, group, b // group)
  order = order.transpose(0, 2, 1).reshape(-1, group)
  keys = jnp.asarray(padded.reshape(s, r, b, d))
  key_bias = jnp.asarray(bias.reshape(s, r, b))
  group_keys = jnp.asarray(padded[order])
  group_pos = jnp.asarray(np.where(order < n, order, -1).astype(np.int32))
  indices = np.empty((len(rows), k), np.int32)
  distances = np.empty((len(rows), k), np.float32)

  def dispatch(lo):
    idx = rows[lo:lo + c]
    idx = np.concatenate([idx, np.repeat(idx[:1], c - len(idx))])
    return lo, _knn_chunk(jnp.asarray(x[idx]), jnp.asarray(idx, jnp.int32),
                          keys, key_bias, group_keys, group_pos, k=k,
                          group=group, slack=slack)

  start = last_log = time.perf_counter()
  pending = dispatch(0) if len(rows) else None
  while pending is not None:
    lo, out = pending
    hi = min(lo + c, len(rows))
    pending = dispatch(hi) if hi < len(rows) else None  # overlap the next
    dist, idx = jax.device_get(out)
    distances[lo:hi] = np.maximum(dist[:hi - lo], 0.0)
    indices[lo:hi] = idx[:hi - lo]
    now = time.perf_counter()
    if log is not None and (now - last_log >= log_every_s or pending is None):
      last_log = now
      rate = hi / (now - start)
      log(f"[knn] {hi}/{len(rows)} queries over {n} keys, "
          f"{now - start:.1f} s, eta {(len(rows) - hi) / rate:.0f} s")
  return indices, distances
