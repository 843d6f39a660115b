"""The rope scene of data_gen.rope: its constants, its MJCF model and the
random wrapped starts (see data_gen/rope.py for the scene and the pokes).

A square table (interior [-0.28, 0.28]^2, border walls as in
data_gen.navigation) with two fixed vertical pegs and a rope of N_VERTICES
vertices: a 1-D `flexcomp` (mujoco 4.x has neither the cable plugin nor
<composite>) with stiff inextensible edges, capsule collisions and bending
springs added by build_model.
"""

from __future__ import annotations

import numpy as np

# data_gen.render sets MUJOCO_GL (when unset) before importing mujoco
from data_gen import render as render_lib
import mujoco  # pylint: disable=g-bad-import-order,wrong-import-order


# Physics (arena units as in data_gen.navigation; SI otherwise).
TIMESTEP = 0.01
# Rope.
N_VERTICES = 24
# Edges longer than the rope's diameter: with self-collision on, capsules
# i and i + 2 of a straight rope are one edge apart and must not touch (at
# 0.022 apart with radius 0.015 they pushed every edge 25 % longer).
VERTEX_SPACING = 0.03
# 1.25 pixels at 64 px: the rope is 2-3 pixels wide.
ROPE_RADIUS = 0.0125
ROPE_MASS = 0.3
ROPE_Z = ROPE_RADIUS + 0.0005
# Edge constraints stiffer than MuJoCo's default time constant (0.02), which
# let pokes stretch edges by a third.
EDGE_SOLREF = "0.01 1"
BEND_STIFFNESS = 60.0
SELF_COLLIDE = "auto"
# The table's friction on each vertex.
VERTEX_DAMPING = 0.5
VERTEX_FRICTION = 0.05
# Pegs: vertical cylinders standing on the table.
PEG_CENTERS = ((-0.09, 0.0), (0.09, 0.0))
PEG_RADIUS = 0.03
PEG_HALF_HEIGHT = 0.04
# A fresh rope's centre line wraps a peg at this radius.
WRAP_RADIUS = PEG_RADIUS + ROPE_RADIUS + 0.005
WRAP_ANGLE_RANGE = (0.5 * np.pi, 1.5 * np.pi)
# Table and walls (as in data_gen.navigation).
INTERIOR_HALF = 0.28
BORDER_CENTER = 0.29
BORDER_HALF_THICKNESS = 0.01
WALL_HALF_HEIGHT = 0.04
# Vertices of a fresh rope keep this far from the walls.
START_MARGIN = 0.03
# Pokes: a finger about three vertices wide.
POKE_FORCE = 0.6
POKE_PROFILE = (0.5, 1.0, 0.5)
POKE_STEPS = 10
RETURN_RADIUS = 0.12
# A poke that moves no vertex this far (it pushed the rope into a wall or a
# peg) is followed by the opposite push, so consecutive frames differ.
MIN_POKE_MOVE = 0.01
SETTLE_CHUNK = 5
SETTLE_SPEED = 0.01
SETTLE_MAX_STEPS = 200
INITIAL_SETTLE_STEPS = 100
# Camera and grey levels.
CAMERA = "top"
CAMERA_HEIGHT = 0.74
CAMERA_VIEW_HALF = 0.32
FLOOR_LEVEL = 30
WALL_LEVEL = 90
PEG_LEVEL = 150
ROPE_LEVEL = 255
# The floor is a thin box that never collides (as in data_gen.navigation).
FLOOR_HALF_THICKNESS = 0.005
# Coarse tessellation of the rope's capsules and the pegs: with MuJoCo's
# default (28 slices) rendering was ~5x slower; at 64 px it barely shows.
RENDER_SLICES = 12
RENDER_STACKS = 6
DEFAULT_IMAGE_SIZE = 64
_MAX_SAMPLE_TRIES = 10_000


