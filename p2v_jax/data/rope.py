"""Loaders for the real rope data (Nair et al. ICRA'17, reused by Plan2Vec).

Two on-disk forms (see shared/reference/peers-and-datasets.md §2.1 and
original-implementation.md §6.1); both become a TrajectoryDataset of grey
uint8 frames [N, H, W] with traj_id / t int32 and no `pos` (the real data has
no ground truth):

* The release layout (`load_release`): a root folder of run folders, each
  holding image files plus `actions.npy` with one row per image. Our reading
  of the last column, from thanard/causal-infogan `dataset.py` (which takes
  `resets = 1 - actions[:, -1]` and forms a k-step pair (i, i + k) only when
  `resets[i:i + k]` are all 0, after forcing the last row of every run to 0):
  actions[i, -1] == 1 means frame i + 1 continues frame i's trajectory, 0
  means a break after frame i. The flag of a run's last row is ignored: runs
  never continue into each other. Images are ordered by the numbers in their
  names (natural order: img_2 before img_10), then converted with PIL
  convert('L') and resized to image_size x image_size (bilinear; non-square
  images are squashed, as the original pipelines did).
* The legacy repack (`load_legacy_npy`): one .npy holding an object array of
  trajectories, each uint8 [T, 64, 64, 1], as read by the original Plan2Vec
  code (`new_rope.npy`). Object arrays are pickled, and unpickling can run
  arbitrary code, so it is refused unless the caller opts in with
  allow_pickle=True. A plain (non-object) uint8 [K, T, H, W, 1] array of
  equal-length trajectories needs no pickle and always loads.

Every bad input raises DataError whose message starts with the offending
path. Numpy and pillow only: this module never imports jax.
"""

from __future__ import annotations

from collections.abc import Sequence
import os
import re

import numpy as np
from PIL import Image

from p2v_jax.data.dataset import DataError, TrajectoryDataset

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".ppm", ".pgm", ".tif",
                    ".tiff", ".webp")
ACTIONS_FILE = "actions.npy"
LAYOUTS = ("release", "legacy_npy")
_PICKLE_OPT_IN = ("pass allow_pickle=True (--allow_pickle for "
                  "experiments.convert_rope) only if you trust the file")


def natural_key(name: str) -> tuple:
  """Sort key that orders the numbers inside a name numerically."""
  parts = re.split(r"(\d+)", name.lower())
  return tuple(int(p) if i % 2 else p for i, p in enumerate(parts))


def _is_image(name: str) -> bool:
  return (not name.startswith(".")
          and os.path.splitext(name)[1].lower() in IMAGE_EXTENSIONS)


def load_image(path: str, image_size: int) -> np.ndarray:
  """One image file as grey uint8 [image_size, image_size].

  Raises:
    DataError: the file cannot be decoded completely (missing, not an
      image, truncated).
  """
  try:
    with Image.open(path) as image:
      # For JPEGs, decode at the smallest scale that is still >= the target
      # (much faster; a no-op for other formats).
      image.draft("L", (image_size, image_size))
      grey = image.convert("L")
    if grey.size != (image_size, image_size):
      grey = grey.resize((image_size, image_size),
                         Image.Resampling.BILINEAR)
    return np.asarray(grey, dtype=np.uint8)
  except (OSError, SyntaxError, ValueError, Image.DecompressionBombError) as e:
    detail = " ".join(str(e).split()) or "no details"
    raise DataError(f"{path}: unreadable or truncated image "
                    f"({type(e).__name__}: {detail})") from None


def _load_actions(path: str, n_images: int, run: str) -> np.ndarray:
  """The continuation flags of one run: bool [T] (True: next continues)."""
  if not os.path.isfile(path):
    raise DataError(f"{path}: missing; every run folder needs {ACTIONS_FILE} "
                    f"with one row per image ({n_images} images in {run})")
  try:
    actions = np.load(path, allow_pickle=False)
  except ValueError as e:
    if "pickle" in str(e).lower():
      raise DataError(f"{path}: holds pickled data, which is refused; "
                      "expected a plain numeric [T, A] array") from None
    raise DataError(f"{path}: not a readable .npy file ({e})") from None
  except (OSError, EOFError) as e:
    raise DataError(f"{path}: not a readable .npy file, truncated or corrupt "
                    f"({type(e).__name__}: {e})") from None
  if isinstance(actions, np.lib.npyio.NpzFile):
    actions.close()
    raise DataError(f"{path}: an .npz archive, not a single .npy array")
  if (actions.ndim != 2 or actions.shape[1] < 1
      or not (np.issubdtype(actions.dtype, np.floating)
              or np.issubdtype(actions.dtype, np.integer)
              or actions.dtype == np.bool_)):
    raise DataError(f"{path}: expected a numeric [T, A] array whose last "
                    f"column is the continuation flag, got {actions.dtype} "
                    f"{actions.shape}")
  if len(actions) != n_images:
    raise DataError(f"{path}: {len(actions)} rows, but {run} has {n_images} "
                    "images (one row per image expected)")
  flag = actions[:, -1].astype(np.float64)
  bad = ~np.isin(flag, (0.0, 1.0))
  if np.any(bad):
    row = int(np.argmax(bad))
    raise DataError(f"{path}: the last column (continuation flag) must be 0 "
                    f"or 1; row {row} has {actions[row, -1]!r}")
  return flag == 1.0


