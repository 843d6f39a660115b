"""A batched, stepped version of the MuJoCo navigation scene (for DQN).

The same scene and dynamics as data_gen.navigation (build_mjcf, simulate,
ACTION_SET): one environment step is `simulate` from the current position
with one action, so every step starts from rest (the original sets the agent
velocity to zero before each step) and the position is the whole state.
Starts and goals are uniform over the layout's free space, drawn the way
data_gen.navigation draws its rollout starts (`Layout.sample_free`).

Observations are the agent position (x, y) as float32. The environment is the
simulator, so it knows positions: `success` is its own success signal (true
distance below SUCCESS_RADIUS, as `info.success` in the original), meant for
evaluation only; a learner gets its reward from elsewhere. ImageNavEnv
renders the agents' frames instead and passes them through a featurizer
(e.g. a trained local metric's encoder).
"""

from __future__ import annotations

import numpy as np

from data_gen import layouts as layouts_lib
from data_gen import navigation
import mujoco  # pylint: disable=g-bad-import-order,wrong-import-order

SUCCESS_RADIUS = 0.04


class NavEnv:
  """`num_envs` independent point agents in one layout, stepped together.

  Attributes:
    layout: the arena layout.
    num_envs: batch size B.
    num_actions: 8 (navigation.ACTION_SET).
    obs_dim: 2.
  """

  num_actions = len(navigation.ACTION_SET)
  obs_dim = 2

  def __init__(self, layout: layouts_lib.Layout | str, num_envs: int,
               seed: int, success_radius: float = SUCCESS_RADIUS):
    """Builds the scene.

    Args:
      layout: a Layout, or a layout name / path for layouts.load_layout.
      num_envs: B >= 1 agents.
      seed: seed of the start / goal sampler (np.random.default_rng).
      success_radius: true distance below which `success` is True.
    """
    if num_envs < 1:
      raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    if isinstance(layout, str):
      layout = layouts_lib.load_layout(layout)
    self.layout = layout
    self.num_envs = num_envs
    self.success_radius = success_radius
    self._rng = np.random.default_rng(seed)
    self._model = mujoco.MjModel.from_xml_string(navigation.build_mjcf(layout))
    self._data = mujoco.MjData(self._model)
    self._pos = np.asarray(layout.sample_free(self._rng, num_envs),
                           np.float64)  # [B, 2]
    self._goal = self._pos.copy()

  @property
  def model(self) -> mujoco.MjModel:
    """The compiled scene (e.g. for a camera on it)."""
    return self._model

  def sample_free(self, n: int,
                  rng: np.random.Generator | None = None) -> np.ndarray:
    """n uniform free-space points: float64 [n, 2] (from the env's rng)."""
    return self.layout.sample_free(self._rng if rng is None else rng, n)

  def reset(self, starts: np.ndarray | None = None,
            goals: np.ndarray | None = None,
            rng: np.random.Generator | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """Places every agent at a start and gives it a goal.

    Args:
      starts: float [B, 2] positions, or None to sample free ones.
      goals: float [B, 2] goal positions, or None to sample free ones.
      rng: generator to sample from instead of the env's own (e.g. a fixed
        evaluation seed); starts are drawn before goals.

    Returns:
      (obs float32 [B, 2], goal float32 [B, 2]).
    """
    b = self.num_envs
    starts = self.sample_free(b, rng) if starts is None else starts
    goals = self.sample_free(b, rng) if goals is None else goals
    starts = np.asarray(starts, np.float64)
    goals = np.asarray(goals, np.float64)
    if starts.shape != (b, 2) or goals.shape != (b, 2):
      raise ValueError(f"starts and goals must be [{b}, 2], got "
                       f"{starts.shape} and {goals.shape}")
    self._pos = starts.copy()
    self._goal = goals.copy()
    return self.observation(), self._goal.astype(np.float32)

  def observation(self) -> np.ndarray:
    """float32 [B, 2] agent positions."""
    return self._pos.astype(np.float32)

  def step(self, actions: np.ndarray,
           active: np.ndarray | None = None) -> np.ndarray:
    """One environment step (FRAME_SKIP physics steps) of the active agents.

    Args:
      actions: int [B] indices into navigation.ACTION_SET.
      active: bool [B], or None for all; inactive agents do not move (and
        cost no simulation).

    Returns:
      obs float32 [B, 2].
    """
    actions = np.asarray(actions).reshape(-1)
    if actions.shape != (self.num_envs,):
      raise ValueError(f"actions must be [{self.num_envs}], got "
                       f"{actions.shape}")
    if np.any((actions < 0) | (actions >= self.num_actions)):
      raise ValueError(f"actions must be in [0, {self.num_actions}), got "
                       f"{actions}")
    active = (np.ones(self.num_envs, bool) if active is None
              else np.asarray(active, bool).reshape(-1))
    for i in np.flatnonzero(active):
      self._pos[i] = navigation.simulate(self._model, self._data,
                                         self._pos[i], actions[i:i + 1])[1]
    return self.observation()

  def success(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The environment's success signal: ||obs - goal|| < radius, bool [B]."""
    obs = np.asarray(obs, np.float64)
    goal = np.asarray(goal, np.float64)
    return np.linalg.norm(obs - goal, axis=-1) < self.success_radius


class ImageNavEnv:
  """A NavEnv seen through the top-down camera (for a DQN on image input).

  Every observation is `featurize(frames)`: the agents' frames, rendered as
  data_gen.navigation renders a dataset (render_positions), mapped to
  float32 [B, D] vectors (e.g. a trained local metric's conv features).
  Goals are the features of the goal position's frame. `success` still
  compares true positions (the simulator's own signal, for evaluation),
  whatever it is passed.
  """

  num_actions = NavEnv.num_actions

  def __init__(self, layout: layouts_lib.Layout | str, num_envs: int,
               seed: int, featurize, image_size: int,
               success_radius: float = SUCCESS_RADIUS):
    """Builds the scene and its camera.

    Args:
      layout, num_envs, seed, success_radius: as NavEnv.
      featurize: uint8 [B, S, S] frames -> float32 [B, D].
      image_size: frame side S in pixels.
    """
    self.env = NavEnv(layout, num_envs, seed, success_radius)
    self.num_envs = num_envs
    self._featurize = featurize
    self._renderer = navigation.open_renderer(self.env.model, image_size)
    self._goal_pos = self.env.observation()

  def frames(self, positions: np.ndarray) -> np.ndarray:
    """uint8 [B, S, S] frames with the agents at `positions` [B, 2]."""
    return self._renderer.render(np.asarray(positions, np.float64))

  def _observe(self, positions: np.ndarray) -> np.ndarray:
    return np.asarray(self._featurize(self.frames(positions)), np.float32)

  def reset(self, starts: np.ndarray | None = None,
            goals: np.ndarray | None = None,
            rng: np.random.Generator | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """As NavEnv.reset; returns (features [B, D], goal features [B, D])."""
    pos, goal = self.env.reset(starts, goals, rng)
    self._goal_pos = goal
    return self._observe(pos), self._observe(goal)

  def step(self, actions: np.ndarray,
           active: np.ndarray | None = None) -> np.ndarray:
    """As NavEnv.step; returns features [B, D]."""
    return self._observe(self.env.step(actions, active))

  def success(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """True distance of the agents to their goals < radius, bool [B]."""
    del obs, goal  # features: the simulator scores true positions
    return self.env.success(self.env.observation(), self._goal_pos)

  def close(self) -> None:
    self._renderer.close()
