r"""Random-poke rope manipulation: a synthetic stand-in for the rope release.

With data_gen.render and data_gen.navigation, the only code in the project
that imports mujoco. The scene: a square table (interior [-0.28, 0.28]^2,
border walls as in data_gen.navigation) with two fixed vertical pegs, and a
rope of N_VERTICES vertices lying on it. mujoco 4.x has neither the cable
plugin nor <composite>, so the rope is a 1-D `flexcomp` (type "direct"): a
body with three slide joints per vertex, stiff inextensible edges (an
equality constraint per edge), capsule collisions with the pegs, the walls
and itself, and bending springs added by build_model (a 1-D flex has no
bending elasticity of its own).

The table is planar: gravity is off and the vertical coordinate is put back
on the table after every poke, so the rope lies flat at height ROPE_Z. The
table's friction acts on every vertex as Coulomb friction (joint
frictionloss VERTEX_FRICTION on x and y) plus viscous drag (damping
VERTEX_DAMPING): a push moves the rope near the finger more than far away,
and the rope stops soon after it.

Each trajectory starts from a fresh random rope wrapped around both pegs
(sample_wrapped_rope: a straight tail, an arc round one peg, the tangent
between the pegs, an arc round the other peg, a tail; random peg order, wrap
senses, wrap angles and tail lengths), settled by the physics. Frame 0 shows
it; each later frame is one poke: a random vertex and its neighbours
(weights POKE_PROFILE) are pushed by a horizontal force of POKE_FORCE in a
random direction for POKE_STEPS physics steps, then the rope settles (until
every vertex is slower than SETTLE_SPEED, at most SETTLE_MAX_STEPS steps).
A poke at a vertex farther than RETURN_RADIUS from its nearest peg never
pushes it farther away (the direction is flipped), so the rope stays around
the pegs instead of drifting into a corner. A poke moves the rope's
farthest-moving vertex by about three pixels (median; 64 px frames) and
changes about 1 % of the pixels; a poke that moves no vertex by
MIN_POKE_MOVE (into a wall or peg) is followed by the opposite push.

Frames are grey uint8 [S, S] top-down views of the orthographic camera "top"
(the square [-CAMERA_VIEW_HALF, CAMERA_VIEW_HALF]^2, 0.01 per pixel at 64 px,
north up, as in data_gen.navigation), in flat unlit greys: floor FLOOR_LEVEL,
walls WALL_LEVEL, pegs PEG_LEVEL, rope ROPE_LEVEL (drawn 2-3 px wide), black
outside the table. They are rendered from the stored float32 vertex
positions, so render_segments(dataset.segments) reproduces dataset.obs.

Ground truth, for evaluation only: `segments` float32 [N, N_VERTICES, 2] (the
vertex x, y) and `pos` float32 [N, 2] (their centroid).

Usage:
  python -m data_gen.rope --out=FILE.npz [--n_trajectories=18 \
      --trajectory_len=780 --seed=0 --image_size=64]
"""

from __future__ import annotations

import os
import sys
import time

from absl import app
from absl import flags
import numpy as np

# data_gen.render sets MUJOCO_GL (when unset) before importing mujoco, so it
# has to be imported before mujoco is.
from data_gen import render as render_lib
import mujoco  # pylint: disable=g-bad-import-order,wrong-import-order
from p2v_jax.data.dataset import TrajectoryDataset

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

  def grey(level):
    value = f"{level / 255:.6f}"
    return f"{value} {value} {value} 1"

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
    <camera name="{CAMERA}" pos="0 0 {CAMERA_HEIGHT}" xyaxes="1 0 0 0 1 0"
            projection="orthographic" fovy="{2 * CAMERA_VIEW_HALF:.6g}"/>
    <geom name="floor" type="box" pos="0 0 -{FLOOR_HALF_THICKNESS}"
          size="{border_long} {border_long} {FLOOR_HALF_THICKNESS}"
          contype="0" conaffinity="0" rgba="{grey(FLOOR_LEVEL)}"/>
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


