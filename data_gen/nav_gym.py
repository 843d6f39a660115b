"""The MuJoCo navigation tasks behind gymnasium's API (one agent per env).

`NavGymEnv` wraps data_gen.nav_env.NavEnv with num_envs=1: the same scene,
dynamics (one step = FRAME_SKIP physics steps from rest, about 0.025 per
axis), the 8 discrete actions of data_gen.navigation.ACTION_SET and the same
success test (true distance to the goal below SUCCESS_RADIUS = 0.04).
Importing this module registers, for the shipped layouts open_room, table,
c_maze and four_rooms (CamelCase in the id: OpenRoom, Table, CMaze,
FourRooms):

  p2v_jax/Nav-<Layout>-v0       obs: agent (x, y), float32 (2,)
  p2v_jax/NavImage-<Layout>-v0  obs: grey top-down frame, uint8 (S, S), S = 64

so `gymnasium.make("p2v_jax/Nav-CMaze-v0")` works after
`import data_gen.nav_gym`. Frames are rendered exactly as the navigation
datasets render theirs (navigation.render_positions: uint8 [S, S], row 0
north, no channel axis), so a model trained on a dataset's `obs` takes them
as they are.

Episodes:
  reset  start and goal uniform over the layout's free space
         (Layout.sample_free) from gymnasium's `self.np_random`, so
         `reset(seed=s)` always gives the same pair; a sampled goal is drawn
         again while it lies within the success radius of the start (a fresh
         episode is never solved at reset). `options={"start": xy, "goal":
         xy}` (either or both, float (2,), in free space) fixes them.
         info["goal"] is the goal observation (state (2,) or frame (S, S)).
  reward -1.0 every step (`step_reward`), so the return is minus the
         episode length. It carries no information beyond the termination
         signal; Plan2Vec-style learners bring their own reward and should
         ignore it.
  terminated  the true position is within the success radius of the goal
         (info["success"]).
  truncated   after `max_episode_steps` steps, 200 by default (the registered
         ids apply it through gymnasium's TimeLimit; override with
         `gymnasium.make(id, max_episode_steps=N)`). The longest shortest
         path in the shipped layouts is about 36 steps (c_maze, corner to
         corner around the wall) and the project's own evaluation horizon is
         50, so 200 leaves an exploring agent room while bounding episodes.

info["xy"] (true position, float32 (2,)), info["goal_xy"] (true goal) and
info["success"] are ground truth from the simulator: for evaluation only.
render_mode="rgb_array" gives uint8 (R, R, 3) top-down frames (the grey
scene in three channels, the success disc around the goal tinted red).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
from gymnasium import spaces
import numpy as np

from data_gen import layouts as layouts_lib
from data_gen import nav_env
from data_gen import navigation

NAMESPACE = "p2v_jax"
# Shipped layout name -> its CamelCase name in the env ids.
LAYOUT_ID_NAMES = {"open_room": "OpenRoom", "table": "Table",
                   "c_maze": "CMaze", "four_rooms": "FourRooms"}
OBS_TYPES = ("state", "image")
DEFAULT_MAX_EPISODE_STEPS = 200
DEFAULT_STEP_REWARD = -1.0
# Physics time of one env step: FRAME_SKIP * TIMESTEP = 0.1 s.
RENDER_FPS = round(1.0 / (navigation.FRAME_SKIP * navigation.TIMESTEP))
# Sampled goals closer than the success radius to the start are redrawn at
# most this many times.
_MAX_GOAL_DRAWS = 1000


def env_id(layout: str, obs_type: str = "state") -> str:
  """The registered id of a shipped layout, e.g. 'p2v_jax/Nav-CMaze-v0'."""
  if layout not in LAYOUT_ID_NAMES:
    raise ValueError(f"no registered env for layout {layout!r}; registered "
                     f"layouts: {sorted(LAYOUT_ID_NAMES)}")
  if obs_type not in OBS_TYPES:
    raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {obs_type!r}")
  kind = "Nav" if obs_type == "state" else "NavImage"
  return f"{NAMESPACE}/{kind}-{LAYOUT_ID_NAMES[layout]}-v0"


class NavGymEnv(gymnasium.Env):
  """One point agent in a navigation layout, with a goal (see module doc).

  Attributes:
    layout: the arena layout.
    obs_type: "state" or "image".
    image_size: frame side S of image observations.
    observation_space: Box float32 (2,) in [-ARENA_HALF, ARENA_HALF] (state)
      or Box uint8 (S, S) in [0, 255] (image).
    action_space: Discrete(8), indices into navigation.ACTION_SET.
    max_episode_steps: truncation limit of this env itself (None: none; the
      registered ids leave it to gymnasium's TimeLimit).
  """

  metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"],
                                        "render_fps": RENDER_FPS}

  def __init__(self, layout: layouts_lib.Layout | str = "c_maze",
               obs_type: str = "state",
               image_size: int = navigation.DEFAULT_IMAGE_SIZE,
               max_episode_steps: int | None = DEFAULT_MAX_EPISODE_STEPS,
               step_reward: float = DEFAULT_STEP_REWARD,
               success_radius: float = nav_env.SUCCESS_RADIUS,
               render_mode: str | None = None,
               render_size: int | None = None):
    """Builds the scene (the GL context opens on the first frame needed).

    Args:
      layout: a Layout, or a layout name / path for layouts.load_layout.
      obs_type: "state" (agent x, y) or "image" (grey top-down frames).
      image_size: frame side S in pixels for obs_type="image".
      max_episode_steps: steps after which `truncated` is True, or None.
      step_reward: reward of every step.
      success_radius: true distance to the goal below which the episode
        terminates.
      render_mode: None or "rgb_array".
      render_size: side of render() frames; None: image_size.
    """
    if obs_type not in OBS_TYPES:
      raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {obs_type!r}")
    if render_mode is not None and render_mode not in self.metadata[
        "render_modes"]:
      raise ValueError(f"render_mode must be None or one of "
                       f"{self.metadata['render_modes']}, got {render_mode!r}")
    if image_size < 1:
      raise ValueError(f"image_size must be >= 1, got {image_size}")
    if max_episode_steps is not None and max_episode_steps < 1:
      raise ValueError(f"max_episode_steps must be >= 1 or None, got "
                       f"{max_episode_steps}")
    self._nav = nav_env.NavEnv(layout, num_envs=1, seed=0,
                               success_radius=success_radius)
    self.layout = self._nav.layout
    self.obs_type = obs_type
    self.image_size = int(image_size)
    self.render_size = int(image_size if render_size is None else render_size)
    self.max_episode_steps = max_episode_steps
    self.step_reward = float(step_reward)
    self.render_mode = render_mode
    self.action_space = spaces.Discrete(nav_env.NavEnv.num_actions)
    if obs_type == "state":
      half = layouts_lib.ARENA_HALF
      self.observation_space = spaces.Box(-half, half, shape=(2,),
                                          dtype=np.float32)
    else:
      self.observation_space = spaces.Box(
          0, 255, shape=(self.image_size, self.image_size), dtype=np.uint8)
    self._renderers = {}  # frame side -> navigation TopDownRenderer
    self._goal_xy = np.zeros(2, np.float64)
    self._elapsed_steps = 0

  # --- frames -------------------------------------------------------------

  def _frame(self, xy: np.ndarray, size: int) -> np.ndarray:
    """uint8 [size, size] grey frame with the agent at xy (float [2])."""
    if size not in self._renderers:
      self._renderers[size] = navigation.open_renderer(self._nav.model, size)
    return self._renderers[size].render(
        np.asarray(xy, np.float64).reshape(1, 2))[0]

  def _observe(self, xy: np.ndarray) -> np.ndarray:
    """The observation at position xy: float32 (2,) or uint8 (S, S)."""
    if self.obs_type == "state":
      return np.array(xy, np.float32)
    return self._frame(xy, self.image_size)

  def _xy(self) -> np.ndarray:
    """float32 (2,): the agent's true position."""
    return self._nav.observation()[0]

  def _success(self) -> bool:
    return bool(self._nav.success(self._xy()[None], self._goal_xy[None])[0])

  # --- gymnasium API --------------------------------------------------------

  def _position_option(self, options: dict[str, Any], key: str
                       ) -> np.ndarray | None:
    """options[key] as float64 (2,) in free space, or None if absent."""
    if options.get(key) is None:
      return None
    xy = np.asarray(options[key], np.float64)
    if xy.shape != (2,) or not np.all(np.isfinite(xy)):
      raise ValueError(f"options[{key!r}] must be a finite (x, y) pair, got "
                       f"{options[key]!r}")
    if not self.layout.is_free(xy[None])[0]:
      raise ValueError(f"options[{key!r}] = {xy.tolist()} is not free space "
                       f"in layout {self.layout.name!r} (the agent, half "
                       f"size {layouts_lib.AGENT_HALF}, would overlap a wall)")
    return xy

  def reset(self, *, seed: int | None = None,
            options: dict[str, Any] | None = None
            ) -> tuple[np.ndarray, dict[str, Any]]:
    """Starts an episode.

    Args:
      seed: seeds `self.np_random` (gymnasium's rule: only when given).
      options: optional "start" / "goal", float (x, y) in free space.

    Returns:
      (obs, info): obs float32 (2,) or uint8 (S, S); info with "goal" (the
      goal observation, like obs), "goal_xy" and "xy" (float32 (2,), ground
      truth) and "success" (bool; False unless options put the goal within
      the success radius of the start).
    """
    super().reset(seed=seed)
    options = dict(options or {})
    unknown = sorted(set(options) - {"start", "goal"})
    if unknown:
      raise ValueError(f"unknown reset option(s) {unknown}; expected 'start' "
                       "and / or 'goal'")
    start = self._position_option(options, "start")
    goal = self._position_option(options, "goal")
    rng = self.np_random
    if start is None:
      start = self.layout.sample_free(rng, 1)[0]
    if goal is None:
      for _ in range(_MAX_GOAL_DRAWS):
        goal = self.layout.sample_free(rng, 1)[0]
        if np.linalg.norm(goal - start) >= self._nav.success_radius:
          break
      else:
        raise ValueError(f"no goal farther than the success radius from "
                         f"start {start.tolist()} in {_MAX_GOAL_DRAWS} draws")
    self._nav.reset(starts=start[None], goals=goal[None])
    self._goal_xy = goal.astype(np.float64)
    self._elapsed_steps = 0
    xy = self._xy()
    info = {"goal": self._observe(self._goal_xy.astype(np.float32)),
            "goal_xy": self._goal_xy.astype(np.float32), "xy": xy.copy(),
            "success": self._success()}
    return self._observe(xy), info

  def step(self, action) -> tuple[np.ndarray, float, bool, bool,
                                  dict[str, Any]]:
    """One environment step.

    Args:
      action: an int in [0, 8) (Python or numpy integer, or a 0-d int array).

    Returns:
      (obs, reward, terminated, truncated, info): reward = step_reward;
      terminated = info["success"]; truncated once max_episode_steps steps
      have been taken (both are True when success comes on the last step);
      info with "xy", "goal_xy" (float32 (2,)) and "success".

    Raises:
      ValueError: action not in the action space.
    """
    if isinstance(action, (bool, np.bool_)) or not self.action_space.contains(
        action):
      raise ValueError(f"action must be an integer in [0, "
                       f"{self.action_space.n}), got {action!r}")
    self._nav.step(np.asarray([int(action)]))
    self._elapsed_steps += 1
    xy = self._xy()
    terminated = self._success()
    truncated = (self.max_episode_steps is not None
                 and self._elapsed_steps >= self.max_episode_steps)
    info = {"xy": xy.copy(), "goal_xy": self._goal_xy.astype(np.float32),
            "success": terminated}
    return self._observe(xy), self.step_reward, terminated, truncated, info

  def render(self) -> np.ndarray | None:
    """render_mode="rgb_array": uint8 (R, R, 3), R = render_size, else None.

    The grey scene repeated in three channels, with the disc of the success
    radius around the goal tinted red (red 255, green and blue halved).
    """
    if self.render_mode != "rgb_array":
      return None
    size = self.render_size
    grey = self._frame(self._xy(), size)
    rgb = np.repeat(grey[:, :, None], 3, axis=2)
    rows, cols = np.mgrid[0:size, 0:size]
    pixel_xy = navigation.pixel_to_world(
        np.stack([rows.ravel(), cols.ravel()], axis=1), size)
    near_goal = (np.linalg.norm(pixel_xy - self._goal_xy, axis=1)
                 < self._nav.success_radius).reshape(size, size)
    rgb[near_goal, 0] = 255
    rgb[near_goal, 1:] //= 2
    return rgb

  def close(self) -> None:
    """Frees the GL contexts (safe to call more than once)."""
    for renderer in self._renderers.values():
      renderer.close()
    self._renderers = {}
    super().close()


def register_envs() -> list[str]:
  """Registers the Nav / NavImage ids of the shipped layouts (idempotent).

  Returns:
    The ids, state ids first.
  """
  ids = []
  for obs_type in OBS_TYPES:
    for layout in LAYOUT_ID_NAMES:
      name = env_id(layout, obs_type)
      ids.append(name)
      if name in gymnasium.registry:
        continue
      gymnasium.register(
          id=name, entry_point=f"{__name__}:NavGymEnv",
          max_episode_steps=DEFAULT_MAX_EPISODE_STEPS,
          kwargs=dict(layout=layout, obs_type=obs_type,
                      max_episode_steps=None))
  return ids


register_envs()