def _trajectory_ids(continues: np.ndarray, first: int) -> np.ndarray:
  """int32 [T]: ids from `first`, a new one after every break."""
  breaks = ~continues[:-1]
  return (first + np.concatenate([[0], np.cumsum(breaks)])).astype(np.int32)


def _steps(traj_id: np.ndarray) -> np.ndarray:
  """int32 [N]: the index of each frame within its (contiguous) trajectory."""
  n = len(traj_id)
  starts = np.ones(n, bool)
  starts[1:] = traj_id[1:] != traj_id[:-1]
  start_index = np.maximum.accumulate(np.where(starts, np.arange(n), 0))
  return (np.arange(n) - start_index).astype(np.int32)


def _listdir(folder: str) -> list[str]:
  try:
    return os.listdir(folder)
  except OSError as e:
    raise DataError(f"{folder}: cannot list the folder "
                    f"({e.strerror})") from None


def load_release(root: str | os.PathLike,
                 image_size: int = 64) -> TrajectoryDataset:
  """The release layout (module docstring) as a TrajectoryDataset.

  Args:
    root: folder of run folders. A run folder is a sub-folder (not hidden)
      holding image files or actions.npy; other sub-folders and files are
      ignored. Runs are taken in natural order of their names.
    image_size: frame side S in pixels.

  Returns:
    TrajectoryDataset: obs uint8 [N, S, S], traj_id int32 [N] (0, 1, ... in
    order of appearance; a run holds one trajectory per break + 1), t int32
    [N], no pos; meta with source "rope_release", the root and the runs.

  Raises:
    DataError: missing folder, no runs, a run without actions.npy, an
      unreadable or truncated image, actions.npy of the wrong shape, dtype or
      length, a flag other than 0/1, or no frames at all.
  """
  root = os.fspath(root)
  if image_size < 1:
    raise ValueError(f"image_size must be >= 1, got {image_size}")
  if not os.path.isdir(root):
    what = "is not a folder" if os.path.exists(root) else "does not exist"
    raise DataError(f"{root}: rope release folder {what}")
  runs = []
  for name in sorted(_listdir(root), key=natural_key):
    folder = os.path.join(root, name)
    if name.startswith(".") or not os.path.isdir(folder):
      continue
    files = _listdir(folder)
    images = sorted((f for f in files if _is_image(f)), key=natural_key)
    if images or ACTIONS_FILE in files:
      runs.append((name, folder, images))
  if not runs:
    raise DataError(f"{root}: no run folders (sub-folders with image files "
                    f"and {ACTIONS_FILE}) found")
  frames, traj_ids, run_names = [], [], []
  next_id = 0
  for name, folder, images in runs:
    continues = _load_actions(os.path.join(folder, ACTIONS_FILE),
                              len(images), folder)
    if not images:
      continue
    frames.extend(load_image(os.path.join(folder, f), image_size)
                  for f in images)
    ids = _trajectory_ids(continues, next_id)
    traj_ids.append(ids)
    next_id = int(ids[-1]) + 1
    run_names.append(name)
  if not frames:
    raise DataError(f"{root}: the run folders hold no images (empty result)")
  traj_id = np.concatenate(traj_ids)
  meta = dict(source="rope_release", root=os.path.abspath(root),
              runs=run_names, image_size=int(image_size),
              continuation="actions[i, -1] == 1: frame i + 1 continues "
                           "frame i; 0: break; runs never continue")
  return TrajectoryDataset(obs=np.stack(frames), traj_id=traj_id,
                           t=_steps(traj_id), meta=meta)


def _stacked(obj, path: str) -> list[np.ndarray]:
  """The trajectories of a loaded legacy file, each uint8 [T, H, W]."""
  if isinstance(obj, np.ndarray) and obj.dtype != object:
    if obj.dtype != np.uint8 or obj.ndim != 5 or obj.shape[-1] != 1:
      raise DataError(f"{path}: expected an object array of trajectories or "
                      f"uint8 [K, T, H, W, 1], got {obj.dtype} {obj.shape}")
    return [traj[..., 0] for traj in obj]
  if isinstance(obj, np.ndarray):
    if obj.ndim != 1:
      raise DataError(f"{path}: expected a 1-D object array of trajectories, "
                      f"got shape {obj.shape}")
    items: Sequence = list(obj)
  elif isinstance(obj, (list, tuple)):
    items = obj
  else:
    raise DataError(f"{path}: expected an array of trajectories, got "
                    f"{type(obj).__name__}")
  trajectories = []
  for k, traj in enumerate(items):
    if (not isinstance(traj, np.ndarray) or traj.dtype != np.uint8
        or traj.ndim not in (3, 4) or (traj.ndim == 4 and traj.shape[-1] != 1)):
      raise DataError(
          f"{path}: trajectory {k} is {getattr(traj, 'dtype', type(traj))} "
          f"{getattr(traj, 'shape', '')}; expected uint8 [T, H, W, 1]")
    frames = traj[..., 0] if traj.ndim == 4 else traj
    if trajectories and frames.shape[1:] != trajectories[0].shape[1:]:
      raise DataError(f"{path}: trajectory {k} has frames of "
                      f"{frames.shape[1:]}, trajectory 0 of "
                      f"{trajectories[0].shape[1:]}")
    trajectories.append(frames)
  return trajectories


