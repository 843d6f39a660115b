r"""OGBench PointMaze as 64x64 RGB pixels: one renderer for data and eval.

OGBench's maze env with ob_type='pixels' recolours the floor texture
'grid' so that position is visible (red grows with the texture row, green
with the column, blue 128), greys the walls, drops the target, the torso
light and the global light's ambient, and renders through one
mujoco.Renderer from a custom top-down MjvCamera (lookat the maze centre,
distance 5 * (cols - 2), elevation -90). `PixelRenderer` takes that model and
camera from an OGBench env built once (so they are OGBench's own, not a
copy of its code), and renders frames for agent positions on a private
MjData with one reused mujoco.Renderer, reflections off.

THE CONTRACT: `PixelRenderer` (or `render_positions`, which wraps it) is
the only way to make PointMaze pixel frames in this project. Dataset
frames (`write_pixel_dataset`) and evaluation frames (the agent's
observation and goal images during closed-loop episodes) must both come
from it, so a policy never sees two renderings of one state.

Why shadows stay on. Switching them off does NOT just drop the ball's
shadow: with shadows on, mjr_render draws each shadow-casting light (here
the global light) in an additive pass of its own, so the floor gets
headlight + global light summed past OpenGL's per-pass clamp; in one pass
the lit colour saturates at the texture colour and the floor comes out
about 1.57x darker (data_gen.ogbench_pixels_compare measures it). So we keep
OGBench's passes and shrink only what makes them slow on a CPU: the
shadow map, SHADOW_SIZE^2 texels instead of OGBench's 4096^2. What differs
then is a pixel or two of the ball's shadow (the light shines straight
down; the perspective camera sees a sliver of floor under the ball's
near side).

Also here: `write_pixel_dataset` (an OGBench state dataset -> every
stride-th frame of each episode as pixels) and its CLI:

  python -m data_gen.ogbench_pixels --dataset=pointmaze-medium-navigate-v0 \
      --stride=10 --out=F.npz [--src=~/.ogbench/data/<dataset>.npz] \
      [--max_episodes=200]

The comparison with OGBench's own renderer and the ball's footprint are in
data_gen.ogbench_pixels_compare.
"""

from __future__ import annotations

import copy
import os
import sys
import time
from typing import Self

from absl import app
from absl import flags
import numpy as np

from data_gen import render  # sets MUJOCO_GL; before mujoco, see render
import mujoco  # pylint: disable=g-bad-import-order,wrong-import-order

from data_gen import ogbench_maze
from p2v_jax import files
from p2v_jax.data import ogbench_files

IMAGE_SIZE = 64  # OGBench's pixel observations
# Shadow map side (OGBench's model: 4096, most of its render time here).
SHADOW_SIZE = 512
# A pixel has changed when one channel moved by more than this (of 255).
CHANGE_THRESHOLD = 8
PROGRESS_SECONDS = 10.0
_WRITER_CHUNK = 128  # frames per render call in write_pixel_dataset
# Where the ball goes for a frame without it: far outside the view.
_OFF_VIEW_XY = (1.0e3, 1.0e3)


def maze_of(name: str) -> str:
  """'pointmaze-large-navigate-v0' or 'large' -> 'large'; ValueError else."""
  if name in ogbench_maze.MAZES:
    return name
  maze, _ = ogbench_maze.parse_name(name)
  return maze


def make_pixel_env(name: str, image_size: int = IMAGE_SIZE):
  """OGBench's PointMaze env with ob_type='pixels' (unwrapped: no time
  limit), for a dataset or maze name. Builds its own GL context."""
  maze = maze_of(name)
  import gymnasium  # pylint: disable=import-outside-toplevel
  import ogbench  # pylint: disable=import-outside-toplevel,unused-import  # noqa: F401  registers the envs
  env = gymnasium.make(f"pointmaze-{maze}-v0", ob_type="pixels",
                       width=image_size, height=image_size)
  return env.unwrapped


def make_state_env(name: str):
  """OGBench's PointMaze env with state observations (unwrapped). Its
  physics is the pixel env's: the two models differ in visuals only."""
  maze = maze_of(name)
  import gymnasium  # pylint: disable=import-outside-toplevel
  import ogbench  # pylint: disable=import-outside-toplevel,unused-import  # noqa: F401
  return gymnasium.make(f"pointmaze-{maze}-v0").unwrapped


def _close_env(env) -> None:
  """Closes an OGBench maze env and the renderer it opened for pixels
  (env.close() leaves that one to the garbage collector)."""
  if getattr(env, "custom_renderer", None) is not None:
    env.custom_renderer.close()
    env.custom_renderer = None
  env.close()


