"""Tests of Plan2Vec value iteration and of the greedy planner."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
import scipy.stats

from p2v_jax import graph as graph_lib
from p2v_jax import graph_search
from p2v_jax import nets
from p2v_jax import plan2vec
from p2v_jax import planning


def line_graph(n, cost=1.0):
  """Node i has edges to i - 1 and i + 1; padded slots point at i."""
  nodes = np.arange(n)
  valid = np.stack([nodes > 0, nodes < n - 1], axis=1)
  idx = np.where(valid, np.stack([nodes - 1, nodes + 1], axis=1),
                 nodes[:, None]).astype(np.int32)
  score = np.full((n, 2), cost, np.float32)
  return graph_lib.from_neighbors(idx, score, valid, min_cost=0.05)


def embedding_net(obs, hidden=(64, 64), latent=8, seed=0):
  mean = obs.mean(0, keepdims=True)
  std = obs.std(0, keepdims=True)
  return nets.init_network(
      lambda rngs: nets.StateEmbedding(obs.shape[1], mean, std, hidden=hidden,
                                       latent=latent, rngs=rngs), seed)


def f32(x):
  return jnp.asarray(x, jnp.float32)


# safe_norm, Bellman target and residual.


def test_safe_norm_value_and_gradient():
  np.testing.assert_allclose(float(plan2vec.safe_norm(f32([3.0, 4.0]))), 5.0)
  assert float(plan2vec.safe_norm(f32([0.0, 0.0]))) == 0.0
  grad = jax.grad(plan2vec.safe_norm)
  np.testing.assert_allclose(grad(f32([3.0, 4.0])), [0.6, 0.8], rtol=1e-6)
  at_zero = np.asarray(grad(f32([0.0, 0.0])))
  assert np.all(np.isfinite(at_zero))
  np.testing.assert_array_equal(at_zero, [0.0, 0.0])
  np.testing.assert_allclose(
      plan2vec.safe_norm(f32([[3.0, 4.0], [0.0, 0.0], [1.0, 0.0]])),
      [5.0, 0.0, 1.0])


def hand_target_inputs():
  # Goal at (0, 0); neighbours at (3, 4), (1, 0) and a masked one at (0, 0)
  # that would win if it counted.
  nbr = f32([[3.0, 4.0], [1.0, 0.0], [0.0, 0.0]])
  goal = f32([0.0, 0.0])
  cost = f32([1.0, 0.5, 0.1])
  mask = jnp.array([True, True, False])
  return nbr, goal, cost, mask


def test_bellman_target_by_hand():
  nbr, goal, cost, mask = hand_target_inputs()
  # min(1 + 5, 0.5 + 1) = 1.5; the masked 0.1 + 0 is ignored.
  target = plan2vec.bellman_target(nbr, goal, cost, mask, jnp.array(False))
  np.testing.assert_allclose(float(target), 1.5, rtol=1e-6)
  at_goal = plan2vec.bellman_target(nbr, goal, cost, mask, jnp.array(True))
  assert float(at_goal) == 0.0
  none = plan2vec.bellman_target(nbr, goal, cost, jnp.zeros(3, bool),
                                 jnp.array(False))
  assert math.isinf(float(none)) and float(none) > 0


def test_bellman_target_blocks_gradients():
  nbr, goal, cost, mask = hand_target_inputs()
  grads = jax.grad(
      lambda n, g, c: plan2vec.bellman_target(n, g, c, mask, jnp.array(False)),
      argnums=(0, 1, 2))(nbr, goal, cost)
  for g in grads:
    np.testing.assert_array_equal(g, np.zeros_like(g))


def test_bellman_target_vmapped_matches_single():
  rng = np.random.default_rng(0)
  nbr = f32(rng.normal(size=(6, 4, 3)))
  goal = f32(rng.normal(size=(6, 3)))
  cost = f32(rng.uniform(0.1, 1.0, (6, 4)))
  mask = jnp.asarray(rng.uniform(size=(6, 4)) < 0.7)
  at_goal = jnp.array([False, True, False, False, True, False])
  batch = jax.vmap(plan2vec.bellman_target)(nbr, goal, cost, mask, at_goal)
  for i in range(6):
    q = [float(cost[i, k]) + float(np.linalg.norm(nbr[i, k] - goal[i]))
         for k in range(4) if mask[i, k]]
    expected = 0.0 if at_goal[i] else (min(q) if q else np.inf)
    np.testing.assert_allclose(float(batch[i]), expected, rtol=1e-5)


def test_bellman_target_rejects_bad_ranks():
  nbr, goal, cost, mask = hand_target_inputs()
  with pytest.raises(ValueError, match="ranks"):
    plan2vec.bellman_target(nbr[None], goal, cost, mask, jnp.array(False))
  with pytest.raises(ValueError, match="ranks"):
    plan2vec.bellman_residual(goal[None], goal, f32(1.0))


def test_bellman_residual_by_hand():
  x, g = f32([0.0, 0.0]), f32([3.0, 4.0])
  np.testing.assert_allclose(float(plan2vec.bellman_residual(x, g, f32(2.0))),
                             3.0)
  assert float(plan2vec.bellman_residual(x, g, f32(np.inf))) == 0.0
  # No update and a finite (zero) gradient where the target is +inf.
  grad = jax.grad(plan2vec.bellman_residual, argnums=(0, 1))(
      x, g, f32(np.inf))
  for gr in grad:
    np.testing.assert_array_equal(gr, [0.0, 0.0])
  # Gradient of V = ||x - g|| where the target is finite.
  gx, gg = jax.grad(plan2vec.bellman_residual, argnums=(0, 1))(
      x, g, f32(2.0))
  np.testing.assert_allclose(gx, [-0.6, -0.8], rtol=1e-6)
  np.testing.assert_allclose(gg, [0.6, 0.8], rtol=1e-6)
  # x == g: finite gradient.
  gx, _ = jax.grad(plan2vec.bellman_residual, argnums=(0, 1))(g, g, f32(1.0))
  assert np.all(np.isfinite(gx))


# Greedy steps and walks.


def hand_graph():
  idx = np.array([[1, 2, 3], [0, 4, 1], [0, 3, 2], [2, 3, 3], [4, 4, 4]],
                 np.int32)
  valid = np.array([[1, 1, 0], [1, 1, 0], [1, 1, 0], [1, 0, 0], [0, 0, 0]],
                   bool)
  return graph_lib.from_neighbors(idx, np.ones((5, 3), np.float32), valid)


HAND_EMB = f32([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [2.0, 0.5], [1.0, 1.0]])


@pytest.mark.parametrize("node,goal,expected", [
    (0, [2.0, 0.5], 1),  # 3 would be closer but its slot is masked
    (0, [0.0, 2.0], 2),
    (1, [1.0, 1.0], 4),
    (1, [-1.0, 0.0], 0),
    (3, [2.0, 0.5], 2),  # the only edge, even though 3 is the goal itself
    (4, [0.0, 0.0], 4),  # no edge: stay
])
def test_greedy_step_by_hand(node, goal, expected):
  graph = hand_graph()
  cand = graph.idx[node]
  cost = plan2vec.safe_norm(HAND_EMB[cand] - f32(goal)[None])
  nxt = plan2vec.greedy_step(cand, graph.mask[node], cost)
  assert int(nxt) == expected


def test_greedy_step_ties_and_ranks():
  cand = jnp.array([5, 6, 7, 8], jnp.int32)
  mask = jnp.array([False, True, True, True])
  # 6 and 8 tie at the minimum: the first slot wins (argmin).
  cost = f32([0.0, 1.0, 2.0, 1.0])
  assert int(plan2vec.greedy_step(cand, mask, cost)) == 6
  batch = jax.vmap(plan2vec.greedy_step)(
      jnp.stack([cand, cand]), jnp.stack([mask, ~mask]),
      jnp.stack([cost, cost]))
  np.testing.assert_array_equal(batch, [6, 5])
  with pytest.raises(ValueError, match="ranks"):
    plan2vec.greedy_step(cand[None], mask, cost)


def test_greedy_walks_match_the_host_walk():
  """The jitted walk and graph_search.greedy_descent take the same steps."""
  n, horizon = 40, 12
  rng = np.random.default_rng(0)
  nodes = np.arange(n)
  idx = np.stack([(nodes + d) % n for d in (1, -1, 7, -7)], 1)
  valid = rng.uniform(size=idx.shape) < 0.8
  valid[3] = False  # a node with no edge stays put
  idx = np.where(valid, idx, nodes[:, None]).astype(np.int32)
  graph = graph_lib.from_neighbors(idx, np.ones(idx.shape, np.float32), valid)
  csr = graph_search.Csr.from_graph(graph)
  # No ties: the CSR lists a node's edges by neighbour id, the graph by slot.
  emb = rng.normal(size=(n, 2)).astype(np.float32)
  starts, goals = rng.integers(0, n, (2, 64)).astype(np.int32)
  paths = np.asarray(planning.greedy_walks(
      graph, jnp.asarray(emb), jnp.asarray(starts), jnp.asarray(goals),
      goal_cost=planning.embedding_cost, horizon=horizon))
  for path, start, goal in zip(paths, starts, goals):
    diff = emb - emb[goal]
    h = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    host = graph_search.greedy_descent(csr, int(start), lambda _: False, h,
                                       horizon).path
    host += [host[-1]] * (horizon + 1 - len(host))  # a dead end stays put
    np.testing.assert_array_equal(path, host)


def test_greedy_walks_on_a_line():
  graph = line_graph(5)
  # Uneven spacing so that no step is a tie.
  emb = f32([[0.0], [1.0], [3.0], [6.0], [10.0]])
  starts = jnp.array([0, 4, 2], jnp.int32)
  goals = jnp.array([4, 1, 2], jnp.int32)
  paths = planning.greedy_walks(graph, emb, starts, goals,
                                goal_cost=planning.embedding_cost, horizon=6)
  np.testing.assert_array_equal(paths, [[0, 1, 2, 3, 4, 3, 4],
                                        [4, 3, 2, 1, 0, 1, 0],
                                        [2, 1, 2, 1, 2, 1, 2]])
  pos = np.stack([np.arange(5.0), np.zeros(5)], axis=1)
  success, hops = planning.score_walks(np.asarray(paths), np.asarray(goals),
                                       pos, success_radius=0.5)
  np.testing.assert_array_equal(success, [True, True, True])
  np.testing.assert_array_equal(hops, [4, 3, 0])


def test_score_walks_by_hand():
  pos = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 3.0]])
  paths = np.array([[0, 1, 2, 2], [3, 3, 3, 3], [0, 0, 1, 0]])
  goals = np.array([2, 0, 2])
  success, hops = planning.score_walks(paths, goals, pos, success_radius=1.0)
  # Walk 3 gets to distance exactly 1 from its goal: not inside (strict).
  np.testing.assert_array_equal(success, [True, False, False])
  np.testing.assert_array_equal(hops, [2, -1, -1])
  success, hops = planning.score_walks(paths, goals, pos, success_radius=1.5)
  np.testing.assert_array_equal(success, [True, False, True])
  np.testing.assert_array_equal(hops, [1, -1, 2])


def test_evaluate_by_hand():
  pos = np.stack([np.arange(5.0), np.zeros(5)], axis=1)
  paths = np.array([[0, 1, 2, 3, 4, 4],   # 4 hops, optimum 2: ratio 2
                    [0, 1, 2, 3, 3, 3],   # 3 hops, optimum 2: ratio 1.5
                    [0, 0, 0, 0, 0, 0],   # never arrives
                    [2, 1, 0, 0, 0, 0]])  # starts at its goal: ratio 1
  pairs = np.array([[0, 4], [0, 3], [0, 4], [2, 2]])
  optimal = np.array([2.0, 2.0, 4.0, 0.0])
  out = planning.evaluate(paths, pairs, pos, optimal, success_radius=0.5)
  assert out["success_rate"] == pytest.approx(0.75)
  assert out["episodes"] == 4
  assert out["path_ratio"] == pytest.approx(1.5)
  np.testing.assert_allclose(out["success_ci95"],
                             planning.wilson_interval(3, 4))
  failed = planning.evaluate(paths[2:3], pairs[2:3], pos, optimal[2:3], 0.5)
  assert failed["success_rate"] == 0.0 and math.isnan(failed["path_ratio"])


@pytest.mark.parametrize("k,n,expected", [
    (5, 10, (0.236593, 0.763407)),
    (0, 10, (0.0, 0.277532)),
    (10, 10, (0.722468, 1.0)),
    (0, 0, (0.0, 0.0)),
])
def test_wilson_interval_by_hand(k, n, expected):
  np.testing.assert_allclose(planning.wilson_interval(k, n), expected,
                             atol=1e-5)


def test_wilson_interval_matches_scipy():
  for k, n in ((3, 4), (17, 40), (1, 100)):
    ci = scipy.stats.binomtest(k, n).proportion_ci(method="wilson")
    z = scipy.stats.norm.ppf(0.975)
    np.testing.assert_allclose(planning.wilson_interval(k, n, z=z),
                               (ci.low, ci.high), rtol=1e-6)


def test_fewest_hops_to_goal():
  graph = line_graph(5)
  pos = np.stack([np.arange(5.0), np.zeros(5)], axis=1)
  hops = planning.fewest_hops_to_goal(graph, np.array([0, 0, 4, 2]),
                                      np.array([4, 2, 0, 2]), pos, 1.5)
  # Within 1.5 of node 4 are nodes 3 and 4, so 0 -> 3 is 3 hops.
  np.testing.assert_array_equal(hops, [3, 1, 3, 0])


def test_test_pairs():
  a = planning.test_pairs(30, 50, seed=4)
  assert a.shape == (50, 2) and a.dtype == np.int32
  assert a.min() >= 0 and a.max() < 30
  np.testing.assert_array_equal(a, planning.test_pairs(30, 50, seed=4))
  assert not np.array_equal(a, planning.test_pairs(30, 50, seed=5))


# Embeddings, rollouts, the train chunk.


def test_embed_all_pads_chunks():
  obs = np.random.default_rng(0).normal(size=(10, 3)).astype(np.float32)
  net, params = embedding_net(obs, hidden=(8,), latent=4)
  direct = net.bind(params)(jnp.asarray(obs))
  for chunk_size in (4, 5, 10, 64):
    emb = plan2vec.embed_all(net, params, jnp.asarray(obs), chunk_size)
    assert emb.shape == (10, 4)
    np.testing.assert_allclose(emb, direct, rtol=1e-5, atol=1e-6)


class _RowCounter:
  """A stand-in network that records the shape of every chunk it embeds."""

  def __init__(self):
    self.shapes = []

  def bind(self, params):
    def embed(x):
      self.shapes.append(x.shape)
      return x[:, :1] * params
    return embed


@pytest.mark.parametrize("n, chunk_size, chunks, rows", [
    (10_000, None, 1, 10_000),   # the default bound: one chunk, no padding
    (20_001, 8192, 3, 20_001),   # 3 x 6 667, not 3 x 8 192
    (10, 4, 3, 12),
])
def test_embed_all_pads_fewer_rows_than_chunks(n, chunk_size, chunks, rows):
  counter = _RowCounter()
  emb = plan2vec.embed_all(counter, jnp.float32(2.0),
                           jnp.arange(n, dtype=jnp.float32)[:, None],
                           chunk_size)
  np.testing.assert_array_equal(emb[:, 0], 2.0 * np.arange(n))
  (shape,) = counter.shapes  # lax.map traces the chunk once
  assert shape[0] * -(-n // shape[0]) == rows
  assert -(-n // shape[0]) == chunks


def test_rollout_pairs_follow_edges():
  n, agents, horizon = 12, 6, 5
  graph = line_graph(n)
  emb = f32(np.arange(n, dtype=np.float32)[:, None])
  rollout = jax.jit(lambda key: plan2vec.rollout_pairs(
      key, emb, graph, agents, horizon, epsilon=0.5, her_fraction=1.0))
  x, g = rollout(jax.random.key(0))
  assert x.shape == g.shape == (horizon * agents,)
  x = np.asarray(x).reshape(horizon, agents)
  g = np.asarray(g).reshape(horizon, agents)
  assert np.all(np.abs(np.diff(x, axis=0)) == 1)  # every step is an edge
  for a in range(agents):
    for t in range(horizon):
      # Hindsight goals are states the same walk reaches later; the walk's
      # last node (after `horizon` steps) is one step from x[-1].
      later = set(x[t + 1:, a].tolist())
      assert g[t, a] in later or abs(int(g[t, a]) - int(x[-1, a])) == 1


def test_init_state_copies_target():
  obs = np.random.default_rng(0).normal(size=(6, 3)).astype(np.float32)
  _net, params = embedding_net(obs, hidden=(8,), latent=4)
  state = plan2vec.init_state(params, optax.adam(1e-3))
  for a, b in zip(jax.tree_util.tree_leaves(state.params),
                  jax.tree_util.tree_leaves(state.target_params)):
    np.testing.assert_array_equal(a, b)
  assert int(state.step) == 0


def make_chunk(net, steps_per_call, seed=0, lr=3e-3):
  optimizer = optax.adam(lr)
  chunk = plan2vec.make_train_chunk(
      net, optimizer, uniform_batch=64, rollout_agents=16, rollout_horizon=10,
      epsilon=0.3, her_fraction=0.5, target_tau=0.05,
      steps_per_call=steps_per_call, refresh_every=1, seed=seed,
      huber_delta=1.0)
  return chunk, optimizer


def test_chunk_does_not_recompile_for_committed_parameters(compile_log):
  """Parameters restored from a checkpoint are committed arrays; the state
  built on them must match the chunk's own outputs, or call 2 compiles."""
  n = 12
  obs = np.random.default_rng(0).normal(size=(n, 3)).astype(np.float32)
  net, params = embedding_net(obs, hidden=(8,), latent=4)
  params = jax.device_put(params, jax.devices()[0])
  chunk, optimizer = make_chunk(net, steps_per_call=2)
  state = plan2vec.init_state(params, optimizer)
  assert all(x.committed for x in jax.tree_util.tree_leaves(state))
  graph, inputs = line_graph(n), jnp.asarray(obs)
  with compile_log() as first_call:
    state, _ = chunk(state, inputs, graph)
  assert "jit(chunk)" in first_call
  with compile_log() as second_call:
    state, _ = chunk(state, inputs, graph)
  assert "jit(chunk)" not in second_call, second_call