class RopeRenderer(render_lib.TopDownRenderer):
  """Grey top-down frames of the rope scene posed by vertex positions.

  Uses its own MjData, so it never touches a simulation's state. The pose is
  set through qpos and placed with mj_kinematics, mj_flex (flex vertices are
  not placed by mj_kinematics) and mj_camlight. Use as a context manager (or
  call close) to free the GL context.
  """

  def __init__(self, model: mujoco.MjModel, image_size: int):
    """Opens the GL context (see render.TopDownRenderer)."""
    super().__init__(model, CAMERA, image_size)

  def _place(self, data: mujoco.MjData, pose: np.ndarray) -> None:
    data.qpos[:] = pose
    mujoco.mj_kinematics(self._model, data)
    mujoco.mj_flex(self._model, data)
    mujoco.mj_camlight(self._model, data)

  def render(self, segments: np.ndarray) -> np.ndarray:
    """One frame per rope configuration.

    Args:
      segments: float [M, N_VERTICES, 2] vertex (x, y); M may be 0.

    Returns:
      uint8 [M, S, S] grey frames; row 0 is north.
    """
    segments = np.asarray(segments)
    if segments.ndim != 3 or segments.shape[1:] != (N_VERTICES, 2):
      raise ValueError(f"segments must be [M, {N_VERTICES}, 2], got shape "
                       f"{segments.shape}")
    return super().render(vertices_to_qpos(segments))


def render_segments(segments: np.ndarray,
                    image_size: int = DEFAULT_IMAGE_SIZE) -> np.ndarray:
  """Frames of the rope at given vertex positions (no physics).

  generate renders its frames exactly this way, so
  render_segments(dataset.segments) reproduces dataset.obs.

  Args:
    segments: float [M, N_VERTICES, 2].
    image_size: frame side S in pixels.

  Returns:
    uint8 [M, S, S].
  """
  model = build_model()
  with RopeRenderer(model, image_size) as renderer:
    return renderer.render(segments)


class _Simulator:
  """The rope scene's physics: reset to a configuration, settle, poke."""

  def __init__(self, model: mujoco.MjModel):
    self.model = model
    self.data = mujoco.MjData(model)
    self.bodies = np.array([
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"rope_{i}")
        for i in range(N_VERTICES)])
    if np.any(self.bodies < 0) or model.nq != 3 * N_VERTICES:
      raise RuntimeError("unexpected flexcomp layout in the rope model")
    self.steps = 0

  def vertices(self) -> np.ndarray:
    """float64 [N_VERTICES, 2] current vertex (x, y)."""
    return self.data.qpos.reshape(N_VERTICES, 3)[:, :2] + rest_vertices()

  def _flatten(self) -> None:
    # Back onto the table: the scene is planar.
    self.data.qpos[2::3] = 0.0
    self.data.qvel[2::3] = 0.0

  def _settle(self, max_steps: int) -> None:
    done = 0
    while done < max_steps:
      mujoco.mj_step(self.model, self.data, nstep=SETTLE_CHUNK)
      done += SETTLE_CHUNK
      if np.max(np.abs(self.data.qvel)) < SETTLE_SPEED:
        break
    self.steps += done
    self._flatten()

  def reset(self, vertices: np.ndarray) -> None:
    """Places the rope (float [N_VERTICES, 2]) at rest and lets it settle."""
    mujoco.mj_resetData(self.model, self.data)
    self.data.qpos[:] = vertices_to_qpos(vertices)
    self._settle(INITIAL_SETTLE_STEPS)

  def poke(self, vertex: int, angle: float) -> None:
    """Pushes a vertex and its neighbours horizontally, then settles.

    Args:
      vertex: index of the finger's centre vertex.
      angle: push direction in radians (0: +x); flipped when it would push
        a vertex farther than RETURN_RADIUS from its nearest peg farther
        away.
    """
    direction = np.array([np.cos(angle), np.sin(angle)])
    point = self.vertices()[vertex]
    to_pegs = np.asarray(PEG_CENTERS) - point
    nearest = to_pegs[np.argmin(np.hypot(*to_pegs.T))]
    if np.hypot(*nearest) > RETURN_RADIUS and direction @ nearest < 0.0:
      direction = -direction
    force = POKE_FORCE * direction
    half = len(POKE_PROFILE) // 2
    for offset, weight in enumerate(POKE_PROFILE, start=-half):
      if 0 <= vertex + offset < N_VERTICES:
        self.data.xfrc_applied[self.bodies[vertex + offset], :2] = (
            weight * force)
    mujoco.mj_step(self.model, self.data, nstep=POKE_STEPS)
    self.steps += POKE_STEPS
    self.data.xfrc_applied[:] = 0.0
    self._settle(SETTLE_MAX_STEPS)


