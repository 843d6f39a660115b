"""closed-loop-v1: the agent acting in the navigation env."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from data_gen import render  # noqa: F401  sets MUJOCO_GL before mujoco
from data_gen import nav_env
from data_gen import navigation
from experiments.configs import nav
from p2v_jax import controller as controller_lib
from p2v_jax import graph as graph_lib
from p2v_jax import heads
from p2v_jax import models
from p2v_jax import planners
from p2v_jax import plan2vec as p2v_lib
from p2v_jax import agent as agent_lib
from p2v_jax.agent import Agent
from p2v_jax.eval import closed_loop


def test_nearest_actions_by_direction():
  got = closed_loop.nearest_actions(
      np.array([[1.0, 0.0], [0.3, 0.29], [-0.01, -2.0], [0.0, 0.0]]),
      navigation.ACTION_SET)
  np.testing.assert_array_equal(navigation.ACTION_SET[got[:3]],
                                [[0.5, 0.0], [0.5, 0.5], [0.0, -0.5]])
  assert 0 <= got[3] < len(navigation.ACTION_SET)  # no direction: any


def test_generated_navigation_data_records_actions():
  layout = nav_env.NavEnv("open_room", 1, seed=0).layout
  ds = navigation.generate(layout, n_rollouts=5, rollout_len=4, seed=3)
  assert ds.actions.shape == (20, 2) and ds.actions.dtype == np.float32
  last = ds.t == 3
  assert np.all(ds.actions[last] == 0)
  assert all(tuple(a) in set(map(tuple, navigation.ACTION_SET))
             for a in ds.actions[~last])


def grid_graph(points, spacing=0.05):
  """The 4-neighbour graph (unit costs) of grid points [N, 2] `spacing`
  apart."""
  points = np.asarray(points)
  n = len(points)
  idx = np.tile(np.arange(n, dtype=np.int32)[:, None], (1, 4))
  mask = np.zeros((n, 4), bool)
  for i, p in enumerate(points):
    near = np.nonzero(np.isclose(np.abs(points - p).sum(1), spacing,
                                 atol=1e-4))[0]
    idx[i, :len(near)], mask[i, :len(near)] = near, True
  return graph_lib.Graph(jnp.asarray(idx), jnp.ones((n, 4), jnp.float32),
                         jnp.asarray(mask))


@pytest.fixture(scope="module")
def open_room_agent():
  """Nodes on a grid over open_room with a 4-neighbour graph, an untrained
  local metric and Phi, and a controller fitted to random rollouts."""
  env = nav_env.NavEnv("open_room", 1, seed=0)
  ds = navigation.generate(env.layout, n_rollouts=300, rollout_len=10,
                           seed=1)
  control = controller_lib.train(ds.obs, ds.actions, ds.traj_id,
                                 hidden=(64, 64), max_offset=3, steps=500,
                                 batch_size=256, quiet=True)
  side = np.linspace(-0.2, 0.2, 9)
  node_obs = np.array([(x, y) for x in side for y in side], np.float32)
  graph = grid_graph(node_obs)
  config = nav.get_config("open_room_state,smoke")
  metric, lm_params = models.build_local_metric(config, node_obs, 0)
  net, params = models.build_embedding(config, node_obs, 1)
  return env, Agent(
      metric=metric, lm_params=lm_params, phi_net=net, phi_params=params,
      controller_net=control.net, controller_params=control.params,
      graph=graph, node_obs=jnp.asarray(node_obs),
      node_emb=p2v_lib.embed_nodes(net, params, jnp.asarray(node_obs)),
      prefilter=8, lookahead=2, full_speed=True, commit_to_goal=True)


def test_closed_loop_episodes_in_the_navigation_env(open_room_agent):
  _, agent = open_room_agent
  env = nav_env.NavEnv("open_room", 3, seed=0)
  starts = np.array([[-0.15, -0.15], [0.1, 0.0], [0.0, 0.0]])
  goals = np.array([[-0.05, -0.15], [0.1, 0.1], [0.01, 0.0]])
  out = closed_loop.run_episodes(env, agent, starts, goals, max_steps=40,
                                 action_set=navigation.ACTION_SET)
  # the third starts inside its goal's radius: success with no step taken
  np.testing.assert_array_equal(out["success"], [True, True, True])
  assert out["steps"][2] == 0 and np.all(out["steps"][:2] >= 1)
  assert np.all(out["steps"] <= 40)
  stuck = closed_loop.run_episodes(env, agent, starts, goals, max_steps=1,
                                   action_set=navigation.ACTION_SET)
  np.testing.assert_array_equal(stuck["success"], [False, False, True])


def blob_centres(frames):
  """float32 [B, 2]: (row, column) centre of each frame's brightest pixels
  (the agent): a hand-built image featurizer, a stand-in for the local
  metric's conv features, that reads pixels only."""
  frames = np.asarray(frames)
  top = frames == frames.reshape(len(frames), -1).max(1)[:, None, None]
  rows, cols = np.indices(frames.shape[1:])
  count = top.sum((1, 2))
  return np.stack([(top * rows).sum((1, 2)) / count,
                   (top * cols).sum((1, 2)) / count], 1).astype(np.float32)