def _check_xy(xy: np.ndarray) -> np.ndarray:
  xy = np.asarray(xy, dtype=np.float64)
  if xy.ndim != 2 or xy.shape[1] != 2:
    raise ValueError(f"xy must be [B, 2] agent positions, got shape "
                     f"{xy.shape}")
  if not np.all(np.isfinite(xy)):
    raise ValueError("xy holds NaN or inf")
  return xy


class PixelRenderer:
  """OGBench PointMaze pixel frames for agent positions.

  Use as a context manager (or call close) to free the GL context.

  Attributes:
    maze: 'medium', 'large', 'giant' or 'teleport'.
    image_size: side S of the square frames, in pixels.
    maze_map: int [rows, cols] OGBench's maze map (1 = wall).
    ball_height: z of the ball's centre in the world.
  """

  def __init__(self, name: str, image_size: int = IMAGE_SIZE,
               shadow_size: int = SHADOW_SIZE, shadows: bool = True):
    """Builds OGBench's pixel env once, keeps its model and camera.

    Args:
      name: an OGBench PointMaze dataset name
        ('pointmaze-medium-navigate-v0') or a maze ('medium').
      image_size: frame side S in pixels (OGBench's is 64).
      shadow_size: shadow map side in texels (OGBench's model: 4096).
      shadows: False renders one pass without shadows: faster, but the
        floor is darker than OGBench's (module docstring); for
        comparison only.

    Raises:
      ValueError: not a PointMaze name, or image_size / shadow_size < 1.
      render.RenderError: no offscreen GL context.
    """
    if image_size < 1 or shadow_size < 1:
      raise ValueError(f"image_size and shadow_size must be >= 1, got "
                       f"{image_size} and {shadow_size}")
    self.maze = maze_of(name)
    self.image_size = int(image_size)
    self.shadows = bool(shadows)
    env = make_pixel_env(self.maze, self.image_size)
    try:
      # A private copy: the env's model (with the recoloured floor already
      # in its texture data) may be changed by whoever holds the env.
      self._model = copy.deepcopy(env.model)
      self._camera = mujoco.MjvCamera()
      for field in ("type", "lookat", "distance", "azimuth", "elevation",
                    "orthographic", "trackbodyid", "fixedcamid"):
        setattr(self._camera, field, copy.copy(getattr(env.custom_camera,
                                                       field)))
      self.maze_map = np.array(env.maze_map)
    finally:
      _close_env(env)
    visual = self._model.vis.global_
    visual.offwidth = max(visual.offwidth, self.image_size)
    visual.offheight = max(visual.offheight, self.image_size)
    self._model.vis.quality.shadowsize = int(shadow_size)  # read once, here
    self._data = mujoco.MjData(self._model)
    self._renderer = render.open_renderer(
        self._model, self.image_size, self.image_size, keep_skybox=True)
    self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(
        self.shadows)
    ball = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_GEOM,
                             "pointbody")
    self._place(np.zeros(2))
    self.ball_height = float(self._data.geom_xpos[ball, 2])
    self._renderer.update_scene(self._data, self._camera)
    scene = self._renderer.scene
    # The camera does not move; its pose for projecting points is fixed.
    self._gl_camera = mujoco.mjv_averageCamera(scene.camera[0],
                                               scene.camera[1])

  def render(self, xy: np.ndarray) -> np.ndarray:
    """One frame per agent position.

    Args:
      xy: float [B, 2] agent positions (= PointMaze qpos; B may be 0).

    Returns:
      uint8 [B, S, S, 3] RGB frames; row 0 is the top of the image
      (+y in the world points up, +x right).
    """
    xy = _check_xy(xy)
    frames = np.empty((len(xy), self.image_size, self.image_size, 3),
                      np.uint8)
    render.render_poses(self._renderer, self._data, self._camera, xy,
                        self._place, frames)
    return frames

  def pixel_of(self, xyz: np.ndarray) -> np.ndarray:
    """Where world points appear in a frame.

    Args:
      xyz: float [N, 3] world points (the ball's centre: x, y,
        ball_height).

    Returns:
      float [N, 2] (row, column) in pixel units; pixel (i, j)'s centre is
      at (i, j).
    """
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    cam = self._gl_camera
    forward = np.asarray(cam.forward, np.float64)
    up = np.asarray(cam.up, np.float64)
    right = np.cross(forward, up)
    rel = xyz - np.asarray(cam.pos, np.float64)
    depth = rel @ forward
    near = cam.frustum_near
    x_near = (rel @ right) * near / depth
    y_near = (rel @ up) * near / depth
    top, bottom = cam.frustum_top, cam.frustum_bottom
    # MuJoCo widens the frustum to the viewport's aspect (square here).
    half_width = 0.5 * (top - bottom)
    left = cam.frustum_center - half_width
    size = self.image_size
    column = (x_near - left) / (2 * half_width) * size - 0.5
    row = (top - y_near) / (top - bottom) * size - 0.5
    return np.stack([row, column], axis=-1)

  def ball_pixel(self, xy: np.ndarray) -> np.ndarray:
    """float [B, 2] (row, column) of the ball's centre for positions
    xy [B, 2]."""
    xy = _check_xy(xy)
    z = np.full((len(xy), 1), self.ball_height)
    return self.pixel_of(np.concatenate([xy, z], axis=1))

  def _place(self, position: np.ndarray) -> None:
    self._data.qpos[:] = position
    # mj_kinematics places bodies and geoms; mj_camlight moves cameras and
    # lights. Without the latter the frame is stale.
    mujoco.mj_kinematics(self._model, self._data)
    mujoco.mj_camlight(self._model, self._data)

  def close(self) -> None:
    """Frees the GL context; render may not be called afterwards."""
    self._renderer.close()

  def __enter__(self) -> Self:
    return self

  def __exit__(self, *exc_info) -> None:
    self.close()


