"""TrajectoryDataset: the one on-disk format every stage reads (BUILD.md,
"Dataset file").

A dataset is a set of observation sequences. Arrays (N = total frames):
  obs      float32 [N, D] states, or uint8 [N, H, W] / [N, H, W, C] images
  traj_id  int32 [N]  which trajectory each frame belongs to
  t        int32 [N]  step index within its trajectory
  pos      float32 [N, 2] (optional) ground truth, for evaluation and figures only
  segments float32 [N, S, 2] (optional) ground truth shape of a deformable
           object (rope segment positions), for evaluation and figures only
  actions  float32 [N, A] (optional) the action taken at each frame (toward
           the next; a trajectory's last row is unused): trains only a
           low-level controller, never the local metric, graph or Phi
  meta     JSON string (source, layout, seed, step size, ...)

Frames of one trajectory are stored contiguously in increasing `t`, so the
frame that follows `i` in its trajectory is `i + 1` (see `next_index`).

Numpy only: this module never imports jax.
"""

from __future__ import annotations

import dataclasses
import json
import os

import zipfile
from typing import Any

import numpy as np

from p2v_jax import files

REQUIRED_KEYS = ("obs", "traj_id", "t")


class DataError(ValueError):
  """A dataset (or layout) file that cannot be used; message names the file."""


