"""DQN baseline: hand-checked TD targets, HER relabelling, the replay ring,
learning on a tiny grid world, determinism, no recompiles, and the MuJoCo
stepping env against data_gen.navigation."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from p2v_jax.baselines import dqn_agent
from p2v_jax import nets
from p2v_jax import training
from p2v_jax.metric_writer import MetricWriter

# ---------------------------------------------------------------------------
# A deterministic numpy grid world (no mujoco): the agent and goal are cells
# of a SIZE x SIZE grid, observations are cell coordinates, and the 8
# actions move one cell in the directions of navigation.ACTION_SET (clipped
# at the border).

SIZE = 5
MOVES = np.array([(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)
                  if (dx, dy) != (0, 0)])


class GridEnv:
  num_actions = 8

  def __init__(self, num_envs, seed):
    self.num_envs = num_envs
    self._rng = np.random.default_rng(seed)
    self._pos = np.zeros((num_envs, 2), np.int64)

  def reset(self, starts=None, goals=None, rng=None):
    rng = self._rng if rng is None else rng
    self._pos = rng.integers(0, SIZE, (self.num_envs, 2))
    self._goal = rng.integers(0, SIZE, (self.num_envs, 2))
    if starts is not None:
      self._pos, self._goal = np.asarray(starts), np.asarray(goals)
    return self._pos.astype(np.float32), self._goal.astype(np.float32)

  def step(self, actions, active=None):
    active = np.ones(self.num_envs, bool) if active is None else active
    moved = np.clip(self._pos + MOVES[actions], 0, SIZE - 1)
    self._pos = np.where(active[:, None], moved, self._pos)
    return self._pos.astype(np.float32)

  def success(self, obs, goal):
    return np.abs(obs - goal).max(-1) < 0.5


def grid_reached(obs, goal):
  """The 'learned' reward of the tests: same cell."""
  return jnp.max(jnp.abs(obs - goal), axis=-1) < 0.5


def random_success_rate(episodes, horizon, seed):
  env = GridEnv(episodes, seed)
  rng = np.random.default_rng(seed + 1)
  obs, goal = env.reset()
  done = env.success(obs, goal)
  for _ in range(horizon):
    obs = env.step(rng.integers(0, 8, episodes), ~done)
    done |= env.success(obs, goal)
  return float(done.mean())


GRID_KW = dict(horizon=10, hidden=(64, 64), batch_size=64, replay_size=5000,
               updates_per_step=1.0, updates_per_call=25, target_tau=0.05)

# ---------------------------------------------------------------------------
# Per-transition math.


def test_td_target_by_hand():
  gamma = 0.98
  # (r_t, discount_t, q_t, a_tm1, q_tm1): non-terminal, terminal, and a
  # non-terminal whose best next value is negative.
  r = jnp.array([-1.0, -1.0, -1.0])
  discount = jnp.array([gamma, 0.0, gamma])
  q_t = jnp.array([[1.0, -2.0, 0.5], [5.0, 7.0, 9.0], [-3.0, -4.0, -5.0]])
  target = jax.vmap(dqn_agent.td_target)(r, discount, q_t)
  # -1 + 0.98 * 1 = -0.02; terminal: -1; -1 + 0.98 * (-3) = -3.94.
  np.testing.assert_allclose(target, [-0.02, -1.0, -3.94], rtol=1e-6)
  q_tm1 = jnp.array([[0.0, 0.5, 0.0], [-2.0, 0.0, 0.0], [0.0, 0.0, -4.0]])
  a_tm1 = jnp.array([1, 0, 2])
  error = jax.vmap(dqn_agent.q_learning_error)(q_tm1, a_tm1, r, discount, q_t)
  # -0.02 - 0.5; -1 - (-2); -3.94 - (-4).
  np.testing.assert_allclose(error, [-0.52, 1.0, 0.06], rtol=1e-5,
                             atol=1e-6)
  # The target is under stop_gradient: no gradient reaches q_t.
  grad_q_t = jax.grad(lambda q: jnp.sum(jax.vmap(dqn_agent.q_learning_error)(
      q_tm1, a_tm1, r, discount, q)))(q_t)
  np.testing.assert_array_equal(grad_q_t, 0.0)
  with pytest.raises(ValueError):
    dqn_agent.td_target(r, discount[0], q_t[0])


# ---------------------------------------------------------------------------
# Replay buffer and hindsight relabelling.


def episodes(values, horizon, lengths):
  """[B, T + 1, 2] obs with obs[e, k] = (values[e], k), padded past length."""
  b = len(values)
  k = np.minimum(np.arange(horizon + 1)[None], np.array(lengths)[:, None])
  obs = np.stack([np.broadcast_to(np.array(values)[:, None], (b, horizon + 1)),
                  k], -1).astype(np.float32)
  action = np.tile(np.arange(horizon, dtype=np.int32), (b, 1))
  goal = np.stack([np.array(values), -np.ones(b)], -1).astype(np.float32)
  return obs, action, goal, np.array(lengths, np.int32)


def test_buffer_wraps_and_skips_empty_episodes():
  buf = dqn_agent.buffer_init(capacity=3, horizon=4, obs_dim=2)
  buf = dqn_agent.buffer_add(buf, *episodes([10, 11], 4, [4, 2]))
  assert (int(buf.insert), int(buf.size)) == (2, 2)
  # 12 is empty (skipped); 13 lands in slot 2 and 14 wraps onto slot 0.
  buf = dqn_agent.buffer_add(buf, *episodes([12, 13, 14], 4, [0, 3, 1]))
  assert (int(buf.insert), int(buf.size)) == (1, 3)
  np.testing.assert_array_equal(buf.obs[:, 0, 0], [14, 11, 13])
  np.testing.assert_array_equal(buf.length, [1, 2, 3])
  np.testing.assert_array_equal(buf.goal[:, 0], [14, 11, 13])
  # More episodes than slots in one call: 15 -> 1 is overwritten by 18.
  buf = dqn_agent.buffer_add(buf, *episodes([15, 16, 17, 18], 4, [1, 2, 3, 4]))
  np.testing.assert_array_equal(buf.obs[:, 0, 0], [17, 18, 16])
  np.testing.assert_array_equal(buf.length, [3, 4, 2])
  assert (int(buf.insert), int(buf.size)) == (2, 3)


def test_future_index_by_hand():
  # t = 1 in an episode of 4 transitions: the future states are 2, 3, 4.
  got = [int(dqn_agent.future_index(jnp.float32(u), jnp.int32(1), jnp.int32(4)))
         for u in (0.0, 0.34, 0.67, 0.999)]
  assert got == [2, 3, 4, 4]
  # the last transition can only take its own next state
  assert int(dqn_agent.future_index(jnp.float32(0.9), jnp.int32(3),
                              jnp.int32(4))) == 4


def test_her_relabelling_takes_future_states_of_the_same_episode():
  buf = dqn_agent.buffer_init(capacity=4, horizon=5, obs_dim=2)
  buf = dqn_agent.buffer_add(buf, *episodes([0, 1, 2], 5, [3, 1, 5]))
  key = jax.random.key(0)
  batch = dqn_agent.sample_batch(key, buf, 2000, her_fraction=1.0)
  ep, t, gt = map(np.asarray, (batch.episode, batch.t, batch.goal_t))
  length = np.array([3, 1, 5, 0])[ep]
  assert set(ep) == {0, 1, 2}  # the empty slot 3 is never drawn
  assert np.all((t >= 0) & (t < length))
  assert np.all((gt > t) & (gt <= length))
  np.testing.assert_array_equal(batch.obs, np.stack([ep, t], -1))
  np.testing.assert_array_equal(batch.next_obs, np.stack([ep, t + 1], -1))
  np.testing.assert_array_equal(batch.goal, np.stack([ep, gt], -1))
  # every future state of a transition is drawn: (t=0, length 5) -> 1..5
  assert set(gt[(ep == 2) & (t == 0)]) == {1, 2, 3, 4, 5}
  # transitions are uniform: episode 2 holds 5 of the 9
  assert abs(np.mean(ep == 2) - 5 / 9) < 0.05
  plain = dqn_agent.sample_batch(key, buf, 500, her_fraction=0.0)
  np.testing.assert_array_equal(plain.goal_t, -1)
  np.testing.assert_array_equal(
      plain.goal, np.stack([plain.episode, -np.ones(500)], -1))


# ---------------------------------------------------------------------------
# The jitted update, learning, determinism.


def test_update_chunk_does_not_recompile(compile_log):
  net, params = nets.init_network(
      lambda rngs: dqn_agent.QNetwork(2, 8, np.zeros(2), np.ones(2), hidden=(16,),
                                rngs=rngs), 0)
  optimizer = optax.adam(1e-3)
  chunk = dqn_agent.make_update_chunk(
      net, optimizer, grid_reached, batch_size=32, gamma=0.98,
      her_fraction=0.5, target_tau=0.1, huber_delta=1.0, updates_per_call=4,
      seed=0)
  buf = dqn_agent.buffer_add(dqn_agent.buffer_init(8, 5, 2),
                       *episodes([0, 1, 2], 5, [3, 1, 5]))
  state = training.init_state(params, optimizer, with_target=True)
  with compile_log() as first:
    state, _ = chunk(state, buf)
  assert "jit(chunk)" in first
  buf = dqn_agent.buffer_add(buf, *episodes([3, 4, 5], 5, [2, 2, 2]))
  with compile_log() as second:
    state, metrics = chunk(state, buf)
  assert second == []
  assert int(state.step) == 8
  assert set(metrics) == {"dqn/loss", "dqn/mean_q", "dqn/reached_fraction"}
  assert all(np.isfinite(float(v)) for v in metrics.values())


@pytest.mark.slow
def test_dqn_learns_the_grid_and_is_deterministic():
  q, log = dqn_agent.train_dqn(GridEnv(8, seed=0), grid_reached, env_steps=2000,
                         seed=0, **GRID_KW)
  assert log[-1]["env_steps"] == 2000
  assert sum(1 for _ in log) > 0 and all(np.isfinite(r.get("dqn/loss", 0.0))
                                         for r in log)
  learned = dqn_agent.evaluate_dqn(GridEnv(100, seed=5), q, episodes=300,
                             horizon=8, seed=7)
  chance = random_success_rate(300, horizon=8, seed=7)
  assert learned > 0.9 and learned > chance + 0.4, (learned, chance)
  # same seed (and same env seed) -> the same parameters, bit for bit
  q_again, _ = dqn_agent.train_dqn(GridEnv(8, seed=0), grid_reached,
                             env_steps=2000, seed=0, **GRID_KW)
  for a, b in zip(jax.tree_util.tree_leaves(q.params),
                  jax.tree_util.tree_leaves(q_again.params)):
    np.testing.assert_array_equal(a, b)


def test_evaluate_dqn_on_given_pairs_pads_the_last_batch():
  q, _ = dqn_agent.train_dqn(GridEnv(8, seed=0), grid_reached, env_steps=50,
                       seed=0, **GRID_KW)
  starts = np.array([[0, 0], [1, 1], [2, 2], [3, 3], [4, 4]], np.float32)
  goals = starts.copy()
  goals[[1, 3]] = [[6, 6], [0, 6]]  # two far goals, three already reached
  # horizon 0: only the pairs that start inside the goal succeed; 5 pairs on
  # 4 envs, so the padded slot of the second batch must not count
  rate = dqn_agent.evaluate_dqn(GridEnv(4, seed=1), q, horizon=0, starts=starts,
                          goals=goals)
  assert rate == pytest.approx(3 / 5)
  with pytest.raises(ValueError, match="both"):
    dqn_agent.evaluate_dqn(GridEnv(4, seed=1), q, starts=starts)


def test_evaluate_dqn_compiles_its_acting_function_once(compile_log):
  q, _ = dqn_agent.train_dqn(GridEnv(8, seed=0), grid_reached, env_steps=50,
                       seed=0, **GRID_KW)
  with compile_log() as first:
    dqn_agent.evaluate_dqn(GridEnv(4, seed=1), q, episodes=8, horizon=4, seed=0)
  with compile_log() as second:
    dqn_agent.evaluate_dqn(GridEnv(4, seed=1), q, episodes=8, horizon=4, seed=1)
  assert any("epsilon_greedy" in name for name in first), first
  assert not any("epsilon_greedy" in name for name in second), second


def test_budget_is_exact_and_counts_only_taken_steps():
  env = GridEnv(8, seed=1)
  _, log = dqn_agent.train_dqn(env, grid_reached, env_steps=37, seed=3,
                         **GRID_KW)
  assert log[-1]["env_steps"] == 37
  assert log[-1]["updates"] <= 37


def test_rounds_are_written_and_a_nan_loss_stops(tmp_path):
  path = tmp_path / "metrics.jsonl"
  _, log = dqn_agent.train_dqn(GridEnv(8, seed=1), grid_reached, env_steps=120,
                         seed=3, writer=MetricWriter(path), **GRID_KW)
  with open(path) as f:
    rows = [json.loads(line) for line in f]
  assert [r["step"] for r in rows] == [r["env_steps"] for r in log]
  assert {r["stage"] for r in rows} == {"dqn"} and rows[-1]["step"] == 120
  assert rows[-1]["dqn/loss"] == log[-1]["dqn/loss"]
  # an infinite learning rate makes the parameters, then the loss, NaN
  with pytest.raises(FloatingPointError, match="dqn/loss"):
    dqn_agent.train_dqn(GridEnv(8, seed=1), grid_reached, env_steps=400, seed=3,
                  **dict(GRID_KW, learning_rate=float("inf")))


# ---------------------------------------------------------------------------
# The MuJoCo stepping env.


def test_nav_env_steps_like_the_generator():
  # pylint: disable=import-outside-toplevel
  from data_gen import layouts, nav_env, navigation
  import mujoco
  layout = layouts.load_layout("c_maze")
  env = nav_env.NavEnv(layout, num_envs=3, seed=0)
  obs, goal = env.reset()
  assert obs.shape == goal.shape == (3, 2) and obs.dtype == np.float32
  assert np.all(layout.is_free(obs)) and np.all(layout.is_free(goal))
  start = env._pos.copy()  # pylint: disable=protected-access
  actions = np.random.default_rng(0).integers(0, 8, size=(12, 3))
  path = [obs]
  for a in actions:
    path.append(env.step(a, active=np.array([True, True, False])))
  path = np.stack(path, 1)  # [3, 13, 2]
  model = mujoco.MjModel.from_xml_string(navigation.build_mjcf(layout))
  data = mujoco.MjData(model)
  for i in range(2):
    ref = navigation.simulate(model, data, start[i], actions[:, i])
    np.testing.assert_allclose(path[i], ref, atol=1e-6)
  np.testing.assert_array_equal(path[2], path[2, :1].repeat(13, 0))
  again = nav_env.NavEnv(layout, num_envs=3, seed=0).reset()
  np.testing.assert_array_equal(again[0], obs)
  np.testing.assert_array_equal(
      env.success(goal + np.array([0.039, 0.0]), goal), [True] * 3)
  np.testing.assert_array_equal(
      env.success(goal + np.array([0.03, 0.03]), goal), [False] * 3)


def test_image_nav_env_renders_like_the_dataset_and_scores_positions():
  # pylint: disable=import-outside-toplevel
  from data_gen import layouts, nav_env, navigation
  layout = layouts.load_layout("open_room")
  seen = []

  def featurize(frames):  # a stand-in encoder: keeps the frames it got
    seen.append(frames)
    return frames.reshape(len(frames), -1)[:, ::512].astype(np.float32)

  env = nav_env.ImageNavEnv(layout, 2, seed=0, featurize=featurize,
                            image_size=32)
  starts = np.array([[0.0, 0.0], [0.1, -0.1]])
  goals = np.array([[0.02, 0.0], [-0.1, 0.1]])
  obs, goal = env.reset(starts=starts, goals=goals)
  assert obs.shape == goal.shape == (2, 2) and obs.dtype == np.float32
  np.testing.assert_array_equal(
      seen[0], navigation.render_positions(layout, starts, image_size=32))
  np.testing.assert_array_equal(
      seen[1], navigation.render_positions(layout, goals, image_size=32))
  # success ignores the features it is given: true distance to the goal
  np.testing.assert_array_equal(env.success(goal, goal), [True, False])
  moved = env.step(np.array([6, 6]), active=np.array([False, True]))
  assert moved.shape == (2, 2)
  np.testing.assert_array_equal(seen[-1][0], seen[0][0])  # agent 0 stayed
  assert not np.array_equal(seen[-1][1], seen[0][1])  # agent 1 moved
  env.close()
