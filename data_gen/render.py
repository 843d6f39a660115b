"""Offscreen grey images of a MuJoCo model from one fixed camera.

Importing this module picks the headless EGL backend (MUJOCO_GL=egl) unless
MUJOCO_GL is already set, so it must be imported before anything else imports
mujoco. It knows nothing about the navigation scene: data_gen.navigation
builds the model and decides what the camera sees.

Frames are rendered one at a time with a single mujoco.Renderer (one GL
context) reused for every frame; the pose comes from mj_kinematics and
mj_camlight on a private MjData, so rendering never touches a simulation's
state. Colour to grey uses integer ITU-R BT.601 luma weights, so a given RGB
frame always gives the same bytes.
"""

from __future__ import annotations

from collections.abc import Callable
import functools
import os
import sys
from typing import Self

import numpy as np

# Must run before mujoco is first imported: mujoco picks its GL backend then.
_IMPORTED_TOO_LATE = "mujoco" in sys.modules and "MUJOCO_GL" not in os.environ
os.environ.setdefault("MUJOCO_GL", "egl")

_DEBIAN_PACKAGES = ("install the Debian packages libegl1 libegl-mesa0 "
                    "libgl1-mesa-dri libopengl0 (for MUJOCO_GL=egl) or "
                    "libosmesa6 (for MUJOCO_GL=osmesa)")


def gl_help(error: BaseException) -> str:
  """A one-line message for a failed GL backend, naming the fix."""
  backend = os.environ.get("MUJOCO_GL", "")
  detail = " ".join(str(error).split()) or "no details"
  late = ("; mujoco was imported before data_gen, so it never saw "
          "MUJOCO_GL: export it before starting Python"
          if _IMPORTED_TOO_LATE else "")
  return (f"MuJoCo offscreen rendering with MUJOCO_GL={backend!r} failed "
          f"({type(error).__name__}: {detail}); {_DEBIAN_PACKAGES}{late}")


try:
  import mujoco  # pylint: disable=g-import-not-at-top,wrong-import-position
except ModuleNotFoundError:
  raise
except Exception as e:  # pylint: disable=broad-except
  # With the backend's libraries missing, PyOpenGL fails inside mujoco's own
  # import (e.g. AttributeError: 'NoneType' object has no attribute
  # 'glGetError').
  raise ImportError(gl_help(e)) from e

# Frames rendered into one RGB staging buffer before conversion to grey.
_CHUNK = 256
# Integer BT.601 luma weights (sum 1000).
_LUMA = (299, 587, 114)


class RenderError(RuntimeError):
  """Offscreen rendering is unavailable; the message names the fix."""


def rgb_to_grey(rgb: np.ndarray) -> np.ndarray:
  """Rounded integer BT.601 luma of uint8 RGB pixels.

  Args:
    rgb: uint8 [..., 3].

  Returns:
    uint8 [...]; grey pixels (R = G = B) keep their value.
  """
  wide = rgb.astype(np.uint32)
  luma = (_LUMA[0] * wide[..., 0] + _LUMA[1] * wide[..., 1]
          + _LUMA[2] * wide[..., 2] + 500) // 1000
  return luma.astype(np.uint8)


def grey_rgba(level: int) -> str:
  """An MJCF rgba attribute for a flat grey of `level` (0-255)."""
  value = f"{level / 255:.6f}"
  return f"{value} {value} {value} 1"


def top_down_camera_and_floor(camera: str, height: float, view_half: float,
                              floor_half: float, floor_half_thickness: float,
                              floor_level: int) -> str:
  """The MJCF lines every top-down scene shares: an orthographic camera
  looking straight down from `height` over [-view_half, view_half]^2
  (north up), and a floor box of half-size `floor_half` whose top is z = 0
  and which collides with nothing."""
  return f"""\
    <camera name="{camera}" pos="0 0 {height}" xyaxes="1 0 0 0 1 0"
            projection="orthographic" fovy="{2 * view_half:.6g}"/>
    <geom name="floor" type="box" pos="0 0 -{floor_half_thickness}"
          size="{floor_half} {floor_half} {floor_half_thickness}"
          contype="0" conaffinity="0" rgba="{grey_rgba(floor_level)}"/>"""


