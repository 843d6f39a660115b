r"""Random-exploration rollouts of a point agent in a walled MuJoCo arena.

With data_gen.render, the only code in the project that imports mujoco. The
scene follows the original Plan2Vec navigation environment: a box agent of
half-size 0.04 on two slide joints (x, y) driven by motors (gear 10, ctrl in
[-1, 1]), timestep 0.01 with the RK4 integrator, 10 physics steps per
environment step, and the agent velocity set to zero before every environment
step, so one step moves about 0.025 per axis. Gravity is off (the scene is
planar, seen from above); the agent collides with the border walls and the
layout's wall boxes only.

Observations are the agent position (obs="state") or grey top-down frames
(obs="image"), rendered offscreen after the physics from the stored
positions, so both give the same rollouts for the same seed. The camera "top"
is orthographic and looks straight down at the square [-CAMERA_VIEW_HALF,
CAMERA_VIEW_HALF]^2 (the interior, the border walls and a thin margin), so x
maps linearly to the column and y to the row (north up); see world_to_pixel.
Everything is drawn in flat unlit greys (FLOOR_LEVEL, WALL_LEVEL,
AGENT_LEVEL; black outside the floor) with no shadows, reflections, textures
or antialiasing, so a position always gives the same image.

Usage:
  python -m data_gen.navigation --layout=c_maze --obs=state --out=FILE.npz \
      [--n_rollouts=1000 --rollout_len=10 --seed=0]
  python -m data_gen.navigation --layout=c_maze --obs=image --out=FILE.npz \
      [--image_size=64 ...]
"""

from __future__ import annotations

import os
import sys
import time

from absl import app
from absl import flags
import numpy as np

from data_gen import layouts as layouts_lib
# data_gen.render sets MUJOCO_GL (when unset) before importing mujoco, so it
# has to be imported before mujoco is.
from data_gen import render as render_lib
import mujoco  # pylint: disable=g-bad-import-order,wrong-import-order
from p2v_jax.data.dataset import TrajectoryDataset

TIMESTEP = 0.01
FRAME_SKIP = 10
# The 8 discrete actions {-0.5, 0, 0.5}^2 without (0, 0), in the original
# order (-,-) (-,0) (-,+) (0,-) (0,+) (+,-) (+,0) (+,+). float64 [8, 2].
ACTION_SET = np.array(
    [(ax, ay) for ax in (-0.5, 0.0, 0.5) for ay in (-0.5, 0.0, 0.5)
     if (ax, ay) != (0.0, 0.0)], dtype=np.float64)

# Scene constants (arena units).
BORDER_CENTER = 0.29
BORDER_HALF_THICKNESS = 0.01
WALL_HALF_HEIGHT = 0.04
JOINT_RANGE = 0.3
# The agent's own mass is tiny next to the joint armature (1), so each step
# accelerates an effective mass of about 1: 0.5 * (0.5 * 10 / 1) * 0.1^2
# = 0.025 per axis per step.
AGENT_MASS = 0.01
# Stiff, critically damped, frictionless (condim 1) contacts. With MuJoCo's
# defaults (time constant 0.02, impedance 0.9-0.95) a step into a wall sinks
# the agent up to ~0.006 into it; a time constant of one timestep (which needs
# the refsafe clamp off) and impedance 0.99 keep it under ~0.003, with no
# bounce. Frictionless walls let diagonal moves slide along them.
CONTACT_SOLREF = "0.01 1"
CONTACT_SOLIMP = "0.99 0.99 0.001"
CAMERA = "top"
CAMERA_HEIGHT = 0.74
# Half the side of the square the orthographic camera sees. 0.32 shows the
# border walls (outer edge 0.30) with a margin and makes a 64-pixel frame
# exactly 0.01 per pixel, with the shipped walls on pixel edges.
CAMERA_VIEW_HALF = 0.32
# Grey levels (uint8) of the flat, unlit colours; outside the floor is 0.
FLOOR_LEVEL = 30
WALL_LEVEL = 150
AGENT_LEVEL = 255
DEFAULT_IMAGE_SIZE = 64
# The floor is a thin box, not a plane: MuJoCo draws a plane as a grid of
# quads, which made it about 2/3 of the render time in software GL. It never
# collides (contype 0), so it does not change the physics. The frames are lit
# by the headlight's ambient term only (no light casts shadows, no specular),
# so every face shows its rgba exactly; offsamples="0" turns off MSAA.
FLOOR_HALF_THICKNESS = 0.005
# A step counts as non-blocked for the step-size statistic when it ends at
# least this far from every wall.
UNBLOCKED_CLEARANCE = 0.002
SUPPORTED_OBS = ("state", "image")