def load_legacy_npy(path: str | os.PathLike,
                    allow_pickle: bool = False) -> TrajectoryDataset:
  """The original Plan2Vec rope repack (module docstring).

  Args:
    path: the .npy file.
    allow_pickle: unpickle an object array. Only for trusted files:
      unpickling can run arbitrary code.

  Returns:
    TrajectoryDataset: obs uint8 [N, H, W] (trajectories concatenated in
    file order, empty ones skipped), traj_id int32 [N] (0, 1, ...), t int32
    [N], no pos; meta with source "rope_legacy_npy".

  Raises:
    DataError: missing or unreadable file, a pickled file without
      allow_pickle, trajectories of the wrong dtype or shape, no frames.
  """
  path = os.fspath(path)
  if not os.path.isfile(path):
    what = "is not a file" if os.path.exists(path) else "does not exist"
    raise DataError(f"{path}: legacy rope .npy {what}")
  try:
    try:
      obj = np.load(path, allow_pickle=False)
    except ValueError as e:
      if "pickle" not in str(e).lower():
        raise
      if not allow_pickle:
        raise DataError(
            f"{path}: is a pickled object array; unpickling can run "
            f"arbitrary code, so it is refused: {_PICKLE_OPT_IN}") from None
      # latin1 also reads Python 2 pickles of numpy arrays.
      obj = np.load(path, allow_pickle=True, encoding="latin1")
  except DataError:
    raise
  except Exception as e:  # noqa: BLE001  pylint: disable=broad-except
    # Unpickling a damaged file can raise almost anything.
    detail = " ".join(str(e).split()) or "no details"
    raise DataError(f"{path}: not a readable .npy file, truncated or corrupt "
                    f"({type(e).__name__}: {detail})") from None
  if isinstance(obj, np.lib.npyio.NpzFile):
    obj.close()
    raise DataError(f"{path}: an .npz archive, not a legacy .npy (an .npz "
                    "of ours loads with TrajectoryDataset.load)")
  trajectories = [t for t in _stacked(obj, path) if len(t)]
  if not trajectories:
    raise DataError(f"{path}: no frames in any trajectory (empty result)")
  lengths = np.array([len(t) for t in trajectories])
  traj_id = np.repeat(np.arange(len(lengths), dtype=np.int32), lengths)
  meta = dict(source="rope_legacy_npy", path=os.path.abspath(path),
              n_trajectories=len(lengths), lengths=lengths.tolist())
  return TrajectoryDataset(obs=np.concatenate(trajectories),
                           traj_id=traj_id, t=_steps(traj_id), meta=meta)


def detect_layout(src: str | os.PathLike) -> str:
  """'release' for a folder, 'legacy_npy' otherwise."""
  return "release" if os.path.isdir(os.fspath(src)) else "legacy_npy"


def convert_legacy(src: str | os.PathLike, dst: str | os.PathLike,
                   allow_pickle: bool = False) -> TrajectoryDataset:
  """load_legacy_npy(src), written atomically to dst (.npz); returns it."""
  dataset = load_legacy_npy(src, allow_pickle=allow_pickle)
  dataset.save(dst)
  return dataset


def convert(src: str | os.PathLike, dst: str | os.PathLike,
            layout: str | None = None, allow_pickle: bool = False,
            image_size: int = 64) -> TrajectoryDataset:
  """Either layout to our .npz (written atomically, only when it loaded).

  Args:
    src: release folder or legacy .npy file.
    dst: output .npz path.
    layout: "release", "legacy_npy" or None (detect_layout).
    allow_pickle: see load_legacy_npy.
    image_size: see load_release (the legacy frames are kept as they are).

  Returns:
    The dataset written.

  Raises:
    DataError: bad input (see the loaders) or dst is a folder; nothing is
      written then.
  """
  if os.path.isdir(os.fspath(dst)):
    raise DataError(f"{os.fspath(dst)}: is a folder; the output must be an "
                    ".npz file path")
  layout = detect_layout(src) if layout is None else layout
  if layout == "release":
    dataset = load_release(src, image_size=image_size)
  elif layout == "legacy_npy":
    dataset = load_legacy_npy(src, allow_pickle=allow_pickle)
  else:
    raise ValueError(f"unknown layout {layout!r}; expected one of {LAYOUTS}")
  dataset.save(dst)
  return dataset