@dataclasses.dataclass(frozen=True)
class PixelDistance:
  """A local metric on blob centres: one unit per 5 pixels."""

  def scores(self, params, a, b):
    del params
    return jnp.linalg.norm(a - b, axis=-1) / 5.0


def test_closed_loop_episodes_from_rendered_frames():
  """The image env: the agent sees only features of rendered frames (its
  own and the goal's), nodes and controller live in those features."""
  env = nav_env.ImageNavEnv("open_room", 3, seed=0, featurize=blob_centres,
                            image_size=64)
  try:
    ds = navigation.generate(env.env.layout, n_rollouts=300, rollout_len=10,
                             seed=1, obs="image")
    inputs = blob_centres(ds.obs)
    control = controller_lib.train(inputs, ds.actions, ds.traj_id,
                                   hidden=(64, 64), max_offset=3, steps=500,
                                   batch_size=256, quiet=True)
    side = np.linspace(-0.2, 0.2, 9)
    grid = np.array([(x, y) for x in side for y in side])
    node_obs = blob_centres(env.frames(grid))
    graph = grid_graph(grid)
    config = nav.get_config("open_room_state,smoke")
    net, params = models.build_embedding(config, node_obs, 1)
    agent = Agent(
        metric=PixelDistance(), lm_params=None, phi_net=net,
        phi_params=params,
        controller_net=control.net, controller_params=control.params,
        graph=graph, node_obs=jnp.asarray(node_obs),
        node_emb=p2v_lib.embed_nodes(net, params, jnp.asarray(node_obs)),
        prefilter=8, lookahead=2, full_speed=True, commit_to_goal=True)
    starts = np.array([[-0.15, -0.15], [0.1, 0.0], [0.0, 0.0]])
    goals = np.array([[-0.05, -0.15], [0.1, 0.1], [0.01, 0.0]])
    out = closed_loop.run_episodes(env, agent, starts, goals, max_steps=40,
                                   action_set=navigation.ACTION_SET)
    np.testing.assert_array_equal(out["success"], [True, True, True])
    assert out["steps"][2] == 0 and np.all(out["steps"][:2] >= 1)
    stuck = closed_loop.run_episodes(env, agent, starts, goals, max_steps=1,
                                     action_set=navigation.ACTION_SET)
    np.testing.assert_array_equal(stuck["success"], [False, False, True])
  finally:
    env.close()


def test_stall_breaker_takes_the_next_nearest_action_while_stuck():
  actions = np.array([[1.0, 0.9], [1.0, 0.9]])
  breaker = closed_loop.StallBreaker(navigation.ACTION_SET, 2)
  first = navigation.ACTION_SET[breaker.choose(actions)]
  np.testing.assert_array_equal(first, [[0.5, 0.5], [0.5, 0.5]])
  obs = np.array([[0.0, 0.0], [0.0, 0.0]])
  breaker.observe(obs, np.array([[0.0, 0.0], [0.01, 0.0]]))  # 0 stuck
  second = navigation.ACTION_SET[breaker.choose(actions)]
  np.testing.assert_array_equal(second, [[0.5, 0.0], [0.5, 0.5]])
  breaker.observe(obs, obs)
  third = navigation.ACTION_SET[breaker.choose(actions)]
  assert tuple(third[0]) == (0.0, 0.5)  # third nearest to (1, 0.9)
  breaker.observe(obs, obs + 0.01)  # both moved: nearest again
  np.testing.assert_array_equal(navigation.ACTION_SET[breaker.choose(
      actions)], first)