def build_mjcf(layout: layouts_lib.Layout) -> str:
  """MJCF XML of the arena with the layout's walls and the agent.

  Args:
    layout: the arena layout.

  Returns:
    The XML string (load with mujoco.MjModel.from_xml_string).
  """
  wall_z = WALL_HALF_HEIGHT
  border_long = BORDER_CENTER + BORDER_HALF_THICKNESS
  borders = [
      ("border_north", (0.0, BORDER_CENTER),
       (border_long, BORDER_HALF_THICKNESS)),
      ("border_south", (0.0, -BORDER_CENTER),
       (border_long, BORDER_HALF_THICKNESS)),
      ("border_east", (BORDER_CENTER, 0.0),
       (BORDER_HALF_THICKNESS, border_long)),
      ("border_west", (-BORDER_CENTER, 0.0),
       (BORDER_HALF_THICKNESS, border_long)),
  ]
  inner = [(f"wall_{i}", tuple(center), tuple(half))
           for i, (center, half) in enumerate(layout.walls)]

  grey = render_lib.grey_rgba
  def box(name, center, half, wall_class):
    return (f'    <geom name="{name}" class="{wall_class}" '
            f'pos="{center[0]:.6g} {center[1]:.6g} {wall_z:.6g}" '
            f'size="{half[0]:.6g} {half[1]:.6g} {wall_z:.6g}"/>')

  wall_lines = [box(*b, "border") for b in borders]
  wall_lines += [box(*w, "wall") for w in inner]
  joint_attrs = (f'type="slide" limited="true" range="-{JOINT_RANGE} '
                 f'{JOINT_RANGE}" damping="0.1" armature="1"')
  motor_attrs = 'gear="10" ctrllimited="true" ctrlrange="-1 1"'
  walls_xml = "\n".join(wall_lines)
  return f"""\
<mujoco model="p2v_navigation_{layout.name}">
  <option timestep="{TIMESTEP}" integrator="RK4" gravity="0 0 0">
    <flag refsafe="disable"/>
  </option>
  <visual>
    <global offwidth="256" offheight="256"/>
    <quality offsamples="0"/>
    <headlight ambient="1 1 1" diffuse="0 0 0" specular="0 0 0"/>
  </visual>
  <default>
    <geom contype="1" conaffinity="1" condim="1" solref="{CONTACT_SOLREF}"
          solimp="{CONTACT_SOLIMP}"/>
    <default class="border">
      <geom type="box" rgba="{grey(WALL_LEVEL)}"/>
    </default>
    <default class="wall">
      <geom type="box" rgba="{grey(WALL_LEVEL)}"/>
    </default>
  </default>
  <worldbody>
{render_lib.top_down_camera_and_floor(
    CAMERA, CAMERA_HEIGHT, CAMERA_VIEW_HALF, border_long,
    FLOOR_HALF_THICKNESS, FLOOR_LEVEL)}
{walls_xml}
    <body name="agent" pos="0 0 {WALL_HALF_HEIGHT}">
      <joint name="x" axis="1 0 0" {joint_attrs}/>
      <joint name="y" axis="0 1 0" {joint_attrs}/>
      <geom name="agent" type="box" mass="{AGENT_MASS}"
            size="{layouts_lib.AGENT_HALF} {layouts_lib.AGENT_HALF} \
{WALL_HALF_HEIGHT}" rgba="{grey(AGENT_LEVEL)}"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="x" joint="x" {motor_attrs}/>
    <motor name="y" joint="y" {motor_attrs}/>
  </actuator>
</mujoco>
"""