def render_positions(dataset_or_maze_name: str, xy: np.ndarray,
                     image_size: int = IMAGE_SIZE) -> np.ndarray:
  """uint8 [B, S, S, 3] frames of agent positions xy float [B, 2], by a
  `PixelRenderer` opened and closed for this call (keep one open to
  render many batches: opening costs seconds)."""
  with PixelRenderer(dataset_or_maze_name, image_size) as renderer:
    return renderer.render(xy)


class PixelObservations:
  """An OGBench PointMaze env whose observations are encoded frames.

  Each observation (and the goal in reset's info["goal"]) is the frame
  `renderer` draws of the simulator's position, passed through `encode`
  (uint8 [B, S, S, 3] -> float [B, D]; e.g.
  p2v_jax.data.pixel_keypoints.ForegroundKeypoints). Everything else
  (reset options, step limit, success, `unwrapped`) is the wrapped env's.
  Many of these may share one renderer: frames are drawn one at a time.
  """

  def __init__(self, env, renderer: PixelRenderer, encode):
    self.env = env
    self.renderer = renderer
    self.encode = encode

  @property
  def unwrapped(self):
    return self.env.unwrapped

  def observe(self, xy: np.ndarray) -> np.ndarray:
    """float32 [D]: the encoded frame of one position xy [2]."""
    frame = self.renderer.render(np.asarray(xy, np.float64)[None, :2])
    return np.asarray(self.encode(frame)[0], np.float32)

  def reset(self, **kwargs):
    _, info = self.env.reset(**kwargs)
    u = self.env.unwrapped
    info = dict(info, goal=self.observe(u.cur_goal_xy))
    return self.observe(u.get_xy()), info

  def step(self, action):
    _, reward, terminated, truncated, info = self.env.step(action)
    return (self.observe(self.env.unwrapped.get_xy()), reward, terminated,
            truncated, info)

  def close(self) -> None:
    self.env.close()


def changed_pixels(a: np.ndarray, b: np.ndarray) -> np.ndarray:
  """bool [..., S, S]: pixels of uint8 frames a, b [..., S, S, 3] whose
  largest channel difference exceeds CHANGE_THRESHOLD."""
  diff = np.abs(a.astype(np.int16) - b.astype(np.int16)).max(axis=-1)
  return diff > CHANGE_THRESHOLD


def _infer_dataset(src_path: str) -> str:
  base = os.path.basename(src_path)
  base = base.removesuffix(".npz").removesuffix("-val")
  try:
    maze_of(base)
  except ValueError:
    raise ValueError(
        f"{src_path}: cannot tell the maze from the file name; name the "
        f"dataset (dataset='pointmaze-medium-navigate-v0')") from None
  return base


def _progress_line(label: str, done: int, total: int,
                   seconds: float) -> str:
  rate = done / max(seconds, 1e-9)
  eta = (total - done) / rate if rate > 0 else float("inf")
  return (f"[{label}] {done}/{total} frames, {rate:.0f} frames/s, "
          f"eta {eta:.0f} s")


