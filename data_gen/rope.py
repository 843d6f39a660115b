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
from data_gen.rope_scene import (
    BEND_STIFFNESS, CAMERA, CAMERA_VIEW_HALF, DEFAULT_IMAGE_SIZE,
    EDGE_SOLREF, FLOOR_LEVEL, INITIAL_SETTLE_STEPS, INTERIOR_HALF,
    MIN_POKE_MOVE, N_VERTICES, PEG_CENTERS, PEG_LEVEL, PEG_RADIUS,
    POKE_FORCE, POKE_PROFILE, POKE_STEPS, RETURN_RADIUS, ROPE_LEVEL,
    ROPE_MASS, ROPE_RADIUS, SELF_COLLIDE, SETTLE_CHUNK, SETTLE_MAX_STEPS,
    SETTLE_SPEED, TIMESTEP, VERTEX_DAMPING, VERTEX_FRICTION, VERTEX_SPACING,
    WALL_LEVEL, WRAP_ANGLE_RANGE, WRAP_RADIUS, build_model, rest_vertices,
    sample_wrapped_rope, vertices_to_qpos)
import mujoco  # pylint: disable=g-bad-import-order,wrong-import-order
from p2v_jax.data.dataset import TrajectoryDataset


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