def simulate(model: mujoco.MjModel, data: mujoco.MjData, start: np.ndarray,
             actions: np.ndarray) -> np.ndarray:
  """One rollout from rest; returns the agent position at every frame.

  Args:
    model: compiled scene from build_mjcf.
    data: scratch MjData for the model (reset here).
    start: float [2] initial agent position (x, y).
    actions: int [K] indices into ACTION_SET.

  Returns:
    float64 [K + 1, 2]: the start, then the position after each action.
  """
  mujoco.mj_resetData(model, data)
  data.qpos[:] = start
  positions = np.empty((len(actions) + 1, 2))
  positions[0] = start
  for k, action in enumerate(actions):
    data.qvel[:] = 0.0
    data.ctrl[:] = ACTION_SET[action]
    mujoco.mj_step(model, data, nstep=FRAME_SKIP)
    positions[k + 1] = data.qpos
  return positions


def world_to_pixel(points: np.ndarray,
                   image_size: int = DEFAULT_IMAGE_SIZE) -> np.ndarray:
  """Where arena points appear in a frame of the "top" camera.

  Args:
    points: float [M, 2] arena (x, y).
    image_size: frame side S in pixels.

  Returns:
    float64 [M, 2] (row, col) with pixel centres at integers: x grows with the
    column, y shrinks with the row (row 0 is north).
  """
  points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
  scale = image_size / (2.0 * CAMERA_VIEW_HALF)  # pixels per arena unit
  col = (points[:, 0] + CAMERA_VIEW_HALF) * scale - 0.5
  row = (CAMERA_VIEW_HALF - points[:, 1]) * scale - 0.5
  return np.stack([row, col], axis=1)


def pixel_to_world(pixels: np.ndarray,
                   image_size: int = DEFAULT_IMAGE_SIZE) -> np.ndarray:
  """Inverse of world_to_pixel.

  Args:
    pixels: float [M, 2] (row, col), pixel centres at integers.
    image_size: frame side S in pixels.

  Returns:
    float64 [M, 2] arena (x, y).
  """
  pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
  unit = 2.0 * CAMERA_VIEW_HALF / image_size  # arena units per pixel
  x = (pixels[:, 1] + 0.5) * unit - CAMERA_VIEW_HALF
  y = CAMERA_VIEW_HALF - (pixels[:, 0] + 0.5) * unit
  return np.stack([x, y], axis=1)


def open_renderer(model: mujoco.MjModel,
                  image_size: int) -> render_lib.TopDownRenderer:
  """The "top" camera renderer for a compiled scene (close it after use).

  Raises:
    ValueError: image_size < 1.
    render_lib.RenderError: no offscreen GL context (names the packages).
  """
  return render_lib.TopDownRenderer(model, CAMERA, image_size)


def render_positions(layout: layouts_lib.Layout, positions: np.ndarray,
                     image_size: int = DEFAULT_IMAGE_SIZE) -> np.ndarray:
  """Frames with the agent placed at the given positions (no physics).

  generate(obs="image") renders its frames exactly this way, so
  render_positions(layout, dataset.pos) reproduces dataset.obs.

  Args:
    layout: arena layout.
    positions: float [M, 2] agent (x, y); M may be 0.
    image_size: frame side S in pixels.

  Returns:
    uint8 [M, S, S] grey frames.

  Raises:
    ValueError: positions not [M, 2] or image_size < 1.
    render_lib.RenderError: no offscreen GL context (names the packages).
  """
  positions = np.asarray(positions, dtype=np.float64)
  if positions.ndim != 2 or positions.shape[1] != 2:
    raise ValueError(f"positions must be [M, 2], got shape {positions.shape}")
  model = mujoco.MjModel.from_xml_string(build_mjcf(layout))
  with open_renderer(model, image_size) as renderer:
    return renderer.render(positions)