def test_cycle_breaker_counts_returns_to_an_observation():
  # episode 0 steps A -> B -> C -> A -> A (a loop, then a stall), episode 1
  # A -> B -> C -> D -> E
  actions = np.array([[1.0, 0.9], [1.0, 0.9]])
  pos = [np.array([x, 0.0]) for x in (0.0, 0.01, 0.02, 0.03, 0.04)]
  path0, path1 = [0, 1, 2, 0, 0], [0, 1, 2, 3, 4]
  for cycles, expected in ((True, [[0, 0], [0, 0], [1, 0], [2, 0]]),
                           (False, [[0, 0], [0, 0], [0, 0], [1, 0]])):
    breaker = closed_loop.StallBreaker(navigation.ACTION_SET, 2, cycles)
    for t in range(4):
      breaker.observe(np.stack([pos[path0[t]], pos[path1[t]]]),
                      np.stack([pos[path0[t + 1]], pos[path1[t + 1]]]))
      assert breaker.stalled.tolist() == expected[t], (cycles, t)
    rows = breaker.choose(actions)  # the episode that looped: next nearest
    assert rows[0] != rows[1]


@dataclasses.dataclass(frozen=True)
class PositionDistance:
  """A local metric on positions: one unit per 0.02."""

  def scores(self, params, a, b):
    del params
    return jnp.linalg.norm(a - b, axis=-1) / 0.02


def test_practice_finds_the_edge_through_the_wall(open_room_agent):
  """c_maze: nodes on both sides of the wall, joined by a cheap edge
  through it (what a local metric that missed the wall adds) and by a
  path around its tip. Practice episodes get stuck on the shortcut and
  return it; the agent without it reaches the goal. (The open-room
  controller: the point mass moves the same in every layout.)"""
  _, open_room = open_room_agent
  env = nav_env.NavEnv("c_maze", 1, seed=0)
  nodes = np.array([[0.0, 0.12], [0.0, -0.12], [0.1, 0.13], [0.18, 0.1],
                    [0.18, 0.0], [0.18, -0.1], [0.1, -0.13]], np.float32)
  edges = [(0, 1), (0, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 1)]
  k = 3
  idx = np.tile(np.arange(len(nodes))[:, None], (1, k)).astype(np.int32)
  mask = np.zeros((len(nodes), k), bool)
  cost = np.ones((len(nodes), k), np.float32)
  for a, b in edges + [(b, a) for a, b in edges]:
    slot = mask[a].sum()
    idx[a, slot], mask[a, slot] = b, True
    cost[a, slot] = 0.5 if {a, b} == {0, 1} else 1.0
  graph = graph_lib.Graph(jnp.asarray(idx), jnp.asarray(cost),
                          jnp.asarray(mask))
  config = nav.get_config("c_maze_state,smoke")
  net, params = models.build_embedding(config, nodes, 1)
  agent = Agent(
      metric=PositionDistance(), lm_params=None, phi_net=net,
      phi_params=params, controller_net=open_room.controller_net,
      controller_params=open_room.controller_params, graph=graph,
      node_obs=jnp.asarray(nodes),
      node_emb=p2v_lib.embed_nodes(net, params, jnp.asarray(nodes)),
      prefilter=len(nodes), lookahead=1, full_speed=True)
  start, goal = nodes[:1].astype(np.float64), nodes[1:2].astype(np.float64)
  found = closed_loop.practice(env, agent, start, goal, 120,
                               navigation.ACTION_SET, prune_after=5,
                               break_stalls=True)
  assert (0, 1) in found
  assert closed_loop.practice(env, agent, start, goal, 60,
                              navigation.ACTION_SET, prune_after=0) == []
  blocked = closed_loop.run_episodes(env, agent, start, goal, 120,
                                     navigation.ACTION_SET, True)
  assert not blocked["success"][0]  # the shortcut leads into the wall
  fixed = dataclasses.replace(agent, graph=agent_lib.without_edges(
      graph, found))
  out = closed_loop.run_episodes(env, fixed, start, goal, 120,
                                 navigation.ACTION_SET, True)
  assert out["success"][0]


