"""OGBench PointMaze: generator, file loader, controller, agent, evaluation.

Small and fast: generated datasets of a few episodes, a controller trained
for a few hundred steps on synthetic point data, untrained local metric and
Phi (plumbing only), and one end-to-end smoke run of experiments.run.
"""

import dataclasses
import json
import os
import subprocess
import sys

import gymnasium
import jax.numpy as jnp
import numpy as np
import pytest

from data_gen import render  # noqa: F401  sets MUJOCO_GL before mujoco
from data_gen import ogbench_maze
import ogbench
from experiments.configs import ogbench as ogbench_config
from p2v_jax import agent as agent_lib
from p2v_jax import controller as controller_lib
from p2v_jax import files
from p2v_jax import models
from p2v_jax import pipeline
from p2v_jax import plan2vec as p2v_lib
from p2v_jax.data import ogbench_files
from p2v_jax.data.dataset import DataError
from p2v_jax.eval import ogbench_eval
from p2v_jax.graph import Graph
from p2v_jax.plots import ogbench_figures

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAME = "pointmaze-medium-navigate-v0"
STEP = 0.2  # PointEnv: qpos += 0.2 * action before the physics step
# One physics step may push the point out of a wall it was moved into, so
# a step can be a little longer than 0.2 * sqrt(2) (up to ~0.294 seen).
MAX_STEP_LENGTH = STEP * np.sqrt(2) + 0.03


@pytest.fixture(scope="module")
def medium10():
  """(train, val) of 10 navigate episodes, seed 0 (val: 1 episode)."""
  return ogbench_maze.generate(NAME, seed=0, episodes=10, progress=False)


@pytest.fixture(scope="module")
def env():
  return ogbench_maze.make_env(NAME)


# Generator.


def test_generated_files_load_in_ogbench(medium10, tmp_path):
  train, val = medium10
  path = str(tmp_path / f"{NAME}.npz")
  ogbench_maze.write(path, train)
  ogbench_maze.write(ogbench_maze.val_path(path), val)
  assert os.path.exists(tmp_path / f"{NAME}-val.npz")
  for arrays, episodes in ((train, 10), (val, 1)):
    assert set(arrays) == {"observations", "actions", "terminals", "qpos",
                           "qvel"}
    n = episodes * 1001
    for key in ("observations", "actions", "qpos", "qvel"):
      assert arrays[key].dtype == np.float32 and arrays[key].shape == (n, 2)
    assert arrays["terminals"].dtype == bool
    assert arrays["terminals"].shape == (n,)
    np.testing.assert_array_equal(np.nonzero(arrays["terminals"])[0],
                                  np.arange(1, episodes + 1) * 1001 - 1)
  for file, arrays in ((path, train), (ogbench_maze.val_path(path), val)):
    compact = ogbench.load_dataset(file, add_info=True, compact_dataset=True)
    assert {"observations", "actions", "terminals", "valids", "qpos",
            "qvel"} <= set(compact)
    assert compact["observations"].dtype == np.float32
    assert compact["actions"].dtype == np.float32
    np.testing.assert_array_equal(compact["observations"],
                                  arrays["observations"])
    np.testing.assert_array_equal(compact["actions"], arrays["actions"])
    np.testing.assert_array_equal(compact["qpos"], arrays["qpos"])
    np.testing.assert_array_equal(compact["valids"],
                                  1.0 - arrays["terminals"])
  # OGBench's regular view: the terminal frames become next_observations.
  regular = ogbench.load_dataset(path, add_info=True)
  assert regular["observations"].shape == (10 * 1000, 2)
  assert regular["next_observations"].shape == (10 * 1000, 2)
  obs = train["observations"].reshape(10, 1001, 2)
  np.testing.assert_array_equal(regular["observations"],
                                obs[:, :-1].reshape(-1, 2))
  np.testing.assert_array_equal(regular["next_observations"],
                                obs[:, 1:].reshape(-1, 2))
  assert regular["terminals"].sum() == 10
  # And through the project's own loader.
  data = ogbench_files.load(path)
  assert data.num_episodes == 10
  np.testing.assert_array_equal(data.step, np.tile(np.arange(1001), 10))
  np.testing.assert_array_equal(data.qpos, train["qpos"])


def test_generated_dynamics(medium10, env):
  train, _ = medium10
  actions = train["actions"]
  assert np.all(np.abs(actions) <= 1.0)
  assert actions.std() > 0.3  # noisy demonstrations, not a constant
  np.testing.assert_array_equal(train["observations"], train["qpos"])
  qpos = train["qpos"].reshape(10, 1001, 2)
  moves = np.diff(qpos, axis=1)  # within episodes only
  assert np.linalg.norm(moves, axis=-1).max() <= MAX_STEP_LENGTH
  # Away from walls the step is exactly qpos += 0.2 * action.
  error = np.abs(moves - STEP * actions.reshape(10, 1001, 2)[:, :-1])
  assert np.mean(error.max(-1) < 1e-4) > 0.95
  # Episodes start in different places, and every frame is in a free cell.
  assert len({env.unwrapped.xy_to_ij(p) for p in qpos[:, 0]}) > 3
  maze = env.unwrapped.maze_map
  cells = np.array([env.unwrapped.xy_to_ij(p) for p in train["qpos"]])
  assert np.all(maze[cells[:, 0], cells[:, 1]] == 0)
  # Driven toward goals, the point travels far (not a random walk).
  span = qpos.max(1) - qpos.min(1)
  assert np.all(span.max(-1) > 4.0)


def test_generate_is_seeded(tmp_path):
  a, _ = ogbench_maze.generate(NAME, seed=0, episodes=1, progress=False)
  b, _ = ogbench_maze.generate(NAME, seed=0, episodes=1, progress=False)
  c, _ = ogbench_maze.generate(NAME, seed=1, episodes=1, progress=False)
  for key in a:
    np.testing.assert_array_equal(a[key], b[key])
  assert not np.array_equal(a["observations"], c["observations"])
  assert not np.array_equal(a["actions"], c["actions"])
  ogbench_maze.write(str(tmp_path / "a.npz"), a)
  ogbench_maze.write(str(tmp_path / "b.npz"), b)
  assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()