def build_mjcf() -> str:
  """MJCF XML of the table, pegs, walls and a straight reference rope.

  The reference rope is straight along the diagonal y = x, clear of the pegs
  and walls (vertex i at rest_vertices()[i]); its edge lengths are the
  constraint's rest lengths.
  A configuration is set through qpos = vertices - rest_vertices() (see
  vertices_to_qpos).

  Returns:
    The XML string; build_model compiles it and adds the bending springs.
  """

  grey = render_lib.grey_rgba
  border_long = BORDER_CENTER + BORDER_HALF_THICKNESS
  walls = [((0.0, BORDER_CENTER), (border_long, BORDER_HALF_THICKNESS)),
           ((0.0, -BORDER_CENTER), (border_long, BORDER_HALF_THICKNESS)),
           ((BORDER_CENTER, 0.0), (BORDER_HALF_THICKNESS, border_long)),
           ((-BORDER_CENTER, 0.0), (BORDER_HALF_THICKNESS, border_long))]
  wall_lines = "\n".join(
      f'    <geom name="wall_{i}" type="box" pos="{c[0]:.6g} {c[1]:.6g} '
      f'{WALL_HALF_HEIGHT:.6g}" size="{h[0]:.6g} {h[1]:.6g} '
      f'{WALL_HALF_HEIGHT:.6g}" rgba="{grey(WALL_LEVEL)}"/>'
      for i, (c, h) in enumerate(walls))
  peg_lines = "\n".join(
      f'    <geom name="peg_{i}" type="cylinder" pos="{x:.6g} {y:.6g} '
      f'{PEG_HALF_HEIGHT:.6g}" size="{PEG_RADIUS:.6g} {PEG_HALF_HEIGHT:.6g}" '
      f'rgba="{grey(PEG_LEVEL)}"/>'
      for i, (x, y) in enumerate(PEG_CENTERS))
  rest = rest_vertices()
  points = " ".join(f"{x:.9g} {y:.9g} {ROPE_Z:.9g}" for x, y in rest)
  elements = " ".join(f"{i} {i + 1}" for i in range(N_VERTICES - 1))
  return f"""\
<mujoco model="p2v_rope">
  <option timestep="{TIMESTEP}" integrator="implicitfast" gravity="0 0 0"/>
  <visual>
    <global offwidth="256" offheight="256"/>
    <quality offsamples="0" numslices="{RENDER_SLICES}"
             numstacks="{RENDER_STACKS}"/>
    <headlight ambient="1 1 1" diffuse="0 0 0" specular="0 0 0"/>
  </visual>
  <worldbody>
{render_lib.top_down_camera_and_floor(
    CAMERA, CAMERA_HEIGHT, CAMERA_VIEW_HALF, border_long,
    FLOOR_HALF_THICKNESS, FLOOR_LEVEL)}
{wall_lines}
{peg_lines}
    <flexcomp name="rope" type="direct" dim="1" radius="{ROPE_RADIUS}"
              point="{points}" element="{elements}" mass="{ROPE_MASS}"
              rgba="{grey(ROPE_LEVEL)}">
      <edge equality="true" solref="{EDGE_SOLREF}"/>
      <contact condim="3" friction="0.5" selfcollide="{SELF_COLLIDE}"/>
    </flexcomp>
  </worldbody>
</mujoco>
"""


def build_model() -> mujoco.MjModel:
  """The compiled rope scene: build_mjcf plus the rope's bending springs.

  A 1-D flex has no bending elasticity, so every vertex i is tied to vertex
  i + 2 by a spatial tendon spring (stiffness BEND_STIFFNESS, rest length
  2 * VERTEX_SPACING): the edges are inextensible, so the spring only acts
  when the rope bends at vertex i + 1, and straightens it. Flexcomp's vertex
  bodies only exist once the XML is parsed, so the sites and tendons are
  added through mujoco.MjSpec. They are in group 5 and are not drawn.

  Returns:
    mujoco.MjModel.
  """
  spec = mujoco.MjSpec.from_string(build_mjcf())
  for i in range(N_VERTICES):
    spec.body(f"rope_{i}").add_site(name=f"rope_site_{i}", group=5)
  rest = 2.0 * VERTEX_SPACING
  for i in range(N_VERTICES - 2):
    tendon = spec.add_tendon(name=f"bend_{i}", stiffness=BEND_STIFFNESS,
                             springlength=[rest, rest], group=5)
    tendon.wrap_site(f"rope_site_{i}")
    tendon.wrap_site(f"rope_site_{i + 2}")
  model = spec.compile()
  model.dof_damping[:] = VERTEX_DAMPING
  model.dof_frictionloss[0::3] = VERTEX_FRICTION
  model.dof_frictionloss[1::3] = VERTEX_FRICTION
  return model


def rest_vertices() -> np.ndarray:
  """float64 [N_VERTICES, 2]: the reference rope of build_mjcf (straight)."""
  along = (np.arange(N_VERTICES) - (N_VERTICES - 1) / 2) * VERTEX_SPACING
  return np.stack([along, along], axis=1) / np.sqrt(2.0)


def vertices_to_qpos(vertices: np.ndarray) -> np.ndarray:
  """qpos of the model that puts the rope's vertices at given table points.

  Args:
    vertices: float [..., N_VERTICES, 2] vertex (x, y).

  Returns:
    float64 [..., 3 * N_VERTICES]: per vertex (dx, dy, 0) from the rest rope.
  """
  vertices = np.asarray(vertices, dtype=np.float64)
  delta = vertices - rest_vertices()
  full = np.concatenate([delta, np.zeros(delta.shape[:-1] + (1,))], axis=-1)
  return full.reshape(vertices.shape[:-2] + (3 * N_VERTICES,))