def open_renderer(model: mujoco.MjModel, height: int, width: int,
                  keep_skybox: bool = False) -> mujoco.Renderer:
  """An offscreen mujoco.Renderer with shadows, reflections, fog (and the
  skybox unless kept) switched off: flat, fast frames.

  Raises:
    RenderError: the GL backend cannot create an offscreen context.
  """
  try:
    renderer = mujoco.Renderer(model, height, width)
  except Exception as e:  # pylint: disable=broad-except
    # EGL, OSMesa and GLFW each fail in their own way (ImportError,
    # RuntimeError, mujoco.FatalError, ...).
    raise RenderError(gl_help(e)) from e
  off = [mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
         mujoco.mjtRndFlag.mjRND_FOG]
  if not keep_skybox:
    off.append(mujoco.mjtRndFlag.mjRND_SKYBOX)
  for flag in off:
    renderer.scene.flags[flag] = 0
  return renderer


def render_poses(renderer: mujoco.Renderer, data: mujoco.MjData,
                 camera: mujoco.MjvCamera | int | str, poses: np.ndarray,
                 place: Callable[[np.ndarray], None], out: np.ndarray) -> None:
  """Renders one RGB frame per pose into a preallocated array.

  Args:
    renderer: an open mujoco.Renderer (its scene flags as they are).
    data: the MjData the frames are drawn from.
    camera: the camera update_scene looks through.
    poses: [M, ...] poses, one per frame.
    place: place(pose) poses `data` for one frame.
    out: uint8 [>= M, H, W, 3]; frame k is written into out[k].
  """
  for k, pose in enumerate(poses):
    place(pose)
    renderer.update_scene(data, camera)
    renderer.render(out=out[k])


class TopDownRenderer:
  """Square grey frames of a model posed by qpos, from one named camera.

  Use as a context manager (or call close) to free the GL context.

  Attributes:
    image_size: side S of the square frames, in pixels.
  """

  def __init__(self, model: mujoco.MjModel, camera: str, image_size: int):
    """Opens the GL context.

    Args:
      model: compiled model. Its offscreen buffer size
        (model.vis.global_.offwidth/offheight) is raised to image_size when
        smaller; nothing else is changed.
      camera: name of a camera in the model.
      image_size: frame side S in pixels, >= 1.

    Raises:
      ValueError: unknown camera or image_size < 1.
      RenderError: the GL backend cannot create an offscreen context.
    """
    if image_size < 1:
      raise ValueError(f"image_size must be >= 1, got {image_size}")
    camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if camera_id < 0:
      raise ValueError(f"the model has no camera named {camera!r}")
    self.image_size = int(image_size)
    visual = model.vis.global_
    visual.offwidth = max(visual.offwidth, self.image_size)
    visual.offheight = max(visual.offheight, self.image_size)
    self._model = model
    self._data = mujoco.MjData(model)
    self._camera = mujoco.MjvCamera()
    self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
    self._camera.fixedcamid = camera_id
    self._renderer = open_renderer(model, self.image_size, self.image_size)

  def render(self, qpos: np.ndarray) -> np.ndarray:
    """One frame per pose.

    Args:
      qpos: float [M, nq] joint positions (M may be 0).

    Returns:
      uint8 [M, S, S] grey frames; row 0 is the top of the camera image.
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != self._model.nq:
      raise ValueError(f"qpos must be [M, {self._model.nq}], got shape "
                       f"{qpos.shape}")
    size = self.image_size
    grey = np.empty((len(qpos), size, size), np.uint8)
    rgb = np.empty((min(_CHUNK, len(qpos)), size, size, 3), np.uint8)
    data = self._data
    place = functools.partial(self._place, data)
    for begin in range(0, len(qpos), _CHUNK):
      chunk = qpos[begin:begin + _CHUNK]
      render_poses(self._renderer, data, self._camera, chunk, place, rgb)
      grey[begin:begin + len(chunk)] = rgb_to_grey(rgb[:len(chunk)])
    return grey

  def _place(self, data: mujoco.MjData, pose: np.ndarray) -> None:
    """Poses `data` for one frame (subclasses add what their model needs)."""
    data.qpos[:] = pose
    # mj_kinematics places bodies and geoms; mj_camlight moves cameras
    # and lights. Without the latter the frame is stale.
    mujoco.mj_kinematics(self._model, data)
    mujoco.mj_camlight(self._model, data)

  def close(self) -> None:
    """Frees the GL context; render may not be called afterwards."""
    self._renderer.close()

  def __enter__(self) -> Self:
    return self

  def __exit__(self, *exc_info) -> None:
    self.close()