def test_a_workdir_takes_other_closed_loop_settings_not_other_training(
    tmp_path):
  # the check a navigation run makes of its workdir's config.json
  from p2v_jax import pipeline  # pylint: disable=import-outside-toplevel
  config = nav.get_config("c_maze_state,smoke")
  pipeline.write_config(config, str(tmp_path))
  retuned = config.copy_and_resolve_references()
  retuned.agent.stay_margin, retuned.eval.closed_loop_seed = 0.5, 999
  pipeline.write_config(retuned, str(tmp_path), ignore=closed_loop.TEST_TIME)
  retrained = config.copy_and_resolve_references()
  retrained.local_metric.steps += 1
  with pytest.raises(ValueError, match="local_metric"):
    pipeline.write_config(retrained, str(tmp_path),
                          ignore=closed_loop.TEST_TIME)


def test_controller_checkpoint_is_kept_per_setting(tmp_path):
  # a controller fitted under other settings is never restored as this one
  env = nav_env.NavEnv("open_room", 1, seed=0)
  ds = navigation.generate(env.layout, n_rollouts=40, rollout_len=10, seed=2)

  def fit(max_offset, steps=50):
    control = controller_lib.train(
        ds.obs, ds.actions, ds.traj_id, hidden=(16,), max_offset=max_offset,
        steps=steps, batch_size=32, steps_per_call=50, workdir=str(tmp_path),
        quiet=True)
    return np.concatenate([np.ravel(x) for x in
                           jax.tree_util.tree_leaves(control.params)])

  first = fit(3)
  assert not np.array_equal(fit(2), first)
  np.testing.assert_array_equal(fit(3), first)  # restored, not refitted
  assert not np.array_equal(fit(3, steps=100), first)  # resumed further


@pytest.mark.parametrize("planner,head", [("lookahead", "l2"),
                                          ("subgoal", "mrn")])
def test_closed_loop_with_other_planners_and_heads(open_room_agent, planner,
                                                   head):
  """The agent's off-plan hop by another planner, through another head:
  episodes run, the one that starts inside its goal succeeds at once, and
  the hop is the planner's own choice."""
  _, agent = open_room_agent
  other = dataclasses.replace(agent, planner=planner,
                              distance=heads.get(head))
  env = nav_env.NavEnv("open_room", 3, seed=0)
  starts = np.array([[-0.15, -0.15], [0.1, 0.0], [0.0, 0.0]])
  goals = np.array([[-0.05, -0.15], [0.1, 0.1], [0.01, 0.0]])
  for mode in ("plan", "greedy"):  # greedy: every hop is the planner's
    out = closed_loop.run_episodes(env, other, starts, goals, max_steps=20,
                                   action_set=navigation.ACTION_SET,
                                   mode=mode)
    assert out["success"][2] and out["steps"][2] == 0
    assert out["success"].shape == (3,) and np.all(out["steps"] <= 20)
  with pytest.raises(ValueError, match="agent.mode"):
    closed_loop.run_episodes(env, other, starts, goals, max_steps=1,
                             action_set=navigation.ACTION_SET, mode="astar")
  node, goal = jnp.asarray(5), jnp.asarray(70)
  distance = heads.get(head)
  hop = agent_lib.off_plan_hop(planner, agent.graph, agent.node_emb, node,
                               goal, agent.node_emb[70], distance, 2)
  to_goal = heads.to_goal(distance, agent.node_emb, agent.node_emb[70])
  if planner == "lookahead":
    want = planners.lookahead_choice(agent.graph, agent.node_emb, node, goal,
                                     to_goal, distance=distance, depth=2)
  else:
    want = planners.subgoal_step(agent.graph, agent.node_emb, node, goal,
                                 to_goal, distance=distance)
  assert int(hop) == int(want)
  assert int(hop) in set(np.asarray(agent.graph.idx[5])[
      np.asarray(agent.graph.mask[5])].tolist())
  with pytest.raises(ValueError, match="agent.planner"):
    dataclasses.replace(agent, planner="dijkstra")


