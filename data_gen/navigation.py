r"""Random-exploration rollouts of a point agent in a walled MuJoCo arena.

The only module in the project that imports mujoco. The scene follows the
original Plan2Vec navigation environment: a box agent of half-size 0.04 on two
slide joints (x, y) driven by motors (gear 10, ctrl in [-1, 1]), timestep 0.01
with the RK4 integrator, 10 physics steps per environment step, and the agent
velocity set to zero before every environment step, so one step moves about
0.025 per axis. Gravity is off (the scene is planar, seen from above); the
agent collides with the border walls and the layout's wall boxes only.

Usage:
  python -m data_gen.navigation --layout=c_maze --obs=state --out=FILE.npz \
      [--n_rollouts=1000 --rollout_len=10 --seed=0]
"""

from __future__ import annotations

import sys
import time

from absl import app
from absl import flags
import mujoco
import numpy as np

from data_gen import layouts as layouts_lib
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
CAMERA_HEIGHT = 0.74
CAMERA_FOVY = 45
# A step counts as non-blocked for the step-size statistic when it ends at
# least this far from every wall.
UNBLOCKED_CLEARANCE = 0.002
SUPPORTED_OBS = ("state",)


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
  </visual>
  <default>
    <geom contype="1" conaffinity="1" condim="1" solref="{CONTACT_SOLREF}"
          solimp="{CONTACT_SOLIMP}"/>
    <default class="border">
      <geom type="box" rgba="0.35 0.35 0.4 1"/>
    </default>
    <default class="wall">
      <geom type="box" rgba="0.3 0.3 0.35 1"/>
    </default>
  </default>
  <worldbody>
    <light name="sun" pos="0 0 1" dir="0 0 -1" directional="true"/>
    <camera name="top" pos="0 0 {CAMERA_HEIGHT}" xyaxes="1 0 0 0 1 0"
            fovy="{CAMERA_FOVY}"/>
    <geom name="floor" type="plane" size="{border_long} {border_long} 0.01"
          contype="0" conaffinity="0" rgba="0.9 0.9 0.85 1"/>
{walls_xml}
    <body name="agent" pos="0 0 {WALL_HALF_HEIGHT}">
      <joint name="x" axis="1 0 0" {joint_attrs}/>
      <joint name="y" axis="0 1 0" {joint_attrs}/>
      <geom name="agent" type="box" mass="{AGENT_MASS}"
            size="{layouts_lib.AGENT_HALF} {layouts_lib.AGENT_HALF} \
{WALL_HALF_HEIGHT}" rgba="0.85 0.3 0.2 1"/>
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


def generate(layout: layouts_lib.Layout, n_rollouts: int = 1000,
             rollout_len: int = 10, seed: int = 0,
             obs: str = "state") -> TrajectoryDataset:
  """Random-action rollouts from uniformly random free start points.

  Args:
    layout: arena layout.
    n_rollouts: number of rollouts R.
    rollout_len: frames per rollout L (the start plus L - 1 actions).
    seed: seed of np.random.default_rng; equal arguments give identical
      arrays.
    obs: observation type; only "state" (agent x, y) is implemented.

  Returns:
    TrajectoryDataset with N = R * L frames: obs float32 [N, 2] and pos
    float32 [N, 2] (agent x, y), traj_id int32 [N] (rollout index), t int32
    [N] (0 .. L - 1), and meta describing the run.

  Raises:
    ValueError: unsupported obs or non-positive sizes.
    DataError: no free start points can be sampled in the layout.
  """
  if obs not in SUPPORTED_OBS:
    raise ValueError(f"obs={obs!r} is not implemented yet")
  if n_rollouts < 1 or rollout_len < 1:
    raise ValueError(f"n_rollouts and rollout_len must be >= 1, got "
                     f"{n_rollouts} and {rollout_len}")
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
  return TrajectoryDataset(
      obs=xy,
      traj_id=np.repeat(np.arange(n_rollouts, dtype=np.int32), rollout_len),
      t=np.tile(np.arange(rollout_len, dtype=np.int32), n_rollouts),
      pos=xy.copy(),
      meta=meta)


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
  flags.DEFINE_string("obs", "state", "Observation type (only 'state').")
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
                       obs=args.obs)
    elapsed = time.perf_counter() - began
  except ValueError as e:  # DataError is a ValueError.
    print(f"error: {e}", file=sys.stderr)
    return 1
  dataset.save(args.out)
  step = dataset.meta["step_size_mean"]
  print(f"wrote {args.out}: N={dataset.num_frames} frames in "
        f"{elapsed:.2f} s ({dataset.num_frames / max(elapsed, 1e-9):.0f} "
        f"frames/s), step_size_mean="
        f"{'n/a' if step is None else format(step, '.4f')}")
  return 0


if __name__ == "__main__":
  define_flags()
  app.run(main)