@dataclasses.dataclass(frozen=True)
class TrajectoryDataset:
  """Observation sequences; see the module docstring for shapes."""

  obs: np.ndarray
  traj_id: np.ndarray
  t: np.ndarray
  pos: np.ndarray | None = None
  segments: np.ndarray | None = None
  meta: dict[str, Any] = dataclasses.field(default_factory=dict)
  actions: np.ndarray | None = None

  def __post_init__(self):
    validate(self, source="<in-memory dataset>")

  @property
  def num_frames(self) -> int:
    return int(self.obs.shape[0])

  @property
  def is_image(self) -> bool:
    return self.obs.dtype == np.uint8

  def next_index(self) -> np.ndarray:
    """int32 [N]: index of the next frame of the same trajectory, or -1."""
    nxt = np.arange(1, self.num_frames + 1, dtype=np.int32)
    same = np.zeros(self.num_frames, bool)
    same[:-1] = self.traj_id[1:] == self.traj_id[:-1]
    nxt[~same] = -1
    return nxt

  def prev_index(self) -> np.ndarray:
    """int32 [N]: index of the previous frame of the same trajectory, or -1."""
    prv = np.arange(-1, self.num_frames - 1, dtype=np.int32)
    same = np.zeros(self.num_frames, bool)
    same[1:] = self.traj_id[1:] == self.traj_id[:-1]
    prv[~same] = -1
    return prv

  def select_trajectories(self, keep: np.ndarray) -> TrajectoryDataset:
    """The sub-dataset of frames whose trajectory id is in `keep`."""
    mask = np.isin(self.traj_id, keep)
    return TrajectoryDataset(
        obs=self.obs[mask], traj_id=self.traj_id[mask], t=self.t[mask],
        pos=None if self.pos is None else self.pos[mask],
        segments=None if self.segments is None else self.segments[mask],
        meta=dict(self.meta),
        actions=None if self.actions is None else self.actions[mask])

  def save(self, path: str | os.PathLike) -> None:
    """Writes the `.npz` atomically (temporary name, then rename)."""
    arrays = dict(obs=self.obs, traj_id=self.traj_id, t=self.t,
                  meta=np.asarray(json.dumps(self.meta)))
    if self.pos is not None:
      arrays["pos"] = self.pos
    if self.segments is not None:
      arrays["segments"] = self.segments
    if self.actions is not None:
      arrays["actions"] = self.actions
    atomic_savez(path, **arrays)

  @classmethod
  def load(cls, path: str | os.PathLike, *,
           map_frames: bool = False) -> TrajectoryDataset:
    """Loads and validates a dataset file; raises DataError naming the file.

    `map_frames`: image frames (uint8 `obs`) stay in the file, as a
    read-only memory map (`files.npz_memmap`), and are read only where
    indexed; states, and frames the archive compresses, are read whole.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
      raise DataError(f"{path}: dataset file does not exist")
    try:
      loaded = np.load(path, allow_pickle=False)
      if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise DataError(f"{path}: a single array (.npy), not an .npz "
                        "archive of named arrays")
      with loaded as f:
        mapped = files.npz_memmap(path, "obs") if map_frames else None
        if mapped is not None and mapped.dtype != np.uint8:
          mapped = None  # states are small: read them whole
        arrays = {k: f[k] for k in f.files
                  if mapped is None or k != "obs"}
        if mapped is not None:
          arrays["obs"] = mapped
    except ValueError as e:
      if "pickle" in str(e).lower():
        raise DataError(f"{path}: not an .npz of plain arrays (numpy would "
                        "need pickle to read it, which is refused)") from None
      raise DataError(f"{path}: not a readable .npz file ({e})") from None
    except (OSError, zipfile.BadZipFile, EOFError, KeyError) as e:
      raise DataError(f"{path}: not a readable .npz file, truncated or "
                      f"corrupt ({type(e).__name__}: {e})") from None
    missing = [k for k in REQUIRED_KEYS if k not in arrays]
    if missing:
      raise DataError(f"{path}: missing key(s) {missing}; found "
                      f"{sorted(arrays)}")
    meta = {}
    if "meta" in arrays:
      try:
        meta = json.loads(str(arrays["meta"]))
      except json.JSONDecodeError as e:
        raise DataError(f"{path}: 'meta' is not a JSON string ({e})") from None
    obj = object.__new__(cls)
    for k, v in dict(obs=arrays["obs"], traj_id=arrays["traj_id"],
                     t=arrays["t"], pos=arrays.get("pos"),
                     segments=arrays.get("segments"), meta=meta,
                     actions=arrays.get("actions")).items():
      object.__setattr__(obj, k, v)
    validate(obj, source=path)
    return obj


def validate(ds: TrajectoryDataset, source: str) -> None:
  """Checks dtypes, shapes, finiteness and trajectory order."""

  def fail(msg):
    raise DataError(f"{source}: {msg}")

  obs, traj_id, t, pos = ds.obs, ds.traj_id, ds.t, ds.pos
  for name, arr in (("obs", obs), ("traj_id", traj_id), ("t", t)):
    if not isinstance(arr, np.ndarray):
      fail(f"'{name}' is not a numpy array")
  if obs.ndim < 1 or obs.shape[0] == 0:
    fail(f"'obs' is empty (shape {obs.shape})")
  n = obs.shape[0]
  if obs.dtype == np.uint8:
    if obs.ndim not in (3, 4):
      fail(f"image 'obs' must be uint8 [N,H,W] or [N,H,W,C], got {obs.shape}")
  elif obs.ndim >= 3:
    nan = (" and contains NaN" if np.issubdtype(obs.dtype, np.floating)
           and np.isnan(obs).any() else "")
    fail(f"image 'obs' must be uint8 [N,H,W] or [N,H,W,C], got {obs.dtype} "
         f"{obs.shape}{nan}")
  elif obs.dtype == np.float32:
    if obs.ndim != 2:
      fail(f"state 'obs' must be float32 [N,D], got shape {obs.shape}")
    if not np.all(np.isfinite(obs)):
      bad = int(np.sum(~np.isfinite(obs).all(axis=1)))
      fail(f"'obs' contains NaN or inf in {bad} row(s)")
  else:
    fail(f"'obs' has dtype {obs.dtype}; expected float32 states or uint8 "
         "images")
  for name, arr in (("traj_id", traj_id), ("t", t)):
    if arr.dtype != np.int32:
      fail(f"'{name}' has dtype {arr.dtype}; expected int32")
    if arr.shape != (n,):
      fail(f"'{name}' has shape {arr.shape}; expected ({n},) to match 'obs'")
  if pos is not None:
    if pos.dtype != np.float32 or pos.shape != (n, 2):
      fail(f"'pos' must be float32 [{n}, 2], got {pos.dtype} {pos.shape}")
    if not np.all(np.isfinite(pos)):
      fail("'pos' contains NaN or inf")
  seg = ds.segments
  if seg is not None:
    if (not isinstance(seg, np.ndarray) or seg.dtype != np.float32
        or seg.ndim != 3 or seg.shape[0] != n or seg.shape[2] != 2):
      fail(f"'segments' must be float32 [{n}, S, 2], got "
           f"{getattr(seg, 'dtype', type(seg))} {getattr(seg, 'shape', '')}")
    if not np.all(np.isfinite(seg)):
      fail("'segments' contains NaN or inf")
  act = ds.actions
  if act is not None:
    if (not isinstance(act, np.ndarray) or act.dtype != np.float32
        or act.ndim != 2 or act.shape[0] != n):
      fail(f"'actions' must be float32 [{n}, A], got "
           f"{getattr(act, 'dtype', type(act))} {getattr(act, 'shape', '')}")
    if not np.all(np.isfinite(act)):
      fail("'actions' contains NaN or inf")
  if n > 1:
    same = traj_id[1:] == traj_id[:-1]
    if np.any(same & (t[1:] != t[:-1] + 1)):
      fail("frames of a trajectory must be contiguous with t increasing by 1")
    starts = np.concatenate([[0], np.nonzero(~same)[0] + 1])
    if len(np.unique(traj_id[starts])) != len(starts):
      fail("a trajectory id appears in two separate runs of frames")


def atomic_savez(path: str | os.PathLike, **arrays: np.ndarray) -> None:
  """np.savez, written atomically (files.savez)."""
  files.savez(path, **arrays)
