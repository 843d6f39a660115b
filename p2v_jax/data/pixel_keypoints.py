"""Pixel PointMaze: frame files, and the few-pixel reader they feed.

In OGBench's 64x64 top-down view the agent is a ball of 2-3 pixels: one
full-speed step changes 17 pixels of a medium frame and 7 of a large one,
so a network reading the whole picture would see almost nothing change.
`ForegroundKeypoints` reads only the pixels that differ from the scene's
static background: the background is the per-pixel median of training
frames (the camera and the maze never move, and the ball covers any one
pixel in far fewer than half the frames), and a frame's keypoint is the
centroid, in pixel units, of how much each pixel differs from it. This is
an observation-only statistic (no position, action or simulator state is
read), and it assumes what PointMaze's pixel view is: a fixed camera over a
static scene with one moving object. The local metric, graph, Phi and the
controller then learn from these keypoints as they do from states.

Frame files (written by data_gen.ogbench_pixels.write_pixel_dataset):
  observations uint8 [M, S, S, 3]  frames (every stride-th of each episode)
  actions      float32 [M, A]      the kept frames' actions
  terminals    bool [M]            True on each episode's last kept frame
  qpos         float32 [M, 2]      positions: ground truth, evaluation only
  frame_index  int64 [M], stride int64 []  where they came from
Numpy only; files load with allow_pickle=False.
"""

from __future__ import annotations

import dataclasses
import zipfile

import numpy as np

from p2v_jax import files
from p2v_jax.data import ogbench_files
from p2v_jax.data.dataset import DataError
from p2v_jax.data.ogbench_files import OGBenchData

REQUIRED = ("observations", "actions", "terminals")
# a pixel is foreground by as much as its largest channel differs from the
# background beyond this (of 255; data_gen.ogbench_pixels counts a pixel
# as changed past the same 8)
THRESHOLD = 8
BACKGROUND_FRAMES = 2000  # frames the median is taken over


def load_frames(path: str) -> tuple[np.ndarray, OGBenchData]:
  """Reads and checks one pixel dataset file.

  Returns:
    (frames uint8 [M, S, S, 3], the file's OGBenchData whose observations
    are an empty [M, 0] placeholder until `with_keypoints` fills them).

  Raises:
    DataError: one line naming the file and what is wrong with it.
  """
  def fail(msg):
    raise DataError(f"{path}: {msg}")

  arrays = ogbench_files.read_arrays(path, REQUIRED, ("qpos",),
                                     kind="a pixel dataset",
                                     plain="pixel datasets")
  frames, actions = arrays["observations"], arrays["actions"]
  if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
    fail(f"observations must be uint8 [M, S, S, 3] frames, got "
         f"{frames.dtype} {frames.shape}")
  n = len(frames)
  if n == 0:
    fail("empty (0 frames)")
  for key, value in arrays.items():
    if len(value) != n:
      fail(f"{key} has {len(value)} rows but observations has {n}")
  if actions.ndim != 2 or not np.all(np.isfinite(actions)):
    fail(f"actions must be finite [M, A], got shape {actions.shape}")
  terminals, episode, step = ogbench_files.episodes_of(path,
                                                       arrays["terminals"])
  qpos = arrays.get("qpos")
  data = OGBenchData(np.zeros((n, 0), np.float32),
                     actions.astype(np.float32), terminals,
                     None if qpos is None else qpos.astype(np.float32),
                     episode, step, path)
  return frames, data


def with_keypoints(data: OGBenchData, keypoints: np.ndarray) -> OGBenchData:
  """`data` with keypoints float32 [M, 2] as its observations."""
  if keypoints.shape != (len(data.actions), 2):
    raise ValueError(f"keypoints must be [{len(data.actions)}, 2], got "
                     f"{keypoints.shape}")
  return dataclasses.replace(data, observations=keypoints)


@dataclasses.dataclass(frozen=True)
class ForegroundKeypoints:
  """Frames -> the centroid of what differs from the static background.

  background: uint8 [S, S, 3]; threshold: grey levels (module docstring).
  """

  background: np.ndarray
  threshold: int = THRESHOLD

  @classmethod
  def fit(cls, frames: np.ndarray, threshold: int = THRESHOLD,
          max_frames: int = BACKGROUND_FRAMES, seed: int = 0
          ) -> ForegroundKeypoints:
    """The per-pixel median of up to `max_frames` frames (uint8
    [M, S, S, 3]), drawn without replacement with `seed`."""
    _check_frames(frames)
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(len(frames), min(max_frames, len(frames)),
                              replace=False))
    background = np.median(frames[pick], axis=0).round().astype(np.uint8)
    return cls(background, int(threshold))

  def weights(self, frames: np.ndarray) -> np.ndarray:
    """float32 [B, S, S]: how far each pixel is foreground (0: background)."""
    _check_frames(frames)
    if frames.shape[1:] != self.background.shape:
      raise ValueError(f"frames are {frames.shape[1:]} but the background "
                       f"is {self.background.shape}")
    diff = np.abs(frames.astype(np.int16) - self.background.astype(np.int16))
    return np.maximum(diff.max(axis=-1) - self.threshold, 0).astype(
        np.float32)

  def __call__(self, frames: np.ndarray) -> np.ndarray:
    """float32 [B, 2] (row, column) foreground centroids, pixel units.

    Raises:
      ValueError: a frame with no foreground pixel (nothing moved into
        view: not a frame of this scene, or the agent is out of view).
    """
    w = self.weights(frames)
    total = w.sum(axis=(1, 2))
    empty = np.nonzero(total <= 0)[0]
    if len(empty):
      raise ValueError(f"{len(empty)} frame(s) show nothing but the "
                       f"background (first: frame {empty[0]})")
    size = w.shape[1]
    grid = np.arange(size, dtype=np.float32)
    rows = (w.sum(axis=2) @ grid) / total
    cols = (w.sum(axis=1) @ grid) / total
    return np.stack([rows, cols], axis=1).astype(np.float32)

  def save(self, path: str) -> None:
    files.savez(path, background=self.background,
                threshold=np.asarray(self.threshold, np.int64))

  @classmethod
  def load(cls, path: str) -> ForegroundKeypoints:
    try:
      with np.load(path, allow_pickle=False) as f:
        return cls(f["background"], int(f["threshold"]))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
      raise DataError(f"{path}: not a keypoint background file ({e})"
                      ) from None


def _check_frames(frames: np.ndarray) -> None:
  if (frames.dtype != np.uint8 or frames.ndim != 4
      or frames.shape[-1] != 3 or frames.shape[1] != frames.shape[2]):
    raise ValueError(f"frames must be uint8 [B, S, S, 3], got "
                     f"{frames.dtype} {frames.shape}")
