"""Compile once: a second call with same-shaped, different-valued inputs
compiles nothing.

Counts come from the `compile_log` fixture (conftest.py): every lowering
logs 'Compiling <name> ...' under `jax.log_compiles`, persistent-cache hits
included, so a first call that lists its function shows the count can be
non-zero. New input values are made before each `with` block, so eager ops
that build them are not counted. The neighbour search's own check is in
test_neighbors_graph.py; the local-metric train chunk's in
test_local_metric.py.
"""

import jax
import jax.numpy as jnp
import numpy as np
import optax

from p2v_jax import local_metric as lm
from p2v_jax import neighbors
from p2v_jax import nets
from p2v_jax import plan2vec
from p2v_jax import planning
from test_plan2vec import line_graph


def state_metric(obs, seed=0):
  mean, std = obs.mean(0, keepdims=True), obs.std(0, keepdims=True)
  net, params = nets.init_network(
      lambda rngs: nets.StatePairMetric(obs.shape[1], mean, std, embed=8,
                                        hidden=(16,), rngs=rngs), seed)
  return lm.LocalMetric(net), params


def embedding_net(obs, seed=0):
  mean, std = obs.mean(0, keepdims=True), obs.std(0, keepdims=True)
  return nets.init_network(
      lambda rngs: nets.StateEmbedding(obs.shape[1], mean, std, hidden=(16,),
                                       latent=4, rngs=rngs), seed)




def scaled(params, factor):
  return jax.tree_util.tree_map(lambda x: x * factor, params)


def test_score_pairs_compiles_once(compile_log):
  rng = np.random.default_rng(0)
  obs = rng.normal(size=(30, 2)).astype(np.float32)
  metric, params = state_metric(obs)
  first, second = rng.integers(0, 30, (2, 50)).astype(np.int32)
  with compile_log() as names:
    lm.score_pairs(metric, params, obs, first, second, batch_size=32)
  assert "jit(batch_scores)" in names
  # New observations, parameters and pairs, and fewer of them: the padded
  # batches have the same shape.
  obs2 = rng.normal(size=(30, 2)).astype(np.float32)
  params2 = scaled(params, 1.1)
  first2, second2 = rng.integers(0, 30, (2, 40)).astype(np.int32)
  with compile_log() as names:
    scores = lm.score_pairs(metric, params2, obs2, first2, second2,
                            batch_size=32)
  assert names == []
  direct = metric.scores(params2, jnp.asarray(obs2[first2]),
                         jnp.asarray(obs2[second2]))
  np.testing.assert_allclose(scores, direct, rtol=1e-5, atol=1e-6)


def test_embed_nodes_compiles_once(compile_log):
  rng = np.random.default_rng(1)
  obs = jnp.asarray(rng.normal(size=(12, 3)), jnp.float32)
  net, params = embedding_net(np.asarray(obs))
  with compile_log() as names:
    plan2vec.embed_nodes(net, params, obs)
  assert "jit(embed_nodes)" in names
  obs2 = jnp.asarray(rng.normal(size=(12, 3)), jnp.float32)
  params2 = scaled(params, 0.9)
  with compile_log() as names:
    emb = plan2vec.embed_nodes(net, params2, obs2)
  assert names == []
  np.testing.assert_allclose(emb, net.bind(params2)(obs2), rtol=1e-5,
                             atol=1e-6)