def _wrap_path(rng: np.random.Generator) -> np.ndarray | None:
  """A dense centre line wrapped round both pegs, or None when it misfits.

  Returns:
    float64 [M, 2] points about 1e-4 apart along the path.
  """
  order = rng.permutation(2)
  c1 = np.asarray(PEG_CENTERS[order[0]], np.float64)
  c2 = np.asarray(PEG_CENTERS[order[1]], np.float64)
  s1, s2 = rng.choice([-1.0, 1.0], size=2)  # +1: counter-clockwise.
  wrap1, wrap2 = rng.uniform(*WRAP_ANGLE_RANGE, size=2)
  r = WRAP_RADIUS
  # Tangent from circle 1 to circle 2 with each centre at s * r to the left
  # of the travel direction u: c2 - c1 = L u + k left(u), k = (s2 - s1) r.
  w = c2 - c1
  dist = np.hypot(*w)
  k = (s2 - s1) * r
  length = np.sqrt(dist**2 - k**2)
  alpha = np.arctan2(k, length)
  rot = np.array([[np.cos(-alpha), -np.sin(-alpha)],
                  [np.sin(-alpha), np.cos(-alpha)]])
  u = rot @ w / dist
  left = np.array([-u[1], u[0]])
  leave1 = c1 - s1 * r * left  # where the rope leaves circle 1
  arrive2 = c2 - s2 * r * left  # where it reaches circle 2
  theta1_out = np.arctan2(*(leave1 - c1)[::-1])
  theta1_in = theta1_out - s1 * wrap1
  theta2_in = np.arctan2(*(arrive2 - c2)[::-1])
  theta2_out = theta2_in + s2 * wrap2
  total = (N_VERTICES - 1) * VERTEX_SPACING
  spare = total - r * (wrap1 + wrap2) - length
  if spare < 0.0:
    return None
  tail1 = rng.uniform(0.1, 0.9) * spare
  tail2 = spare - tail1 + 0.05  # slack: the walk below may need a little more
  step = 1e-4

  def arc(center, theta0, theta1):
    n = max(2, int(abs(theta1 - theta0) * r / step))
    th = np.linspace(theta0, theta1, n)
    return center + r * np.stack([np.cos(th), np.sin(th)], axis=1)

  def line(a, b):
    n = max(2, int(np.hypot(*(b - a)) / step))
    return a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)

  def tangent(theta, sense):
    return sense * np.array([-np.sin(theta), np.cos(theta)])

  start1 = c1 + r * np.array([np.cos(theta1_in), np.sin(theta1_in)])
  end2 = c2 + r * np.array([np.cos(theta2_out), np.sin(theta2_out)])
  pieces = [line(start1 - tail1 * tangent(theta1_in, s1), start1),
            arc(c1, theta1_in, theta1_out), line(leave1, arrive2),
            arc(c2, theta2_in, theta2_out),
            line(end2, end2 + tail2 * tangent(theta2_out, s2))]
  return np.concatenate(pieces)


def _walk(path: np.ndarray) -> np.ndarray | None:
  """N_VERTICES points along a dense path, VERTEX_SPACING apart (chord)."""
  vertices = [path[0]]
  index = 0
  for _ in range(N_VERTICES - 1):
    dist = np.hypot(*(path[index:] - vertices[-1]).T)
    beyond = np.nonzero(dist >= VERTEX_SPACING)[0]
    if len(beyond) == 0:
      return None
    index += int(beyond[0])
    vertices.append(path[index])
  return np.stack(vertices)


def is_valid_start(vertices: np.ndarray) -> bool:
  """Whether a rope fits the table: off the pegs, walls and itself.

  Args:
    vertices: float [N_VERTICES, 2].
  """
  limit = INTERIOR_HALF - ROPE_RADIUS - START_MARGIN
  if np.any(np.abs(vertices) > limit):
    return False
  mids = 0.5 * (vertices[1:] + vertices[:-1])
  points = np.concatenate([vertices, mids])
  for center in PEG_CENTERS:
    if np.any(np.hypot(*(points - center).T) < PEG_RADIUS + ROPE_RADIUS):
      return False
  gaps = np.hypot(*(vertices[:, None] - vertices[None]).transpose(2, 0, 1))
  far = np.abs(np.arange(N_VERTICES)[:, None]
               - np.arange(N_VERTICES)[None]) >= 2
  return bool(np.all(gaps[far] >= 2.0 * ROPE_RADIUS))


def sample_wrapped_rope(rng: np.random.Generator) -> np.ndarray:
  """A random rope configuration wrapped around both pegs.

  Args:
    rng: numpy random generator (advanced here).

  Returns:
    float64 [N_VERTICES, 2] vertex (x, y), VERTEX_SPACING apart.
  """
  for _ in range(_MAX_SAMPLE_TRIES):
    path = _wrap_path(rng)
    if path is None:
      continue
    vertices = _walk(path)
    if vertices is not None and is_valid_start(vertices):
      return vertices
  raise RuntimeError("no valid wrapped rope found; check the scene constants")