@pytest.mark.parametrize("planner", ["lookahead", "subgoal"])
@pytest.mark.parametrize("head", ["l2", "mrn", "iqe"])
def test_goal_costs_made_once_an_episode_change_nothing(open_room_agent,
                                                        planner, head):
  """The episode's goal costs, handed in, give the same step bit for bit as
  costs made inside the step; a wrong shape is one clear error."""
  _, agent = open_room_agent
  other = dataclasses.replace(agent, planner=planner,
                              distance=heads.get(head))
  rng = np.random.default_rng(0)
  obs = rng.uniform(-0.2, 0.2, (4, 2)).astype(np.float32)
  goal_nodes = np.array([70, 3, 40, 80], np.int32)
  goal_obs = np.asarray(agent.node_obs)[goal_nodes]
  tables = other.plan_tables(goal_nodes)
  use_plan = np.zeros(4, bool)  # every hop is the planner's own
  costs = other.goal_costs(goal_nodes)
  assert costs.shape == (4, agent.node_emb.shape[0])
  inside = other.act(obs, goal_obs, goal_nodes, tables, use_plan)
  handed = other.act(obs, goal_obs, goal_nodes, tables, use_plan,
                     goal_costs=costs)
  assert inside.keys() == handed.keys()
  for key in inside:
    np.testing.assert_array_equal(np.asarray(handed[key]),
                                  np.asarray(inside[key]), err_msg=key)
  distance = heads.get(head)
  to_goal = heads.to_goal(distance, agent.node_emb, agent.node_emb[70])
  # (jitted against eager: equal to float32 rounding)
  np.testing.assert_allclose(np.asarray(costs[0]), np.asarray(to_goal),
                             rtol=1e-6)
  for node in (5, 40):
    args = (planner, agent.graph, agent.node_emb, jnp.asarray(node),
            jnp.asarray(70), agent.node_emb[70], distance, 2)
    assert int(agent_lib.off_plan_hop(*args)) == int(
        agent_lib.off_plan_hop(*args, to_goal))
  with pytest.raises(ValueError, match="goal_costs"):
    other.act(obs, goal_obs, goal_nodes, tables, use_plan,
              goal_costs=costs[:2])


@pytest.mark.parametrize("head", ["l2", "mrn", "iqe"])
def test_subgoal_reads_the_node_cost_table(open_room_agent, head):
  """The subgoal planner's d(node, w) read from `node_cost_table` gives the
  step the head gives; the table is the head on every pair, made only for
  the subgoal planner, and a wrong shape is one clear error."""
  _, agent = open_room_agent
  distance = heads.get(head)
  other = dataclasses.replace(agent, planner="subgoal", distance=distance)
  table = other.node_costs()
  n = agent.node_emb.shape[0]
  assert table.shape == (n, n)
  for v in (0, 17, n - 1):  # n = 81 is not a multiple of the row block
    np.testing.assert_allclose(
        np.asarray(table[v]),
        np.asarray(heads.from_source(distance, agent.node_emb[v],
                                     agent.node_emb)), rtol=1e-6, atol=1e-7)
  assert np.allclose(np.diag(np.asarray(table)), 0.0, atol=1e-6)
  assert dataclasses.replace(other, planner="lookahead").node_costs() is None
  rng = np.random.default_rng(1)
  obs = rng.uniform(-0.2, 0.2, (4, 2)).astype(np.float32)
  goal_nodes = np.array([70, 3, 40, 80], np.int32)
  goal_obs = np.asarray(agent.node_obs)[goal_nodes]
  tables = other.plan_tables(goal_nodes)
  use_plan = np.zeros(4, bool)
  costs = other.goal_costs(goal_nodes)
  by_head = other.act(obs, goal_obs, goal_nodes, tables, use_plan,
                      goal_costs=costs)
  by_table = other.act(obs, goal_obs, goal_nodes, tables, use_plan,
                       goal_costs=costs, node_costs=table)
  for key in ("node", "waypoint", "action", "reached"):
    np.testing.assert_array_equal(np.asarray(by_table[key]),
                                  np.asarray(by_head[key]), err_msg=key)
  for node in range(0, n, 7):
    args = ("subgoal", agent.graph, agent.node_emb, jnp.asarray(node),
            jnp.asarray(70), agent.node_emb[70], distance, 2, costs[0])
    assert int(agent_lib.off_plan_hop(*args)) == int(
        agent_lib.off_plan_hop(*args, table))
  with pytest.raises(ValueError, match="node_costs"):
    other.act(obs, goal_obs, goal_nodes, tables, use_plan,
              node_costs=table[:10])


def test_no_node_cost_table_past_the_cap(open_room_agent, monkeypatch):
  _, agent = open_room_agent
  other = dataclasses.replace(agent, planner="subgoal")
  assert other.node_costs() is not None
  monkeypatch.setattr(planners, "NODE_COST_TABLE_MAX_NODES",
                      agent.node_emb.shape[0] - 1)
  assert other.node_costs() is None