def generate(n_trajectories: int = 18, trajectory_len: int = 780,
             seed: int = 0, image_size: int = DEFAULT_IMAGE_SIZE,
             progress=None) -> TrajectoryDataset:
  """Random-poke rope trajectories, each from a fresh wrapped rope.

  Args:
    n_trajectories: number of trajectories R.
    trajectory_len: frames per trajectory L (the settled start, then L - 1
      pokes).
    seed: seed of np.random.default_rng; equal arguments give identical
      arrays (meta's timings differ).
    image_size: frame side S in pixels.
    progress: optional callable(str), called with a line per trajectory.

  Returns:
    TrajectoryDataset with N = R * L frames: obs uint8 [N, S, S], segments
    float32 [N, N_VERTICES, 2] and pos float32 [N, 2] (ground truth), traj_id
    int32 [N], t int32 [N], and meta describing the run and its throughput.

  Raises:
    ValueError: non-positive sizes.
    render_lib.RenderError: no offscreen GL context.
  """
  if n_trajectories < 1 or trajectory_len < 1:
    raise ValueError(f"n_trajectories and trajectory_len must be >= 1, got "
                     f"{n_trajectories} and {trajectory_len}")
  if image_size < 1:
    raise ValueError(f"image_size must be >= 1, got {image_size}")
  rng = np.random.default_rng(seed)
  model = build_model()
  sim = _Simulator(model)
  n = n_trajectories * trajectory_len
  obs = np.empty((n, image_size, image_size), np.uint8)
  segments = np.empty((n, N_VERTICES, 2), np.float32)
  physics_s = render_s = 0.0
  repokes = 0
  began = time.perf_counter()
  with RopeRenderer(model, image_size) as renderer:
    setup_s = time.perf_counter() - began
    for traj in range(n_trajectories):
      lo = traj * trajectory_len
      start = sample_wrapped_rope(rng)
      vertices = rng.integers(0, N_VERTICES, size=trajectory_len - 1)
      angles = rng.uniform(0.0, 2.0 * np.pi, size=trajectory_len - 1)
      tick = time.perf_counter()
      sim.reset(start)
      segments[lo] = sim.vertices()
      for k in range(trajectory_len - 1):
        before = sim.vertices()
        sim.poke(int(vertices[k]), float(angles[k]))
        if np.abs(sim.vertices() - before).max() < MIN_POKE_MOVE:
          # Pushed into a wall or peg: push the other way instead.
          sim.poke(int(vertices[k]), float(angles[k]) + np.pi)
          repokes += 1
        segments[lo + k + 1] = sim.vertices()
      tock = time.perf_counter()
      obs[lo:lo + trajectory_len] = renderer.render(
          segments[lo:lo + trajectory_len])
      physics_s += tock - tick
      render_s += time.perf_counter() - tock
      if progress is not None:
        done = lo + trajectory_len
        progress(f"trajectory {traj + 1}/{n_trajectories}: {done} frames, "
                 f"physics {done / max(physics_s, 1e-9):.0f} frames/s "
                 f"({sim.steps / max(physics_s, 1e-9):.0f} steps/s), render "
                 f"{done / max(render_s, 1e-9):.0f} frames/s")
  meta = dict(
      source="data_gen.rope",
      seed=int(seed),
      n_trajectories=int(n_trajectories),
      trajectory_len=int(trajectory_len),
      n_segments=N_VERTICES,
      segments_are="flex vertex (x, y), arena units",
      rope=dict(vertices=N_VERTICES, spacing=VERTEX_SPACING,
                radius=ROPE_RADIUS, mass=ROPE_MASS,
                bend_stiffness=BEND_STIFFNESS, edge_solref=EDGE_SOLREF,
                self_collide=SELF_COLLIDE, table_damping=VERTEX_DAMPING,
                table_friction=VERTEX_FRICTION),
      pegs=dict(centers=[list(c) for c in PEG_CENTERS], radius=PEG_RADIUS,
                wrap_radius=WRAP_RADIUS,
                wrap_angle_range=list(WRAP_ANGLE_RANGE)),
      poke=dict(force=POKE_FORCE, steps=POKE_STEPS, vertex="uniform",
                direction="uniform angle", settle_speed=SETTLE_SPEED,
                settle_max_steps=SETTLE_MAX_STEPS, settle_chunk=SETTLE_CHUNK,
                profile=list(POKE_PROFILE), return_radius=RETURN_RADIUS,
                min_move=MIN_POKE_MOVE, repokes=repokes),
      timestep=TIMESTEP,
      interior_half=INTERIOR_HALF,
      image_size=int(image_size),
      camera=CAMERA,
      camera_projection="orthographic",
      camera_view_half=CAMERA_VIEW_HALF,
      grey_levels=dict(outside=0, floor=FLOOR_LEVEL, wall=WALL_LEVEL,
                       peg=PEG_LEVEL, rope=ROPE_LEVEL),
      mujoco_version=mujoco.__version__,
      mujoco_gl=os.environ.get("MUJOCO_GL", ""),
      physics_steps=int(sim.steps),
      physics_s=physics_s,
      physics_steps_per_s=sim.steps / max(physics_s, 1e-9),
      render_setup_s=setup_s,
      render_s=render_s,
      render_fps=n / max(render_s, 1e-9),
  )
  return TrajectoryDataset(
      obs=obs,
      traj_id=np.repeat(np.arange(n_trajectories, dtype=np.int32),
                        trajectory_len),
      t=np.tile(np.arange(trajectory_len, dtype=np.int32), n_trajectories),
      pos=segments.mean(axis=1, dtype=np.float64).astype(np.float32),
      segments=segments,
      meta=meta)