def test_plan2vec_train_chunk_compiles_once(compile_log):
  rng = np.random.default_rng(2)
  obs = rng.normal(size=(10, 3)).astype(np.float32)
  net, params = embedding_net(obs)
  optimizer = optax.adam(3e-3)
  chunk = plan2vec.make_train_chunk(
      net, optimizer, uniform_batch=16, rollout_agents=4, rollout_horizon=5,
      epsilon=0.3, her_fraction=0.5, target_tau=0.05, steps_per_call=3,
      refresh_every=1, seed=0, huber_delta=1.0)
  state = plan2vec.init_state(params, optimizer)
  obs1, graph1 = jnp.asarray(obs), line_graph(10)
  with compile_log() as names:
    state, _ = chunk(state, obs1, graph1)
  assert "jit(chunk)" in names
  obs2 = jnp.asarray(rng.normal(size=(10, 3)), jnp.float32)
  graph2 = line_graph(10, cost=0.5)
  with compile_log() as names:
    state, metrics = chunk(state, obs2, graph2)
  assert names == []
  assert int(state.step) == 6
  assert set(metrics) == {"plan2vec/loss", "plan2vec/abs_residual",
                          "plan2vec/mean_target"}
  assert all(np.isfinite(float(v)) for v in metrics.values())


def test_greedy_walks_compile_once(compile_log):

  def goal_cost(cand, goals, aux):  # a new static argument per test run
    return planning.embedding_cost(cand, goals, aux)

  rng = np.random.default_rng(3)
  emb = jnp.asarray(rng.normal(size=(8, 2)), jnp.float32)
  starts, goals = (jnp.asarray(x, jnp.int32)
                   for x in rng.integers(0, 8, (2, 5)))
  graph = line_graph(8)
  with compile_log() as names:
    planning.greedy_walks(graph, emb, starts, goals, goal_cost=goal_cost,
                          horizon=4)
  assert "jit(greedy_walks)" in names
  emb2 = jnp.asarray(np.arange(8.0)[:, None] ** 1.5 * [1.0, 0.0],
                     jnp.float32)
  starts2 = jnp.asarray([0, 7, 3, 5, 2], jnp.int32)
  goals2 = jnp.asarray([7, 0, 3, 1, 6], jnp.int32)
  graph2 = line_graph(8, cost=0.3)
  with compile_log() as names:
    paths = planning.greedy_walks(graph2, emb2, starts2, goals2,
                                  goal_cost=goal_cost, horizon=4)
  assert names == []
  np.testing.assert_array_equal(paths, [[0, 1, 2, 3, 4], [7, 6, 5, 4, 3],
                                        [3, 2, 3, 2, 3], [5, 4, 3, 2, 1],
                                        [2, 3, 4, 5, 6]])


def test_nearest_nodes_and_pixel_candidates_compile_once(compile_log):
  rng = np.random.default_rng(4)
  nodes = rng.normal(size=(20, 2)).astype(np.float32)
  query = rng.normal(size=(7, 2)).astype(np.float32)
  metric, params = state_metric(nodes)
  kwargs = dict(chunk_size=4, key_block=8)  # neither divides its count
  with compile_log() as names:
    neighbors.nearest_nodes(metric, params, query, nodes, **kwargs)
    neighbors.pixel_candidates(nodes, 3, chunk_size=8)
  assert "jit(_nearest_chunk)" in names and "jit(_encode_block)" in names
  assert "jit(_pixel_knn_chunk)" in names
  nodes2 = rng.normal(size=(20, 2)).astype(np.float32)
  query2 = rng.normal(size=(7, 2)).astype(np.float32)
  params2 = scaled(params, 1.2)
  with compile_log() as names:
    idx, _ = neighbors.nearest_nodes(metric, params2, query2, nodes2,
                                     **kwargs)
    cand = neighbors.pixel_candidates(nodes2, 3, chunk_size=8)
  assert names == []
  scores = np.asarray(metric.scores(
      params2, jnp.asarray(np.repeat(query2, 20, 0)),
      jnp.asarray(np.tile(nodes2, (7, 1))))).reshape(7, 20)
  np.testing.assert_array_equal(idx, scores.argmin(1))
  dist = np.linalg.norm(nodes2[:, None] - nodes2[None], axis=-1)
  np.fill_diagonal(dist, np.inf)
  np.testing.assert_array_equal(np.sort(cand, 1),
                                np.sort(np.argsort(dist, 1)[:, :3], 1))