def write_pixel_dataset(src_path: str, out_path: str, stride: int,
                        dataset: str | None = None,
                        image_size: int = IMAGE_SIZE,
                        compress: bool = False,
                        progress: bool = True,
                        max_episodes: int = 0) -> dict:
  """An OGBench PointMaze state dataset's every stride-th frame as pixels.

  Keeps frames 0, stride, 2 * stride, ... of each episode (episodes end
  where terminals is True), renders them with `PixelRenderer`, and writes
  out_path atomically with
    observations uint8 [M, S, S, 3]  frames of the kept positions
    actions      float32 [M, 2]      the kept frames' actions
    terminals    bool [M]            True on each episode's last kept frame
    qpos         float32 [M, 2]      the kept positions
    frame_index  int64 [M]           rows of the source file
    stride       int64 []
  Everything is checked before anything is rendered; a failure writes
  nothing.

  Args:
    src_path: OGBench .npz (observations [T, 2], actions [T, 2],
      terminals [T], optional qpos [T, 2]; positions are qpos if present,
      else observations).
    out_path: the .npz to write.
    stride: keep every stride-th frame, >= 1.
    dataset: dataset or maze name; default: from src_path's file name.
    image_size: frame side S.
    compress: np.savez_compressed instead of np.savez.
    progress: progress lines on stderr every ~PROGRESS_SECONDS.
    max_episodes: > 0: only the source's first episodes.

  Returns:
    {"frames": M, "render_seconds", "total_seconds", "frames_per_s"
     (rendering only: without loading, opening the renderer, saving)}.

  Raises:
    ValueError: bad arguments or input; the message names the file.
  """
  start = time.perf_counter()
  src_path = os.path.expanduser(src_path)
  if stride < 1:
    raise ValueError(f"stride must be >= 1, got {stride}")
  if not str(out_path).endswith(".npz"):
    raise ValueError(f"{out_path}: the output file must end in .npz")
  name = dataset if dataset is not None else _infer_dataset(src_path)
  maze_of(name)
  data = ogbench_files.first_episodes(  # DataError (a ValueError) names it
      ogbench_files.load(src_path), max_episodes)
  position_key = "qpos" if data.qpos is not None else "observations"
  positions = data.qpos if data.qpos is not None else data.observations
  for key, array in ((position_key, positions), ("actions", data.actions)):
    if array.ndim != 2 or array.shape[1] != 2:
      raise ValueError(f"{src_path}: {key} must be [T, 2] for PointMaze, "
                       f"got shape {array.shape}")
  rows = ogbench_files.node_frames(data, stride)
  episode = data.episode[rows]
  terminals = np.append(episode[1:] != episode[:-1], True)
  xy = positions[rows].astype(np.float32)
  frames = np.empty((len(rows), image_size, image_size, 3), np.uint8)
  with PixelRenderer(name, image_size) as renderer:
    render_start = last_report = time.perf_counter()
    for begin in range(0, len(rows), _WRITER_CHUNK):
      end = min(begin + _WRITER_CHUNK, len(rows))
      frames[begin:end] = renderer.render(xy[begin:end])
      now = time.perf_counter()
      if progress and now - last_report >= PROGRESS_SECONDS:
        last_report = now
        print(_progress_line(os.path.basename(out_path), end, len(rows),
                             now - render_start),
              file=sys.stderr, flush=True)
  render_seconds = time.perf_counter() - render_start
  arrays = dict(observations=frames,
                actions=data.actions[rows].astype(np.float32),
                terminals=terminals, qpos=xy,
                frame_index=rows.astype(np.int64),
                stride=np.asarray(stride, dtype=np.int64))
  if compress:
    with files.atomic_write(out_path, "wb") as f:
      np.savez_compressed(f, **arrays)
  else:
    files.savez(out_path, **arrays)
  return dict(frames=len(rows), render_seconds=render_seconds,
              total_seconds=time.perf_counter() - start,
              frames_per_s=len(rows) / max(render_seconds, 1e-9))


def define_flags() -> None:
  flags.DEFINE_string("dataset", None, "OGBench PointMaze dataset name.")
  flags.DEFINE_string("src", None, "Source state dataset (default: "
                      "~/.ogbench/data/<dataset>.npz).")
  flags.DEFINE_string("out", None, "Output pixel dataset .npz.")
  flags.DEFINE_integer("stride", 10, "Keep every stride-th frame of each "
                       "episode.")
  flags.DEFINE_integer("image_size", IMAGE_SIZE, "Frame side in pixels.")
  flags.DEFINE_bool("compress", False, "Write with np.savez_compressed.")
  flags.DEFINE_integer("max_episodes", 0, "> 0: only the source's first "
                       "episodes.")


def main(argv: list[str]) -> int:
  del argv
  f = flags.FLAGS
  try:
    if not f.dataset or not f.out:
      raise ValueError("--dataset and --out are required")
    src = f.src or ogbench_files.default_path(f.dataset)
    summary = write_pixel_dataset(src, f.out, f.stride, dataset=f.dataset,
                                  image_size=f.image_size,
                                  compress=f.compress,
                                  max_episodes=f.max_episodes)
  except (ValueError, OSError, render.RenderError) as e:
    print(f"error: {' '.join(str(e).split())}", file=sys.stderr)
    return 1
  print(f"{f.out}: {summary['frames']} frames "
        f"({summary['frames_per_s']:.0f} frames/s, "
        f"{summary['total_seconds']:.0f} s)")
  return 0


if __name__ == "__main__":
  define_flags()
  app.run(main)
