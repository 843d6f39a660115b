"""OGBench dataset files: read, check, and view as a TrajectoryDataset.

OGBench's format (its `data_gen_scripts`, and the official downloads): one
`.npz` per dataset, `<name>-val.npz` beside it, holding
  observations float32 [T, D] (PointMaze states: D = 2, the point's x, y)
  actions      float32 [T, A]
  terminals    bool or 0/1 [T]   True on the last frame of each episode
  qpos, qvel   float32 [T, .]    (optional) simulator state: ground truth
Episodes are stored back to back. Numpy only; files load with
allow_pickle=False.

The Plan2Vec pieces never see `actions` or `qpos`: `to_trajectories` keeps
observations (subsampled to the node set) for the local metric, graph and
Phi, and `pos` (= qpos x, y) for evaluation and figures only. Actions train
the low-level controller alone (p2v_jax/controller.py).
"""

from __future__ import annotations

import dataclasses
import os
import zipfile

import numpy as np

from p2v_jax.data.dataset import DataError, TrajectoryDataset

DEFAULT_DATA_DIR = "~/.ogbench/data"  # OGBench's standard data directory
REQUIRED = ("observations", "actions", "terminals")


@dataclasses.dataclass(frozen=True)
class OGBenchData:
  """A dataset file's arrays, checked. `episode` int32 [T], `step` [T]."""

  observations: np.ndarray
  actions: np.ndarray
  terminals: np.ndarray
  qpos: np.ndarray | None
  episode: np.ndarray
  step: np.ndarray
  path: str

  @property
  def num_episodes(self) -> int:
    return int(self.episode[-1]) + 1 if len(self.episode) else 0


def default_path(name: str, data_dir: str = DEFAULT_DATA_DIR) -> str:
  return os.path.join(os.path.expanduser(data_dir), f"{name}.npz")


def val_path(path: str) -> str:
  if not path.endswith(".npz"):
    raise DataError(f"{path}: an OGBench dataset file must end in .npz")
  return path[:-len(".npz")] + "-val.npz"


def read_arrays(path: str, required: tuple[str, ...],
                optional: tuple[str, ...] = (),
                kind: str = "an OGBench dataset",
                plain: str = "OGBench files") -> dict[str, np.ndarray]:
  """The `required` (and present `optional`) arrays of one `.npz`, read
  with allow_pickle=False. DataError (one line, naming the file): absent,
  not a zip, a required key missing (the file is not `kind`), pickled
  objects (`plain` are plain arrays), unreadable."""
  def fail(msg):
    raise DataError(f"{path}: {msg}")

  if not os.path.exists(path):
    fail("no such file")
  with open(path, "rb") as raw:
    if raw.read(4) != b"PK\x03\x04":
      fail("not an .npz file (no zip header)")
  try:
    with np.load(path, allow_pickle=False) as f:
      missing = [k for k in required if k not in f.files]
      if missing:
        fail(f"not {kind}: missing {missing} (has {f.files})")
      return {k: f[k] for k in (*required, *optional) if k in f.files}
  except DataError:
    raise
  except ValueError as e:
    if "pickle" in str(e).lower():
      fail(f"holds pickled objects; {plain} are plain arrays")
    fail(f"unreadable .npz ({e})")
  except (OSError, zipfile.BadZipFile, EOFError) as e:
    fail(f"unreadable .npz ({type(e).__name__}: {e})")
  raise AssertionError("unreachable")


def episodes_of(path: str, terminals: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(terminals bool [T], episode int32 [T], step int32 [T]) of episodes
  stored back to back; DataError when terminals is not a [T] 0/1 array
  ending in 1."""
  if terminals.ndim != 1 or not np.all((terminals == 0) | (terminals == 1)):
    raise DataError(f"{path}: terminals must be a [T] array of 0/1 (or "
                    "bool)")
  terminals = terminals.astype(bool)
  if not terminals[-1]:
    raise DataError(f"{path}: the last frame is not marked terminal (a "
                    "truncated file?)")
  episode = np.concatenate([[0], np.cumsum(terminals[:-1])]).astype(np.int32)
  starts = np.concatenate([[0], np.nonzero(terminals[:-1])[0] + 1])
  step = (np.arange(len(terminals)) - starts[episode]).astype(np.int32)
  return terminals, episode, step


def load(path: str) -> OGBenchData:
  """Reads and checks one OGBench `.npz`; DataError names file and fault."""
  def fail(msg):
    raise DataError(f"{path}: {msg}")

  arrays = read_arrays(path, REQUIRED, ("qpos",))
  obs, actions = arrays["observations"], arrays["actions"]
  n = len(obs)
  if obs.ndim != 2 or not np.issubdtype(obs.dtype, np.floating):
    fail(f"observations must be float [T, D] states, got {obs.dtype} "
         f"{obs.shape}")
  for key, value in arrays.items():
    if len(value) != n:
      fail(f"{key} has {len(value)} rows but observations has {n}")
  if n == 0:
    fail("empty (0 frames)")
  if actions.ndim != 2:
    fail(f"actions must be [T, A], got shape {actions.shape}")
  for key in ("observations", "actions", "qpos"):
    if key in arrays and not np.all(np.isfinite(arrays[key])):
      fail(f"{key} holds NaN or inf")
  terminals, episode, step = episodes_of(path, arrays["terminals"])
  qpos = arrays.get("qpos")
  return OGBenchData(obs.astype(np.float32), actions.astype(np.float32),
                     terminals, None if qpos is None else
                     qpos.astype(np.float32), episode, step, path)


def first_episodes(data: OGBenchData, episodes: int) -> OGBenchData:
  """The first `episodes` episodes (all when <= 0 or more than there are)."""
  if episodes <= 0 or episodes >= data.num_episodes:
    return data
  keep = data.episode < episodes
  return dataclasses.replace(
      data, observations=data.observations[keep],
      actions=data.actions[keep], terminals=data.terminals[keep],
      qpos=None if data.qpos is None else data.qpos[keep],
      episode=data.episode[keep], step=data.step[keep])


def node_frames(data: OGBenchData, stride: int) -> np.ndarray:
  """Indices of the node set: every `stride`-th frame of each episode."""
  if stride < 1:
    raise ValueError(f"node stride must be >= 1, got {stride}")
  return np.nonzero(data.step % stride == 0)[0]


def to_trajectories(data: OGBenchData, stride: int,
                    name: str = "") -> TrajectoryDataset:
  """The node set as a TrajectoryDataset: obs [M, D], traj_id = episode,
  t = step // stride (consecutive nodes of an episode are `stride` frames
  apart), pos = qpos[:, :2] (ground truth; evaluation only)."""
  rows = node_frames(data, stride)
  pos = (data.qpos[rows, :2] if data.qpos is not None
         else data.observations[rows, :2])
  return TrajectoryDataset(
      obs=data.observations[rows], traj_id=data.episode[rows],
      t=(data.step[rows] // stride).astype(np.int32), pos=pos,
      meta=dict(source="ogbench", dataset=name, file=data.path,
                node_stride=stride, frames=len(data.observations)))