def test_generate_stitch(tmp_path):
  train, val = ogbench_maze.generate("pointmaze-medium-stitch-v0", seed=0,
                                     episodes=3, progress=False)
  assert train["observations"].shape == (3 * 201, 2)
  assert val["observations"].shape == (0, 2)  # 3 // 10 episodes
  np.testing.assert_array_equal(np.nonzero(train["terminals"])[0],
                                [200, 401, 602])
  path = str(tmp_path / "stitch.npz")
  ogbench_maze.write(path, train)
  data = ogbench_files.load(path)
  assert data.num_episodes == 3
  assert np.bincount(data.episode).tolist() == [201, 201, 201]


def test_names_and_recipes():
  assert ogbench_maze.parse_name("pointmaze-large-stitch-v0") == (
      "large", "stitch")
  assert ogbench_maze.recipe(NAME) == (1000, 1001)
  assert ogbench_maze.recipe("pointmaze-giant-navigate-v0") == (500, 2001)
  assert ogbench_maze.recipe("pointmaze-giant-stitch-v0") == (5000, 201)
  assert ogbench_maze.recipe("pointmaze-teleport-stitch-v0") == (5000, 201)
  for bad in ("", "pointmaze-small-navigate-v0", "antmaze-medium-navigate-v0",
              "pointmaze-medium-explore-v0", "pointmaze-medium-navigate-v1",
              "pointmaze-medium-navigate", "pointmaze-medium-navigate-v0-x"):
    with pytest.raises(ValueError, match="not an OGBench PointMaze"):
      ogbench_maze.parse_name(bad)
  with pytest.raises(ValueError):
    ogbench_maze.generate("pointmaze-tiny-navigate-v0", episodes=1,
                          progress=False)
  with pytest.raises(ValueError):
    ogbench_maze.make_env("pointmaze-medium-navigate-v2")
  with pytest.raises(ValueError, match="x.npy"):
    ogbench_maze.val_path("x.npy")


def test_cells_and_bfs_on_a_small_map():
  maze = np.array([[1, 1, 1, 1, 1],
                   [1, 0, 0, 0, 1],
                   [1, 1, 1, 0, 1],
                   [1, 0, 0, 0, 1],
                   [1, 1, 1, 1, 1]])
  free, vertex = ogbench_maze.cells(maze)
  assert free == [(1, 1), (1, 2), (1, 3), (2, 3), (3, 1), (3, 2), (3, 3)]
  # (1, 2) and (3, 2) are left-right hallways, (2, 3) an up-down one.
  assert vertex == [(1, 1), (1, 3), (3, 1), (3, 3)]
  dist = ogbench_maze.bfs_steps(maze, (1, 1))
  expected = np.full(maze.shape, -1)
  for cell, d in zip(free, (0, 1, 2, 3, 6, 5, 4), strict=True):
    expected[cell] = d
  np.testing.assert_array_equal(dist, expected)


def test_oracle_subgoal_matches_the_env(env):
  u = env.unwrapped
  free, _ = ogbench_maze.cells(u.maze_map)
  rng = np.random.default_rng(0)
  for goal in free:
    bfs = ogbench_maze.bfs_steps(u.maze_map, goal)
    goal_xy = np.asarray(u.ij_to_xy(goal))
    for start in free:
      xy = np.asarray(u.ij_to_xy(start)) + rng.uniform(-1, 1, 2)
      mine = ogbench_maze.oracle_subgoal(u, bfs, xy)
      theirs, _ = u.get_oracle_subgoal(xy, goal_xy)
      np.testing.assert_array_equal(mine, theirs)


# Loader.


def _frames(n=7, terminals=(0, 0, 1, 0, 0, 0, 1)):
  rng = np.random.default_rng(0)
  obs = rng.normal(size=(n, 2)).astype(np.float32)
  return dict(observations=obs,
              actions=rng.uniform(-1, 1, (n, 2)).astype(np.float32),
              terminals=np.asarray(terminals, bool),
              qpos=obs + 100.0)


def test_load_round_trip(tmp_path):
  arrays = _frames()
  arrays["terminals"] = arrays["terminals"].astype(np.float32)  # 0/1 floats
  path = str(tmp_path / "ok.npz")
  np.savez(path, **arrays)
  data = ogbench_files.load(path)
  assert data.path == path and data.num_episodes == 2
  np.testing.assert_array_equal(data.episode, [0, 0, 0, 1, 1, 1, 1])
  np.testing.assert_array_equal(data.step, [0, 1, 2, 0, 1, 2, 3])
  assert data.terminals.dtype == bool
  assert data.observations.dtype == np.float32
  np.testing.assert_array_equal(data.observations, arrays["observations"])
  np.testing.assert_array_equal(data.actions, arrays["actions"])
  np.testing.assert_array_equal(data.qpos, arrays["qpos"])

  first = ogbench_files.first_episodes(data, 1)
  assert first.num_episodes == 1 and len(first.observations) == 3
  np.testing.assert_array_equal(first.qpos, arrays["qpos"][:3])
  np.testing.assert_array_equal(first.actions, arrays["actions"][:3])
  for keep_all in (0, 2, 5):
    assert ogbench_files.first_episodes(data, keep_all) is data

  np.testing.assert_array_equal(ogbench_files.node_frames(data, 2),
                                [0, 2, 3, 5])
  ds = ogbench_files.to_trajectories(data, 2, name="toy")
  np.testing.assert_array_equal(ds.traj_id, [0, 0, 1, 1])
  np.testing.assert_array_equal(ds.t, [0, 1, 0, 1])
  np.testing.assert_array_equal(ds.obs, arrays["observations"][[0, 2, 3, 5]])
  np.testing.assert_array_equal(ds.pos, arrays["qpos"][[0, 2, 3, 5]])
  assert ds.meta["node_stride"] == 2 and ds.meta["frames"] == 7
  assert ds.meta["file"] == path and ds.meta["dataset"] == "toy"
  ds3 = ogbench_files.to_trajectories(data, 3)
  np.testing.assert_array_equal(ds3.traj_id, [0, 1, 1])
  np.testing.assert_array_equal(ds3.t, [0, 0, 1])
  assert len(ogbench_files.to_trajectories(data, 1).obs) == 7
  with pytest.raises(ValueError):
    ogbench_files.node_frames(data, 0)


