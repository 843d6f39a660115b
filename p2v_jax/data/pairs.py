"""Pair tables for the local metric (paper Alg. 1), numpy only.

Labels: 0 = the same frame (or two frames that are identical, e.g. the agent
pushed into a wall and did not move), k/K = k steps apart for 1 <= k <= K,
2 = a negative (another trajectory, or more than K steps apart). Labels come
from trajectory order and observation equality only, never from `pos`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from p2v_jax.data.dataset import TrajectoryDataset

FAR_LABEL = 2.0


def identical_tolerance(ds: TrajectoryDataset, fraction: float = 0.1) -> float:
  """Observation distance below which two frames count as identical.

  States: `fraction` of the median 1-step displacement in observation space.
  Images: 1 grey level of mean absolute difference.
  """
  if ds.is_image:
    return 1.0
  nxt = ds.next_index()
  has = nxt >= 0
  if not np.any(has):
    return 0.0
  step = np.linalg.norm(ds.obs[nxt[has]] - ds.obs[has], axis=-1)
  return float(fraction * np.median(step))


def obs_distance(obs_a: np.ndarray, obs_b: np.ndarray) -> np.ndarray:
  """Distance used for the identical-frame check: [B, ...] x2 -> [B]."""
  width = int(np.prod(obs_a.shape[1:]))
  a = obs_a.reshape(len(obs_a), width).astype(np.float32)
  b = obs_b.reshape(len(obs_b), width).astype(np.float32)
  if obs_a.dtype == np.uint8:
    return np.abs(a - b).mean(axis=-1)
  return np.linalg.norm(a - b, axis=-1)


@dataclasses.dataclass(frozen=True)
class PairTables:
  """Index tables, restricted to one split of trajectories.

  nodes:     int32 [M]  frames of the split (anchors for identity/random pairs)
  pos_first, pos_second: int32 [P]  k-step pairs, both orders, 1 <= k <= K
  pos_label: float32 [P]  k/K, or 0 where the two frames are identical
  traj_id, t: int32 [N]  for labelling random pairs (over the whole dataset)
  """

  nodes: np.ndarray
  pos_first: np.ndarray
  pos_second: np.ndarray
  pos_label: np.ndarray
  traj_id: np.ndarray
  t: np.ndarray
  max_k: int
  identical_tol: float


def identical_steps(obs: np.ndarray, k: int, tol: float, lo: int,
                    hi: int, block: int = 1024) -> np.ndarray:
  """bool [hi - lo]: whether frame r and frame r + k are identical
  (`obs_distance` <= `tol`) for r in [lo, hi), read in blocks of rows."""
  out = [obs_distance(obs[a:min(a + block, hi)],
                      obs[a + k:min(a + block, hi) + k]) <= tol
         for a in range(lo, hi, block)]
  return np.concatenate(out) if out else np.zeros((0,), bool)


def build_pair_tables(ds: TrajectoryDataset, trajectories: np.ndarray,
                      max_k: int = 1,
                      identical_tol: float | None = None,
                      map_rows=None) -> PairTables:
  """k-step pair tables over the frames of `trajectories`.

  `map_rows(fn, m)`, when given, computes `fn(lo, hi)` -> [hi - lo] over
  row ranges of [0, m) and returns the whole [m] (a multi-process run
  passes `mesh.by_process_rows`, so each process compares only its own
  rows of frames); by default the identical-frame check reads the pairs'
  frames directly."""
  if identical_tol is None:
    identical_tol = identical_tolerance(ds)
  in_split = np.isin(ds.traj_id, trajectories)
  nodes = np.nonzero(in_split)[0].astype(np.int32)
  firsts, seconds, labels = [], [], []
  n = ds.num_frames
  for k in range(1, max_k + 1):
    i = np.arange(n - k)
    ok = (ds.traj_id[i] == ds.traj_id[i + k]) & in_split[i]
    i = i[ok]
    j = i + k
    if map_rows is None:
      same = obs_distance(ds.obs[i], ds.obs[j]) <= identical_tol
    else:
      same = map_rows(lambda lo, hi, k=k: identical_steps(
          ds.obs, k, identical_tol, lo, hi), n - k)[i]
    label = np.where(same, 0.0, k / max_k).astype(np.float32)
    firsts += [i, j]
    seconds += [j, i]
    labels += [label, label]
  if not firsts or sum(len(f) for f in firsts) == 0:
    raise ValueError("no k-step pairs: every trajectory has a single frame")
  return PairTables(
      nodes=nodes,
      pos_first=np.concatenate(firsts).astype(np.int32),
      pos_second=np.concatenate(seconds).astype(np.int32),
      pos_label=np.concatenate(labels).astype(np.float32),
      traj_id=ds.traj_id, t=ds.t, max_k=max_k,
      identical_tol=float(identical_tol))


def split_trajectories(ds: TrajectoryDataset, holdout_fraction: float,
                       seed: int) -> tuple[np.ndarray, np.ndarray]:
  """(train trajectory ids, held-out ids): a seeded random split."""
  ids = np.unique(ds.traj_id)
  rng = np.random.default_rng(seed)
  rng.shuffle(ids)
  n_held = round(holdout_fraction * len(ids))
  if len(ids) > 1:
    n_held = min(max(n_held, 1), len(ids) - 1)
  else:
    n_held = 0
  return np.sort(ids[n_held:]), np.sort(ids[:n_held])


def evaluation_pairs(ds: TrajectoryDataset, tables: PairTables,
                     per_class: int, seed: int) -> dict[str, np.ndarray]:
  """Fixed labelled pairs for held-out accuracy, balanced per class.

  Returns dict of int32 [M] `first`, `second`, float32 [M] `label`, and a
  string-free class code int32 [M]: 0 same frame, 1 near (k-step, distinct
  frames), 2 far (another trajectory), 3 identical-but-k-step frames.
  """
  rng = np.random.default_rng(seed)
  nodes = tables.nodes
  same = rng.choice(nodes, per_class)
  near_ok = np.nonzero(tables.pos_label > 0)[0]
  ident = np.nonzero(tables.pos_label == 0)[0]
  near = rng.choice(near_ok, min(per_class, len(near_ok)), replace=False)
  ident = rng.choice(ident, min(per_class, len(ident)), replace=False)
  far_a = rng.choice(nodes, 4 * per_class)
  far_b = rng.choice(nodes, 4 * per_class)
  keep = tables.traj_id[far_a] != tables.traj_id[far_b]
  far_a, far_b = far_a[keep][:per_class], far_b[keep][:per_class]
  first = np.concatenate([same, tables.pos_first[near], far_a,
                          tables.pos_first[ident]])
  second = np.concatenate([same, tables.pos_second[near], far_b,
                           tables.pos_second[ident]])
  label = np.concatenate([np.zeros(len(same)), tables.pos_label[near],
                          np.full(len(far_a), FAR_LABEL),
                          np.zeros(len(ident))])
  code = np.concatenate([np.zeros(len(same)), np.ones(len(near)),
                         np.full(len(far_a), 2), np.full(len(ident), 3)])
  return dict(first=first.astype(np.int32), second=second.astype(np.int32),
              label=label.astype(np.float32), code=code.astype(np.int32))