def test_plan2vec_learns_a_chain():
  """30 random observations linked only by a chain graph, cost 1 per hop."""
  n = 30
  obs = np.random.default_rng(0).normal(size=(n, 8)).astype(np.float32)
  net, params = embedding_net(obs)
  graph = line_graph(n, cost=1.0)
  hops = np.abs(np.arange(n)[:, None] - np.arange(n)[None])
  upper = np.triu_indices(n, 1)

  def distances(p):
    emb = np.asarray(plan2vec.embed_nodes(net, p, jnp.asarray(obs)))
    return emb, np.linalg.norm(emb[:, None] - emb[None], axis=-1)

  _, d0 = distances(params)
  # Observations carry no chain order: at init there is no correlation.
  assert abs(scipy.stats.spearmanr(d0[upper], hops[upper])[0]) < 0.4
  chunk, optimizer = make_chunk(net, steps_per_call=50)
  state = plan2vec.init_state(params, optimizer)
  for _ in range(20):
    state, _metrics = chunk(state, jnp.asarray(obs), graph)
  emb, d = distances(state.params)
  assert scipy.stats.spearmanr(d[upper], hops[upper])[0] > 0.95
  assert scipy.stats.pearsonr(d[upper], hops[upper])[0] > 0.9
  pairs = np.array([(i, j) for i in range(n) for j in range(n) if i != j],
                   np.int32)
  paths = planning.greedy_walks(graph, jnp.asarray(emb),
                                jnp.asarray(pairs[:, 0]),
                                jnp.asarray(pairs[:, 1]),
                                goal_cost=planning.embedding_cost,
                                horizon=2 * n)
  pos = np.stack([np.arange(n, dtype=np.float64), np.zeros(n)], axis=1)
  success, _ = planning.score_walks(np.asarray(paths), pairs[:, 1], pos, 0.5)
  assert success.mean() > 0.9
