"""The gymnasium navigation envs: ids, spaces, seeding, episode ends."""

import gymnasium
from gymnasium.utils.env_checker import check_env
import numpy as np
import pytest

from data_gen import layouts
from data_gen import nav_gym
from data_gen import navigation

STATE_IDS = ["p2v_jax/Nav-OpenRoom-v0", "p2v_jax/Nav-Table-v0",
             "p2v_jax/Nav-CMaze-v0", "p2v_jax/Nav-FourRooms-v0"]
IMAGE_IDS = ["p2v_jax/NavImage-OpenRoom-v0", "p2v_jax/NavImage-Table-v0",
             "p2v_jax/NavImage-CMaze-v0", "p2v_jax/NavImage-FourRooms-v0"]
# ACTION_SET row of (+0.5, 0): east.
EAST = int(np.flatnonzero(np.all(navigation.ACTION_SET == (0.5, 0.0),
                                 axis=1))[0])
SOUTH_WEST = int(np.flatnonzero(np.all(navigation.ACTION_SET == (-0.5, -0.5),
                                       axis=1))[0])


def test_register_envs_is_idempotent_and_names_every_id():
  assert nav_gym.register_envs() == STATE_IDS + IMAGE_IDS
  assert nav_gym.register_envs() == STATE_IDS + IMAGE_IDS
  for name in STATE_IDS + IMAGE_IDS:
    assert name in gymnasium.registry
    assert gymnasium.spec(name).max_episode_steps == 200


@pytest.mark.parametrize("name", STATE_IDS + IMAGE_IDS)
def test_ids_make_reset_and_step(name):
  env = gymnasium.make(name)
  image = "NavImage" in name
  assert env.action_space == gymnasium.spaces.Discrete(8)
  if image:
    assert env.observation_space.shape == (64, 64)
    assert env.observation_space.dtype == np.uint8
  else:
    assert env.observation_space.shape == (2,)
    assert env.observation_space.dtype == np.float32
  obs, info = env.reset(seed=0)
  assert env.observation_space.contains(obs)
  assert env.observation_space.contains(info["goal"])
  assert info["goal_xy"].shape == (2,) and not info["success"]
  for action in range(8):
    obs, reward, terminated, truncated, info = env.step(action)
    assert env.observation_space.contains(obs)
    assert reward == -1.0 and isinstance(terminated, bool)
    assert not truncated
    assert info["xy"].dtype == np.float32 and info["xy"].shape == (2,)
  env.close()


def test_check_env_passes_on_state_and_image_envs():
  for name in ("p2v_jax/Nav-CMaze-v0", "p2v_jax/NavImage-CMaze-v0"):
    env = gymnasium.make(name)
    # the unwrapped env keeps its spec, so the rgb_array mode is checked too
    check_env(env.unwrapped)
    env.close()


def test_image_obs_are_the_dataset_frames_of_the_true_positions():
  env = gymnasium.make("p2v_jax/NavImage-Table-v0")
  obs, info = env.reset(seed=3)
  layout = layouts.load_layout("table")
  np.testing.assert_array_equal(
      info["goal"], navigation.render_positions(layout,
                                                info["goal_xy"][None])[0])
  obs, _, _, _, info = env.step(EAST)
  np.testing.assert_array_equal(
      obs, navigation.render_positions(layout, info["xy"][None])[0])
  env.close()


def test_seed_fixes_start_and_goal():
  env = gymnasium.make("p2v_jax/Nav-CMaze-v0")
  other = gymnasium.make("p2v_jax/Nav-CMaze-v0")
  obs, info = env.reset(seed=7)
  again, info_again = other.reset(seed=7)
  np.testing.assert_array_equal(obs, again)
  np.testing.assert_array_equal(info["goal_xy"], info_again["goal_xy"])
  different, info_different = env.reset(seed=8)
  assert not np.array_equal(np.concatenate([obs, info["goal_xy"]]),
                            np.concatenate([different,
                                            info_different["goal_xy"]]))
  layout = layouts.load_layout("c_maze")
  assert layout.is_free(np.stack([obs, info["goal_xy"]])).all()
  assert np.linalg.norm(obs - info["goal_xy"]) >= 0.04
  env.close()
  other.close()


def test_step_next_to_goal_succeeds_and_terminates():
  env = gymnasium.make("p2v_jax/Nav-OpenRoom-v0")
  start = np.array([0.0, 0.1])
  goal = start + [0.06, 0.0]  # one eastward step (~0.025) lands within 0.04
  obs, info = env.reset(seed=0, options={"start": start, "goal": goal})
  np.testing.assert_allclose(obs, start, atol=1e-6)
  np.testing.assert_array_equal(info["goal"], goal.astype(np.float32))
  assert not info["success"]
  _, _, terminated, _, info = env.step(SOUTH_WEST)  # away from the goal
  assert not terminated and not info["success"]
  env.reset(options={"start": start, "goal": goal})
  obs, reward, terminated, truncated, info = env.step(EAST)
  assert terminated and info["success"] and not truncated
  assert reward == -1.0
  assert np.linalg.norm(info["xy"] - goal) < 0.04
  np.testing.assert_array_equal(obs, info["xy"])
  env.close()


def _steps_until_truncated(env, limit):
  """Pushes into the south-west corner (the goal is north-east) until the
  episode is truncated; returns the step count."""
  env.reset(seed=0, options={"start": [-0.2, -0.2], "goal": [0.2, 0.2]})
  for steps in range(1, limit + 2):
    _, _, terminated, truncated, _ = env.step(SOUTH_WEST)
    assert not terminated
    if truncated:
      return steps
  return None


def test_truncation_at_the_step_limit():
  env = gymnasium.make("p2v_jax/Nav-CMaze-v0")
  assert _steps_until_truncated(env, 200) == 200
  env.close()
  env = gymnasium.make("p2v_jax/Nav-CMaze-v0", max_episode_steps=7)
  assert _steps_until_truncated(env, 7) == 7
  env.close()
  direct = nav_gym.NavGymEnv("c_maze", max_episode_steps=5)
  assert _steps_until_truncated(direct, 5) == 5
  direct.close()


@pytest.mark.parametrize("action", [8, -1, 1.5, "1", True, np.array([1])])
def test_bad_action_raises(action):
  env = nav_gym.NavGymEnv("table")
  env.reset(seed=0)
  with pytest.raises(ValueError, match="action"):
    env.step(action)
  env.step(np.int64(3))  # numpy integers are fine
  env.close()


def test_bad_reset_options_raise():
  env = nav_gym.NavGymEnv("c_maze")
  with pytest.raises(ValueError, match="not free space"):
    env.reset(options={"start": [0.0, 0.0]})  # inside the c_maze wall
  with pytest.raises(ValueError, match="unknown reset option"):
    env.reset(options={"goal_xy": [0.2, 0.2]})
  with pytest.raises(ValueError, match="pair"):
    env.reset(options={"goal": [0.2]})
  env.close()


def test_rgb_array_render_tints_the_goal():
  env = gymnasium.make("p2v_jax/Nav-CMaze-v0", render_mode="rgb_array")
  env.reset(seed=0, options={"start": [-0.2, -0.2], "goal": [0.2, 0.2]})
  frame = env.render()
  assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
  row, col = np.round(navigation.world_to_pixel([[0.2, 0.2]])[0]).astype(int)
  assert frame[row, col, 0] == 255 and frame[row, col, 1] < 128
  env.close()