def generate(layout: layouts_lib.Layout, n_rollouts: int = 1000,
             rollout_len: int = 10, seed: int = 0, obs: str = "state",
             image_size: int = DEFAULT_IMAGE_SIZE) -> TrajectoryDataset:
  """Random-action rollouts from uniformly random free start points.

  The rollouts depend only on layout, n_rollouts, rollout_len and seed; obs
  only chooses what is recorded of them.

  Args:
    layout: arena layout.
    n_rollouts: number of rollouts R.
    rollout_len: frames per rollout L (the start plus L - 1 actions).
    seed: seed of np.random.default_rng; equal arguments give identical
      arrays.
    obs: "state" (agent x, y) or "image" (grey frames of the "top" camera,
      rendered from the float32 positions stored in pos).
    image_size: frame side S in pixels (obs="image" only).

  Returns:
    TrajectoryDataset with N = R * L frames: obs float32 [N, 2] (state) or
    uint8 [N, S, S] (image), pos float32 [N, 2] (agent x, y), traj_id int32
    [N] (rollout index), t int32 [N] (0 .. L - 1), actions float32 [N, 2]
    (ACTION_SET[a] taken at each frame; zeros on a rollout's last), and
    meta describing the run (for images also the camera and the render
    throughput).

  Raises:
    ValueError: unsupported obs, non-positive sizes.
    DataError: no free start points can be sampled in the layout.
    render_lib.RenderError: obs="image" without an offscreen GL context.
  """
  if obs not in SUPPORTED_OBS:
    raise ValueError(f"unknown obs={obs!r}; expected one of {SUPPORTED_OBS}")
  if n_rollouts < 1 or rollout_len < 1:
    raise ValueError(f"n_rollouts and rollout_len must be >= 1, got "
                     f"{n_rollouts} and {rollout_len}")
  if obs == "image" and image_size < 1:
    raise ValueError(f"image_size must be >= 1, got {image_size}")
  began = time.perf_counter()
  rng = np.random.default_rng(seed)
  starts = layout.sample_free(rng, n_rollouts)  # [R, 2]
  actions = rng.integers(0, len(ACTION_SET),
                         size=(n_rollouts, rollout_len - 1))  # [R, L-1]

  model = mujoco.MjModel.from_xml_string(build_mjcf(layout))
  data = mujoco.MjData(model)
  positions = np.stack([simulate(model, data, start, rollout_actions)
                        for start, rollout_actions in zip(starts, actions)])
  # positions: float64 [R, L, 2].
  xy = positions.reshape(-1, 2).astype(np.float32)
  physics_s = time.perf_counter() - began

  meta = dict(
      source="data_gen.navigation",
      layout=layout.name,
      layout_source=layout.source,
      walls=layout.walls.tolist(),
      seed=seed,
      n_rollouts=n_rollouts,
      rollout_len=rollout_len,
      obs=obs,
      frame_skip=FRAME_SKIP,
      timestep=TIMESTEP,
      action_set=ACTION_SET.tolist(),
      step_size_mean=step_size_mean(layout, positions, actions),
  )
  if obs == "state":
    observations = xy
  else:
    began = time.perf_counter()
    with open_renderer(model, image_size) as renderer:
      opened = time.perf_counter()
      observations = renderer.render(xy.astype(np.float64))
    render_s = time.perf_counter() - opened
    meta.update(
        image_size=int(image_size),
        camera=CAMERA,
        camera_projection="orthographic",
        camera_view_half=CAMERA_VIEW_HALF,
        grey_levels=dict(outside=0, floor=FLOOR_LEVEL, wall=WALL_LEVEL,
                         agent=AGENT_LEVEL),
        mujoco_gl=os.environ.get("MUJOCO_GL", ""),
        physics_s=physics_s,
        render_setup_s=opened - began,
        render_s=render_s,
        render_fps=len(xy) / max(render_s, 1e-9),
    )
  # the action taken at each frame (ACTION_SET vectors); a rollout's last
  # frame takes none (zeros)
  taken = np.zeros((n_rollouts, rollout_len, 2), np.float32)
  taken[:, :-1] = ACTION_SET[actions]
  return TrajectoryDataset(
      obs=observations,
      traj_id=np.repeat(np.arange(n_rollouts, dtype=np.int32), rollout_len),
      t=np.tile(np.arange(rollout_len, dtype=np.int32), n_rollouts),
      pos=xy.copy(),
      meta=meta,
      actions=taken.reshape(-1, 2))