def test_pos_falls_back_to_observations(tmp_path):
  arrays = _frames()
  del arrays["qpos"]
  path = str(tmp_path / "noqpos.npz")
  np.savez(path, **arrays)
  data = ogbench_files.load(path)
  assert data.qpos is None
  ds = ogbench_files.to_trajectories(data, 2)
  np.testing.assert_array_equal(ds.pos, arrays["observations"][[0, 2, 3, 5]])


def _bad_file(tmp_path, case):
  path = tmp_path / f"{case}.npz"
  arrays = _frames()
  if case == "missing_key":
    del arrays["actions"]
  elif case == "lengths":
    arrays["actions"] = arrays["actions"][:-1]
  elif case == "nan":
    arrays["observations"][3, 1] = np.nan
  elif case == "inf_qpos":
    arrays["qpos"][0, 0] = np.inf
  elif case == "not_terminal":
    arrays["terminals"][-1] = False
  elif case == "terminal_values":
    arrays["terminals"] = np.array([0, 0, 2, 0, 0, 0, 1], np.int64)
  elif case == "empty":
    arrays = dict(observations=np.zeros((0, 2), np.float32),
                  actions=np.zeros((0, 2), np.float32),
                  terminals=np.zeros((0,), bool))
  elif case == "int_observations":
    arrays["observations"] = np.arange(14).reshape(7, 2)
  elif case == "pickled":
    arrays["observations"] = np.array([{"x": i} for i in range(7)], object)
  elif case == "garbage":
    path.write_bytes(b"this is not a zip file\n" * 10)
    return str(path)
  elif case == "truncated":
    np.savez(path, **arrays)
    raw = path.read_bytes()
    path.write_bytes(raw[:len(raw) // 2])
    return str(path)
  elif case == "missing_file":
    return str(path)
  np.savez(path, allow_pickle=True, **arrays)
  return str(path)


@pytest.mark.parametrize("case,needle", [
    ("missing_key", "missing"),
    ("lengths", "rows"),
    ("nan", "NaN"),
    ("inf_qpos", "qpos"),
    ("not_terminal", "terminal"),
    ("terminal_values", "0/1"),
    ("empty", "empty"),
    ("int_observations", "float"),
    ("pickled", "pickled"),
    ("garbage", ""),
    ("truncated", "unreadable"),
    ("missing_file", "no such file"),
])
def test_bad_files_are_one_line_data_errors(tmp_path, case, needle):
  path = _bad_file(tmp_path, case)
  with pytest.raises(DataError) as info:
    ogbench_files.load(path)
  message = str(info.value)
  assert "\n" not in message
  assert path in message and needle in message, message


def test_plain_npy_file_is_a_data_error(tmp_path):
  path = str(tmp_path / "array.npz")
  with open(path, "wb") as f:
    np.save(f, np.zeros((7, 2), np.float32))
  with pytest.raises(DataError, match="array.npz"):
    ogbench_files.load(path)


def test_garbage_file_is_not_called_pickled(tmp_path):
  path = _bad_file(tmp_path, "garbage")
  with pytest.raises(DataError) as info:
    ogbench_files.load(path)
  assert "pickled" not in str(info.value)


def test_val_path():
  assert ogbench_files.val_path("a/b.npz") == "a/b-val.npz"
  with pytest.raises(DataError, match="a/b.npy"):
    ogbench_files.val_path("a/b.npy")
  assert ogbench_files.default_path(NAME, "/d") == f"/d/{NAME}.npz"


# Controller.


def _point_data(seed, episodes=20, steps=50):
  """Synthetic point episodes in the medium maze's range: x += 0.2 a."""
  rng = np.random.default_rng(seed)
  actions = rng.uniform(-1, 1, (episodes, steps, 2)).astype(np.float32)
  obs = np.zeros((episodes, steps, 2), np.float32)
  obs[:, 0] = rng.uniform(0, 20, (episodes, 2))
  for t in range(1, steps):
    obs[:, t] = obs[:, t - 1] + STEP * actions[:, t - 1]
  return (obs.reshape(-1, 2), actions.reshape(-1, 2),
          np.repeat(np.arange(episodes), steps))


@pytest.fixture(scope="module")
def control():
  obs, actions, episode = _point_data(0)
  return controller_lib.train(obs, actions, episode, steps=600,
                              steps_per_call=200, batch_size=256,
                              max_offset=1, hidden=(64, 64), quiet=True)


def test_controller_learns_inverse_dynamics(control):
  rng = np.random.default_rng(1)
  x = rng.uniform(0, 20, (500, 2)).astype(np.float32)
  a = rng.uniform(-0.9, 0.9, (500, 2)).astype(np.float32)
  predicted = np.asarray(control.act(jnp.asarray(x),
                                     jnp.asarray(x + STEP * a)))
  assert predicted.shape == (500, 2)
  error = np.abs(predicted - a).mean()
  baseline = np.abs(a).mean()  # predicting 0
  assert error < 0.15, error
  assert error < 0.3 * baseline, (error, baseline)
  jitted = np.asarray(controller_lib.act(
      control.net, control.params, jnp.asarray(x), jnp.asarray(x + STEP * a)))
  np.testing.assert_allclose(jitted, predicted, atol=1e-5)


def test_controller_clips_far_targets(control):
  rng = np.random.default_rng(2)
  x = rng.uniform(0, 20, (200, 2)).astype(np.float32)
  direction = rng.choice([-1.0, 1.0], (200, 2)).astype(np.float32)
  far = np.asarray(control.act(jnp.asarray(x),
                               jnp.asarray(x + 50.0 * direction)))
  assert np.all(np.abs(far) <= 1.0)
  assert np.mean(np.sign(far) == direction) > 0.95
  assert np.mean(np.abs(far) > 0.99) > 0.9  # saturated, then clipped


def test_control_data_room():
  data = controller_lib.control_data(np.zeros((5, 2)), np.zeros((5, 2)),
                                     np.array([0, 0, 0, 1, 1]))
  np.testing.assert_array_equal(np.asarray(data.room), [2, 1, 0, 1, 0])


# Agent.


def _graph(edges, n, k, costs=None):
  """Padded Graph from directed (src, dst) edges; unused slots self/False."""
  idx = np.tile(np.arange(n)[:, None], (1, k))
  cost = np.full((n, k), np.inf, np.float32)
  mask = np.zeros((n, k), bool)
  fill = np.zeros(n, int)
  for e, (s, d) in enumerate(edges):
    idx[s, fill[s]], mask[s, fill[s]] = d, True
    cost[s, fill[s]] = 1.0 if costs is None else costs[e]
    fill[s] += 1
  return Graph(jnp.asarray(idx, jnp.int32), jnp.asarray(cost),
               jnp.asarray(mask))


def _both_ways(pairs):
  return [e for a, b in pairs for e in ((a, b), (b, a))]


def test_next_hops_on_a_path():
  graph = _graph(_both_ways([(0, 1), (1, 2), (2, 3)]), n=5, k=2)  # 4 alone
  tables = agent_lib.next_hops(graph, np.array([3, 0, 3, 4]))
  assert tables.dtype == np.int32 and tables.shape == (4, 5)
  np.testing.assert_array_equal(tables[0], [1, 2, 3, 3, -1])
  np.testing.assert_array_equal(tables[1], [0, 0, 1, 2, -1])
  np.testing.assert_array_equal(tables[2], tables[0])
  np.testing.assert_array_equal(tables[3], [-1, -1, -1, -1, 4])


def test_next_hops_uses_costs_and_directions():
  path = _both_ways([(0, 1), (1, 2), (2, 3)])
  # A costly shortcut 0 -> 3 is not taken; a cheap one is.
  for shortcut, hop in ((5.0, 1), (2.0, 3)):
    graph = _graph(path + [(0, 3)], n=4, k=3,
                   costs=[1.0] * len(path) + [shortcut])
    assert agent_lib.next_hops(graph, np.array([3]))[0, 0] == hop
  # Node 4 has an edge into 0 but none back: it reaches 3, 3 cannot reach 4.
  graph = _graph(path + [(4, 0)], n=5, k=2)
  np.testing.assert_array_equal(agent_lib.next_hops(graph, np.array([3]))[0],
                                [1, 2, 3, 3, 0])
  np.testing.assert_array_equal(agent_lib.next_hops(graph, np.array([4]))[0],
                                [-1, -1, -1, -1, 4])


@pytest.fixture(scope="module")
def maze_agent(env, control):
  """An agent on the medium maze's free-cell centres, 4-neighbour graph
  (cost 1), with an untrained local metric and Phi."""
  u = env.unwrapped
  free, _ = ogbench_maze.cells(u.maze_map)
  node_obs = np.array([u.ij_to_xy(c) for c in free], np.float32)
  index = {cell: i for i, cell in enumerate(free)}
  edges = [(index[c], index[(c[0] + di, c[1] + dj)]) for c in free
           for di, dj in ((-1, 0), (0, -1), (1, 0), (0, 1))
           if (c[0] + di, c[1] + dj) in index]
  graph = _graph(edges, n=len(free), k=4)
  return _make_agent(node_obs, graph, control, prefilter=8)


def _make_agent(node_obs, graph, control, prefilter):
  config = ogbench_config.get_config(f"{NAME},smoke")
  metric, lm_params = models.build_local_metric(config, node_obs, 0)
  inputs = models.phi_inputs(config, metric, lm_params, node_obs)
  net, params = models.build_embedding(config, inputs, 1)
  return agent_lib.Agent(
      metric=metric, lm_params=lm_params, phi_net=net, phi_params=params,
      controller_net=control.net, controller_params=control.params,
      graph=graph, node_obs=jnp.asarray(node_obs),
      node_emb=p2v_lib.embed_nodes(net, params, jnp.asarray(inputs)),
      prefilter=prefilter, lookahead=2)


def _queries(agent, n=16, seed=0):
  rng = np.random.default_rng(seed)
  nodes = rng.integers(agent.graph.num_nodes, size=n)
  jitter = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
  return np.asarray(agent.node_obs)[nodes] + jitter


def test_localise_prefilter_then_rerank(maze_agent):
  obs = _queries(maze_agent)
  emb = np.asarray(maze_agent.phi_net.bind(maze_agent.phi_params)(
      jnp.asarray(obs)))
  node_emb = np.asarray(maze_agent.node_emb)
  # prefilter 1: the node nearest in Phi.
  one = dataclasses.replace(maze_agent, prefilter=1).localise(obs)
  phi_sq = ((emb[:, None] - node_emb[None]) ** 2).sum(-1)
  np.testing.assert_array_equal(one, phi_sq.argmin(1))
  # prefilter N: the node the local metric scores closest, among all.
  n = maze_agent.graph.num_nodes
  every = dataclasses.replace(maze_agent, prefilter=n).localise(obs)
  scores = np.asarray(maze_agent.metric.scores(
      maze_agent.lm_params, jnp.repeat(jnp.asarray(obs), n, axis=0),
      jnp.tile(maze_agent.node_obs, (len(obs), 1)))).reshape(len(obs), n)
  np.testing.assert_array_equal(every, scores.argmin(1))
  # prefilter 8: one of the 8 nearest in Phi.
  some = maze_agent.localise(obs)
  assert some.dtype == np.int32 and some.shape == (len(obs),)
  near = np.argsort(phi_sq, 1)[:, :8]
  assert all(some[i] in near[i] for i in range(len(obs)))
  with pytest.raises(ValueError, match="localise_nodes"):
    agent_lib.localise_nodes(maze_agent.metric, maze_agent.lm_params,
                             maze_agent.node_obs, maze_agent.node_emb,
                             maze_agent.usable(), jnp.asarray(obs[0]),
                             jnp.asarray(emb[0]), 8)


def test_localise_skips_nodes_outside_the_largest_component(maze_agent):
  obs = _queries(maze_agent, n=6)
  found = maze_agent.localise(obs)
  ok = np.ones(maze_agent.node_obs.shape[0], bool)
  ok[found] = False  # forbid the nodes chosen without a mask
  masked = dataclasses.replace(maze_agent, node_ok=jnp.asarray(ok))
  again = masked.localise(obs)
  assert ok[again].all()


def test_largest_component():
  # 0 <-> 1 <-> 2 and 3 -> 0 (3 can leave but never be reached): 3 is out
  idx = np.array([[1, 0], [0, 2], [1, 2], [0, 3]], np.int32)
  mask = np.array([[True, False], [True, True], [True, False],
                   [True, False]])
  graph = Graph(idx=jnp.asarray(idx),
                cost=jnp.where(jnp.asarray(mask), 1.0, jnp.inf),
                mask=jnp.asarray(mask))
  np.testing.assert_array_equal(agent_lib.largest_component(graph),
                                [True, True, True, False])


def test_agent_step_waypoints(maze_agent, control):
  agent = maze_agent
  obs = _queries(agent, n=8, seed=3)
  nodes = agent.localise(obs)
  node_obs = np.asarray(agent.node_obs)
  rng = np.random.default_rng(4)
  goal_nodes = rng.integers(agent.graph.num_nodes, size=8).astype(np.int32)
  goal_nodes[0] = nodes[0]  # already at the goal's node
  goal_obs = node_obs[goal_nodes] + 0.5
  tables = agent.plan_tables(goal_nodes)
  planned = agent.act(obs, goal_obs, goal_nodes, tables, np.ones(8, bool))
  np.testing.assert_array_equal(planned["node"], nodes)
  for i in range(8):
    w = nodes[i]
    reached = w == goal_nodes[i]
    for _ in range(agent.lookahead):
      w = tables[i, w]
      reached |= w == goal_nodes[i]
    expected = goal_obs[i] if reached else node_obs[w]
    np.testing.assert_allclose(planned["waypoint"][i], expected)
  np.testing.assert_allclose(planned["waypoint"][0], goal_obs[0])
  np.testing.assert_allclose(
      planned["action"],
      np.asarray(control.act(jnp.asarray(obs),
                             jnp.asarray(planned["waypoint"]))), atol=1e-5)
  assert np.all(np.abs(planned["action"]) <= 1.0)
  # Greedy on Phi: a waypoint is never farther from the goal in Phi.
  greedy = agent.act(obs, goal_obs, goal_nodes, tables, np.zeros(8, bool))
  emb = np.asarray(agent.node_emb)
  for i in range(8):
    if np.array_equal(greedy["waypoint"][i], goal_obs[i]):
      continue
    w = int(np.nonzero((node_obs == greedy["waypoint"][i]).all(1))[0][0])
    here = np.linalg.norm(emb[nodes[i]] - emb[goal_nodes[i]])
    assert np.linalg.norm(emb[w] - emb[goal_nodes[i]]) <= here + 1e-5
  np.testing.assert_allclose(
      greedy["phi_to_goal"],
      np.linalg.norm(emb[nodes] - emb[goal_nodes], axis=1), rtol=1e-4,
      atol=1e-4)


def test_agent_step_waypoint_score_picks_the_furthest_hop_in_reach(
    maze_agent):
  """With waypoint_score, the waypoint is the furthest of `lookahead` hops
  whose every hop so far the metric scores within it (at least one hop)."""
  agent = dataclasses.replace(maze_agent, lookahead=4)
  obs = _queries(agent, n=8, seed=5)
  nodes = agent.localise(obs)
  node_obs = np.asarray(agent.node_obs)
  goal_nodes = np.random.default_rng(6).integers(
      agent.graph.num_nodes, size=8).astype(np.int32)
  goal_nodes[nodes == goal_nodes] = (goal_nodes[nodes == goal_nodes] + 1) \
      % agent.graph.num_nodes
  goal_obs = node_obs[goal_nodes] + 0.5
  tables = agent.plan_tables(goal_nodes)
  for threshold in (0.5, 1.0, 1e9):
    picked = dataclasses.replace(agent, waypoint_score=threshold).act(
        obs, goal_obs, goal_nodes, tables, np.ones(8, bool))
    for i in range(8):
      w, path = nodes[i], []
      for _ in range(agent.lookahead):
        w = tables[i, w]
        path.append(w)
      scores = np.asarray(agent.metric.scores(
          agent.lm_params, jnp.asarray(np.repeat(obs[i:i + 1], 4, 0)),
          jnp.asarray(node_obs[path])))
      k = max(int(np.cumprod(scores <= threshold).sum()) - 1, 0)
      reached = goal_nodes[i] in path[:k + 1]
      expected = goal_obs[i] if reached else node_obs[path[k]]
      np.testing.assert_allclose(picked["waypoint"][i], expected, atol=1e-6)
  # a threshold every hop passes: the lookahead-th hop, as with it off
  last = dataclasses.replace(agent, waypoint_score=0.0).act(
      obs, goal_obs, goal_nodes, tables, np.ones(8, bool))
  every = dataclasses.replace(agent, waypoint_score=1e9).act(
      obs, goal_obs, goal_nodes, tables, np.ones(8, bool))
  np.testing.assert_allclose(every["waypoint"], last["waypoint"])


def test_agent_step_under_strict_rank_promotion(maze_agent):
  obs = _queries(maze_agent, n=2)
  goal_nodes = np.zeros(2, np.int32)
  maze_agent.act(obs, obs, goal_nodes, maze_agent.plan_tables(goal_nodes),
                 np.ones(2, bool))


# Closed-loop evaluation.


def test_run_episodes_in_the_ogbench_env(maze_agent, tmp_path):
  out = ogbench_eval.run_episodes(lambda: ogbench_maze.make_env(NAME),
                                  maze_agent, [dict(task_id=1),
                                               dict(task_id=5)],
                                  seed=0, mode="plan", record=True)
  assert set(out) == {"success", "steps", "planned", "final_distance",
                      "prunes", "xy", "waypoint", "node", "goal_xy"}
  t = int(out["steps"].max())
  assert out["xy"].shape == (2, t, 2) and out["node"].shape == (2, t)
  assert out["waypoint"].shape == (2, t, 2) and out["goal_xy"].shape == (2, 2)
  for i in range(2):  # recorded while running, NaN / -1 after
    n = int(out["steps"][i])
    assert np.isfinite(out["xy"][i, :n]).all()
    assert np.isnan(out["xy"][i, n:]).all() and (out["node"][i, n:] == -1).all()
    assert (out["node"][i, :n] >= 0).all()
  assert (out["prunes"] == 0).all()  # the agent's prune_after is 0
  env = ogbench_maze.make_env(NAME)
  u = env.unwrapped
  png = tmp_path / "episodes.png"
  assert ogbench_figures.plot_episodes(
      png, u.maze_map, u.ij_to_xy, 4.0, list(out["xy"]), out["goal_xy"],
      out["success"]) == str(png)
  assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
  with pytest.raises(ValueError, match="2 traces"):
    ogbench_figures.plot_episodes(png, u.maze_map, u.ij_to_xy, 4.0,
                                  list(out["xy"]), out["goal_xy"][:1],
                                  out["success"])
  assert out["success"].dtype == bool and out["success"].shape == (2,)
  assert out["planned"].dtype == bool and out["planned"].all()
  assert np.issubdtype(out["steps"].dtype, np.integer)
  assert np.all((out["steps"] >= 1) & (out["steps"] <= 1000))
  assert out["final_distance"].shape == (2,)
  assert np.all(np.isfinite(out["final_distance"]))
  assert np.all(~out["success"] | (out["final_distance"] <= 1.0 + 1e-6))
  assert np.all(out["success"] | (out["final_distance"] > 1.0 - 1e-6))
  # Only success ends an episode before the env's 1 000-step limit.
  assert np.all(out["success"] | (out["steps"] == 1000))


def test_run_episodes_reaches_a_near_goal(env, control):
  """One node: the goal is always within the lookahead, so the agent heads
  straight for the goal observation (one open cell away)."""
  node_obs = np.asarray([env.unwrapped.ij_to_xy((1, 1))], np.float32)
  agent = _make_agent(node_obs, _graph([], n=1, k=1), control, prefilter=1)
  options = [dict(task_info=dict(init_ij=(1, 1), goal_ij=(2, 1))),
             dict(task_info=dict(init_ij=(1, 2), goal_ij=(1, 1)))]
  out = ogbench_eval.run_episodes(lambda: ogbench_maze.make_env(NAME), agent,
                                  options, seed=0, mode="greedy")
  assert out["success"].all(), out
  assert np.all(out["steps"] < 100)
  assert np.all(out["final_distance"] <= 1.0)
  assert not out["planned"].any()


def _short_env(steps):
  return gymnasium.wrappers.TimeLimit(ogbench_maze.make_env(NAME).unwrapped,
                                      max_episode_steps=steps)


def test_evaluate_tasks_summary(maze_agent):
  for mode, patience, planned in (("greedy_then_plan", 0, 1.0),
                                  ("greedy", 50, 0.0)):
    results = ogbench_eval.evaluate_tasks(lambda: _short_env(5), maze_agent,
                                          episodes_per_task=1, seed=0,
                                          mode=mode, patience=patience)
    assert results["episodes_per_task"] == 1
    assert len(results["per_task"]) == ogbench_eval.NUM_TASKS
    assert all(isinstance(x, float) for x in results["per_task"])
    assert 0.0 <= results["success_rate"] <= 1.0
    assert results["success_rate"] == pytest.approx(
        np.mean(results["per_task"]))
    low, high = results["success_ci95"]
    assert 0.0 <= low <= results["success_rate"] <= high <= 1.0
    assert results["planner_fraction"] == planned
    assert 1.0 <= results["mean_steps"] <= 5.0


def test_validation_options_avoid_the_tasks(env):
  u = env.unwrapped
  options = ogbench_eval.validation_options(env, 12, seed=3)
  assert options == ogbench_eval.validation_options(env, 12, seed=3)
  assert options != ogbench_eval.validation_options(env, 12, seed=4)
  assert len(options) == 12
  free, _ = ogbench_maze.cells(u.maze_map)
  tasks = {(tuple(t["init_ij"]), tuple(t["goal_ij"])) for t in u.task_infos}
  for opt in options:
    a, g = opt["task_info"]["init_ij"], opt["task_info"]["goal_ij"]
    assert a in free and g in free and (a, g) not in tasks
    assert ogbench_maze.bfs_steps(u.maze_map, g)[a] >= 4


def test_validation_options_among_visited_cells(env):
  u = env.unwrapped
  free, _ = ogbench_maze.cells(u.maze_map)
  visited = free[:12]
  xy = np.array([u.ij_to_xy(c) for c in visited for _ in range(3)])
  xy += np.random.default_rng(0).uniform(-1, 1, xy.shape)  # inside the cell
  steps = {g: ogbench_maze.bfs_steps(u.maze_map, g) for g in visited}
  diameter = max(steps[g][a] for g in visited for a in visited)
  for fraction in (0.5, 0.9):
    options = ogbench_eval.validation_options(env, 30, 1, xy, fraction)
    assert len(options) == 30
    for opt in options:
      a, g = opt["task_info"]["init_ij"], opt["task_info"]["goal_ij"]
      assert a in visited and g in visited
      assert steps[g][a] >= max(4, np.ceil(fraction * diameter))
  one_cell = np.array([u.ij_to_xy(free[0])] * 5)
  with pytest.raises(ValueError, match="only 1 free cells"):
    ogbench_eval.validation_options(env, 3, 0, one_cell)


def test_diagnose_failures_explains_each_failed_episode(maze_agent, env):
  # 20 steps cannot cross half the maze: every episode fails.
  report = ogbench_eval.diagnose_failures(lambda: _short_env(20), maze_agent,
                                          3, seed=5, mode="plan")
  assert report["success_rate"] == 0.0 and len(report["failures"]) == 3
  free, _ = ogbench_maze.cells(env.unwrapped.maze_map)
  n = maze_agent.graph.num_nodes
  for f in report["failures"]:
    for key in ("start", "goal", "end_cell", "localised_cell"):
      assert tuple(f[key]) in free, (key, f)
    assert len(f["nearest_phi_ranks"]) == 8
    assert all(0 <= r < n for r in f["nearest_phi_ranks"])
    assert len(set(f["nearest_phi_ranks"])) == 8


class _PlanningStub:
  """What EpisodePlans reads from an Agent, over a given graph."""

  def __init__(self, graph, prune_after, lookahead=1):
    self.graph, self.prune_after, self.lookahead = graph, prune_after, lookahead

  def plan_tables(self, goals):
    return agent_lib.next_hops(self.graph, goals)

  def plan_costs(self, goals):
    return agent_lib.costs_to_go(self.graph, goals)

  def usable(self):
    return np.ones(self.graph.num_nodes, bool)


def test_episode_plans_prune_only_the_stuck_episode():
  # Path 0-1-2-3 and a cheap "shortcut" 0 -> 3 (a wall the metric missed).
  path = _both_ways([(0, 1), (1, 2), (2, 3)])
  graph = _graph(path + [(0, 3)], n=4, k=3,
                 costs=[1.0] * len(path) + [0.5])
  plans = agent_lib.EpisodePlans(_PlanningStub(graph, prune_after=3),
                                 np.array([3, 3, 3]))
  assert plans.tables[0, 0] == 3
  running = np.array([True, True, False])
  for t in range(3):  # episode 0 stuck on node 0; 1 moves; 2 is not watched
    pruned = plans.observe(np.array([0, [1, 2, 3][t], 0]), running)
    assert not pruned.any()
  pruned = plans.observe(np.array([0, 3, 0]), running)
  np.testing.assert_array_equal(pruned, [True, False, False])
  assert plans.removed[0] == [(0, 3)] and plans.removed[1] == []
  assert plans.tables[0, 0] == 1 and plans.tables[1, 0] == 3
  assert plans.costs[0, 0] == pytest.approx(3.0)
  assert not plans.usable[0, 0] and plans.usable[1:].all()
  assert np.isinf(plans.localise_costs()[0]).all()
  np.testing.assert_array_equal(plans.localise_costs()[1], plans.costs[1])
  np.testing.assert_array_equal(plans.prunes, [1, 0, 0])
  never = agent_lib.EpisodePlans(_PlanningStub(graph, prune_after=0),
                                 np.array([3]))
  for _ in range(10):
    assert not never.observe(np.array([0]), np.array([True])).any()


def test_replanning_matches_planning_on_the_cut_graph():
  graph = _graph(_both_ways([(0, 1), (1, 2), (2, 3)]) + [(0, 3)], n=4, k=3,
                 costs=[1.0] * 6 + [0.5])
  plans = agent_lib.EpisodePlans(_PlanningStub(graph, prune_after=1),
                                 np.array([3, 3]))
  for removed in ([(0, 3)], [(0, 3), (1, 2)]):  # the second disconnects 0-1
    plans.removed[0] = removed
    tables, costs = plans._replan(0)  # pylint: disable=protected-access
    cut = agent_lib.without_edges(graph, removed)
    np.testing.assert_array_equal(tables,
                                  agent_lib.next_hops(cut, np.array([3]))[0])
    np.testing.assert_array_equal(costs,
                                  agent_lib.costs_to_go(cut, np.array([3]))[0])


def test_lookahead_and_without_edges():
  graph = _graph(_both_ways([(0, 1), (1, 2), (2, 3)]), n=4, k=2)
  table = agent_lib.next_hops(graph, np.array([3]))[0]
  assert agent_lib.lookahead_edges(table, 0, 2) == [(0, 1), (1, 2)]
  assert agent_lib.lookahead_edges(table, 3, 2) == []
  cut = agent_lib.without_edges(graph, [(1, 2)])
  np.testing.assert_array_equal(agent_lib.next_hops(cut, np.array([3]))[0],
                                [-1, -1, 3, 3])
  assert np.asarray(graph.mask).sum() == 6  # the original is untouched


def test_write_config_ignores_top_level_and_group_keys(tmp_path):
  config = ogbench_config.get_config(f"{NAME},smoke")
  pipeline.write_config(config, str(tmp_path))
  changed = config.copy_and_resolve_references()
  changed.quiet, changed.agent.prefilter = True, 7
  pipeline.write_config(changed, str(tmp_path),
                        ignore=("quiet", "agent.prefilter"))
  with pytest.raises(ValueError, match="quiet"):
    pipeline.write_config(changed, str(tmp_path), ignore=("agent.prefilter",))


# experiments.run end to end.


def _run_binary(workdir, data_path, *flags):
  cmd = [sys.executable, "-m", "experiments.run",
         f"--config=experiments/configs/ogbench.py:{NAME},smoke",
         f"--workdir={workdir}", f"--config.data_path={data_path}",
         "--config.quiet=True", *flags]
  return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True,
                        check=False, timeout=600,
                        env=dict(os.environ, MUJOCO_GL="egl"))


@pytest.mark.slow
def test_experiments_run_smoke(medium10, tmp_path):
  train, val = medium10
  path = str(tmp_path / f"{NAME}.npz")
  ogbench_maze.write(path, train)
  ogbench_maze.write(ogbench_maze.val_path(path), val)
  workdir = tmp_path / "wd"
  # Smoke settings, cut further: few steps (compiles dominate), 2 episodes.
  proc = _run_binary(workdir, path, "--config.local_metric.steps=200",
                     "--config.plan2vec.steps=50",
                     "--config.controller.steps=250",
                     "--config.controller.batch_size=128",
                     "--config.agent.prefilter=16",
                     "--config.data.max_episodes=2")
  assert proc.returncode == 0, proc.stderr[-3000:]
  results = json.loads((workdir / "results.json").read_text())
  assert 0.0 <= results["success_rate"] <= 1.0
  assert len(results["per_task"]) == 5
  assert all(isinstance(x, float) and 0 <= x <= 1
             for x in results["per_task"])
  assert results["episodes_per_task"] == 2
  low, high = results["success_ci95"]
  assert 0.0 <= low <= results["success_rate"] <= high <= 1.0
  assert results["timings_s"]["total"] > 0
  assert results["dataset"]["episodes"] == 2
  assert results["dataset"]["sha256"] == files.npz_content_sha256(path)
  assert results["dataset"]["frames"] == 2 * 1001
  # graph nodes: a cover of the node set (every 10th of 1 001 frames)
  assert 0 < results["dataset"]["nodes"] <= 2 * 101
  assert (workdir / "config.json").exists()
  assert (workdir / "metrics.jsonl").stat().st_size > 0
  assert (workdir / "embedding.npy").exists()
  assert (workdir / "episodes.png").read_bytes()[:4] == b"\x89PNG"
  assert "success_rate" in proc.stdout


@pytest.mark.slow
def test_experiments_run_bad_data_path(tmp_path):
  path = _bad_file(tmp_path, "garbage")
  workdir = tmp_path / "wd"
  proc = _run_binary(workdir, path)
  assert proc.returncode != 0
  lines = [line for line in proc.stderr.strip().splitlines() if line.strip()]
  assert len(lines) == 1, proc.stderr
  assert lines[0].startswith("error: ") and path in lines[0], lines[0]
  assert not (workdir / "results.json").exists()


def test_localise_margin_prefers_progress():
  # Two candidate nodes the metric scores 0.1 and 0.3 from the query: with
  # margin 0 the closer wins; with margin 0.5 the one nearer the goal.
  metric, params = _distance_metric()
  node_obs = jnp.asarray([[0.0, 0.0], [0.2, 0.0], [5.0, 5.0]], jnp.float32)
  node_emb = node_obs
  ok = jnp.ones(3, bool)
  obs = jnp.asarray([[0.05, 0.0]], jnp.float32)
  cost = jnp.asarray([[4.0, 3.0, 0.0]], jnp.float32)
  plain = agent_lib.localise_nodes(metric, params, node_obs, node_emb, ok,
                                   obs, obs, 2)
  toward = agent_lib.localise_nodes(metric, params, node_obs, node_emb, ok,
                                    obs, obs, 2, cost, 0.5)
  unreachable = agent_lib.localise_nodes(
      metric, params, node_obs, node_emb, ok, obs, obs, 2,
      jnp.full((1, 3), jnp.inf), 0.5)
  assert int(plain[0]) == 0 and int(toward[0]) == 1
  assert int(unreachable[0]) == 0


def test_localise_stay_margin_keeps_the_previous_node():
  # Scores (2 x distance) from the query: node 0 0.1, node 1 0.3, node 2 far.
  # Hysteresis keeps the last node 1 within 0.5 of the closest, drops it
  # outside 0.1, ignores -1 and a node localisation may not choose.
  metric, params = _distance_metric()
  node_obs = jnp.asarray([[0.0, 0.0], [0.2, 0.0], [5.0, 5.0]], jnp.float32)
  obs = jnp.asarray([[0.05, 0.0]] * 4, jnp.float32)
  prev = jnp.asarray([1, 1, -1, 2], jnp.int32)

  def localise(margin, ok=None):
    ok = jnp.ones(3, bool) if ok is None else ok
    return np.asarray(agent_lib.localise_nodes(
        metric, params, node_obs, node_obs, ok, obs, obs, 2, prev_node=prev,
        stay_margin=margin))

  assert localise(0.5).tolist() == [1, 1, 0, 0]  # node 2 scores 14 away
  assert localise(0.1).tolist() == [0, 0, 0, 0]
  assert localise(20.0).tolist() == [1, 1, 0, 2]
  assert localise(20.0, jnp.asarray([True, False, False])).tolist() == [
      0, 0, 0, 0]


class _TwiceDistance:
  """A stand-in local metric: score = 2 x Euclidean distance."""

  def scores(self, params, obs_a, obs_b):
    del params
    return 2.0 * jnp.linalg.norm(obs_a - obs_b, axis=-1)


def _distance_metric():
  return _TwiceDistance(), None


def test_nearest_candidates_match_the_matrix_search():
  from p2v_jax import candidates  # pylint: disable=import-outside-toplevel
  from p2v_jax import neighbors  # pylint: disable=import-outside-toplevel
  obs = np.random.default_rng(0).normal(size=(500, 2)).astype(np.float32)
  obs[7] = obs[8]  # an exact duplicate must not list itself
  tree = candidates.nearest_candidates(obs, 12)
  brute = np.asarray(neighbors.pixel_candidates(obs, 12))
  assert tree.shape == (500, 12) and tree.dtype == np.int32
  assert not (tree == np.arange(500)[:, None]).any()
  # the same neighbours up to ties (the duplicates tie for some rows)
  def dist(idx):
    return np.sort(np.linalg.norm(obs[idx] - obs[:, None], axis=-1), 1)
  np.testing.assert_allclose(dist(tree), dist(brute), atol=1e-5)
  assert np.mean(np.all(np.sort(tree, 1) == np.sort(brute, 1), 1)) > 0.99


def test_coverage_subset_is_a_cover():
  from p2v_jax import candidates  # pylint: disable=import-outside-toplevel
  rng = np.random.default_rng(1)
  obs = rng.uniform(0, 10, size=(2000, 2)).astype(np.float32)
  cand = candidates.nearest_candidates(obs, 32)
  scores = np.linalg.norm(obs[cand] - obs[:, None], axis=-1)
  keep = candidates.coverage_subset(cand, scores, 0.5, seed=0)
  kept = obs[keep]
  pair = np.linalg.norm(kept[:, None] - kept[None], axis=-1)
  np.fill_diagonal(pair, np.inf)
  # no two kept points closer than the threshold (each checked its own
  # candidates, which reach beyond 0.5 at this density) ...
  assert pair.min() >= 0.5
  # ... and every point within 0.5 of a kept one
  nearest = np.linalg.norm(obs[:, None] - kept[None], axis=-1).min(1)
  assert nearest.max() < 0.5
  assert 100 < len(keep) < 2000
  np.testing.assert_array_equal(
      keep, candidates.coverage_subset(cand, scores, 0.5, seed=0))


def test_ogbench_table(tmp_path):
  from p2v_jax.paper import ogbench_table  # pylint: disable=import-outside-toplevel
  dirs = []
  for seed, rate in ((0, 1.0), (1, 0.9)):
    d = tmp_path / f"seed{seed}"
    d.mkdir()
    results = dict(
        success_rate=rate, per_task=[rate] * 5, episodes_per_task=20,
        timings_s=dict(total=100.0, data_generation=0.0), peak_rss_gib=1.0,
        commit="a" * 40, dirty=False, dataset=dict(nodes=123),
        config=dict(family="ogbench", seed=seed,
                    dataset="pointmaze-giant-navigate-v0",
                    data=dict(max_episodes=0), graph=dict(coverage=0.5),
                    data_path=""))
    (d / "results.json").write_text(json.dumps(results))
    dirs.append(str(d))
  rows = ogbench_table.collect(dirs + [str(tmp_path / "missing")])
  assert list(rows) == ["pointmaze-giant-navigate-v0"]
  summary = ogbench_table.summarise(rows["pointmaze-giant-navigate-v0"])
  assert summary["seeds"] == [0, 1]
  assert summary["mean"] == pytest.approx(0.95)
  assert summary["std"] == pytest.approx(0.05)
  text = ogbench_table.markdown(rows)
  assert "**95.0 ± 5.0** (2 seeds" in text and "| 68 [1] |" in text
  assert "OGBench paper" in text