def define_flags() -> None:
  """Defines the binary's flags (only when run as a program)."""
  flags.DEFINE_string("out", None, "Output .npz path.")
  flags.DEFINE_integer("n_trajectories", 18, "Number of trajectories.")
  flags.DEFINE_integer("trajectory_len", 780,
                       "Frames per trajectory (the start, then one poke "
                       "each).")
  flags.DEFINE_integer("seed", 0, "Random seed.")
  flags.DEFINE_integer("image_size", DEFAULT_IMAGE_SIZE,
                       "Frame side in pixels.")
  flags.mark_flag_as_required("out")


def main(argv: list[str]) -> int:
  """Generates a dataset and saves it; returns the exit status."""
  if len(argv) > 1:
    raise app.UsageError(f"unexpected arguments: {argv[1:]}")
  args = flags.FLAGS
  began = time.perf_counter()
  try:
    dataset = generate(n_trajectories=args.n_trajectories,
                       trajectory_len=args.trajectory_len, seed=args.seed,
                       image_size=args.image_size,
                       progress=lambda line: print(line, flush=True))
  except (ValueError, render_lib.RenderError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 1
  dataset.save(args.out)
  elapsed = time.perf_counter() - began
  meta = dataset.meta
  n = dataset.num_frames
  print(f"wrote {args.out}: N={n} frames ({meta['n_trajectories']} x "
        f"{meta['trajectory_len']}, {meta['n_segments']} segments) in "
        f"{elapsed:.1f} s ({n / max(elapsed, 1e-9):.0f} frames/s); physics "
        f"{meta['physics_s']:.1f} s ({meta['physics_steps_per_s']:.0f} "
        f"steps/s, {meta['physics_steps'] / n:.0f} steps/frame), rendering "
        f"{meta['render_s']:.1f} s ({meta['render_fps']:.0f} frames/s)")
  return 0


if __name__ == "__main__":
  define_flags()
  app.run(main)