def step_size_mean(layout: layouts_lib.Layout, positions: np.ndarray,
                   actions: np.ndarray) -> float | None:
  """Mean per-axis displacement along the commanded axes of free steps.

  A step is non-blocked when it ends at least UNBLOCKED_CLEARANCE away from
  every wall (a blocked step ends touching one).

  Args:
    layout: the layout the rollouts ran in.
    positions: float [R, L, 2] agent positions.
    actions: int [R, L - 1] action indices.

  Returns:
    The mean, or None when there is no non-blocked step.
  """
  moves = np.abs(np.diff(positions, axis=1))  # [R, L-1, 2]
  commanded = ACTION_SET[actions] != 0.0  # [R, L-1, 2]
  ends = positions[:, 1:].reshape(-1, 2)
  unblocked = layout.is_free(ends, margin=UNBLOCKED_CLEARANCE).reshape(
      actions.shape)
  selected = commanded & unblocked[..., None]
  if not np.any(selected):
    return None
  return float(np.mean(moves[selected]))


def define_flags() -> None:
  """Defines the binary's flags.

  Called only when run as a program, so that importing this module never
  clashes with another program's flags.
  """
  flags.DEFINE_string("layout", "c_maze", "Layout name or path to a .json.")
  flags.DEFINE_string("obs", "state",
                      "'state' (agent x, y) or 'image' (grey top-down "
                      "frames).")
  flags.DEFINE_integer("image_size", DEFAULT_IMAGE_SIZE,
                       "Frame side in pixels (--obs=image).")
  flags.DEFINE_string("out", None, "Output .npz path.")
  flags.DEFINE_integer("n_rollouts", 1000, "Number of rollouts.")
  flags.DEFINE_integer("rollout_len", 10, "Frames per rollout.")
  flags.DEFINE_integer("seed", 0, "Random seed.")
  flags.mark_flag_as_required("out")


def main(argv: list[str]) -> int:
  """Generates a dataset and saves it; returns the exit status."""
  if len(argv) > 1:
    raise app.UsageError(f"unexpected arguments: {argv[1:]}")
  args = flags.FLAGS
  try:
    layout = layouts_lib.load_layout(args.layout)
    began = time.perf_counter()
    dataset = generate(layout, n_rollouts=args.n_rollouts,
                       rollout_len=args.rollout_len, seed=args.seed,
                       obs=args.obs, image_size=args.image_size)
    elapsed = time.perf_counter() - began
  except (ValueError, render_lib.RenderError) as e:
    # DataError is a ValueError.
    print(f"error: {e}", file=sys.stderr)
    return 1
  dataset.save(args.out)
  meta = dataset.meta
  n = dataset.num_frames
  if args.obs == "image":
    timing = (f"physics {meta['physics_s']:.2f} s "
              f"({n / max(meta['physics_s'], 1e-9):.0f} frames/s), "
              f"rendering {meta['render_s']:.2f} s "
              f"({meta['render_fps']:.0f} images/s of "
              f"{args.image_size}x{args.image_size}, plus "
              f"{meta['render_setup_s']:.2f} s GL setup)")
  else:
    timing = f"{elapsed:.2f} s ({n / max(elapsed, 1e-9):.0f} frames/s)"
  step = meta["step_size_mean"]
  print(f"wrote {args.out}: N={n} frames in {timing}, step_size_mean="
        f"{'n/a' if step is None else format(step, '.4f')}")
  return 0


if __name__ == "__main__":
  define_flags()
  app.run(main)
