"""Objectives: each loss against a hand-computed value on small graphs."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from p2v_jax import graph as graph_lib
from p2v_jax import heads
from p2v_jax import objectives
from p2v_jax import plan2vec
from test_plan2vec import embedding_net, line_graph

f32 = lambda x: jnp.asarray(x, jnp.float32)


def hand_graph():
  """5 nodes, one-way edges 0->1 (1.0), 1->2 (2.0), 0->2 (4.0), 2->3 (0.5),
  3->0 (1.0), a duplicate slot 1->2 at 3.0; node 4 unreachable."""
  idx = np.array([[1, 2], [2, 2], [3, 2], [0, 3], [4, 4]], np.int32)
  score = np.array([[1.0, 4.0], [2.0, 3.0], [0.5, 0.0], [1.0, 0.0],
                    [0.0, 0.0]], np.float32)
  valid = np.array([[1, 1], [1, 1], [1, 0], [1, 0], [0, 0]], bool)
  return graph_lib.from_neighbors(idx, score, valid, min_cost=0.05)


def test_value_iteration_target_by_hand():
  # x has neighbours at 1-D embeddings 1 and 3 (costs 2 and 0.5); goal at 4
  nbr, goal = f32([[1.0], [3.0]]), f32([4.0])
  target = objectives.value_iteration_target(
      nbr, goal, f32([2.0, 0.5]), jnp.array([True, True]), jnp.array(False))
  np.testing.assert_allclose(float(target), min(2.0 + 3.0, 0.5 + 1.0))
  # the asymmetric MRN head: d(n, g) = |n_s - g_s| + relu(n_a - g_a)
  nbr2, goal2 = f32([[1.0, 5.0], [3.0, 0.0]]), f32([4.0, 2.0])
  target = objectives.value_iteration_target(
      nbr2, goal2, f32([0.0, 0.0]), jnp.array([True, True]),
      jnp.array(False), heads.mrn)
  np.testing.assert_allclose(float(target), min(3.0 + 3.0, 1.0 + 0.0))


def test_one_edge_target_by_hand():
  t = objectives.one_edge_target(f32([1.0]), f32([4.0]), f32(0.5),
                                 jnp.array(True), jnp.array(False))
  np.testing.assert_allclose(float(t), 3.5)
  assert float(objectives.one_edge_target(
      f32([1.0]), f32([4.0]), f32(0.5), jnp.array(True),
      jnp.array(True))) == 0.0
  assert np.isinf(float(objectives.one_edge_target(
      f32([1.0]), f32([4.0]), f32(0.5), jnp.array(False),
      jnp.array(False))))
  with pytest.raises(ValueError, match="ranks"):
    objectives.one_edge_target(f32([[1.0]]), f32([4.0]), f32(0.5),
                               jnp.array(True), jnp.array(False))


def test_expectile_loss_by_hand():
  # u = d - target: 1 (d too high, weight tau) and -2 (too low, 1 - tau)
  loss = objectives.expectile_loss(f32([1.0, -2.0]), 0.7)
  np.testing.assert_allclose(float(loss), (0.7 * 1 + 0.3 * 4) / 2, rtol=1e-6)
  # tau = 0.5 is half the squared error
  np.testing.assert_allclose(
      float(objectives.expectile_loss(f32([1.0, -2.0]), 0.5)), 1.25)


def test_qrl_loss_by_hand():
  loss = objectives.qrl_loss(f32([1.0, 3.0]), f32([2.0, 0.5, 9.0]),
                             f32([1.0, 1.0, 0.0]),
                             jnp.array([True, True, False]), cap=2.0,
                             penalty=10.0)
  softplus = lambda v: np.log1p(np.exp(v))
  want = (softplus(1.0) + softplus(-1.0)) / 2 + 10.0 * (1.0**2 + 0.0) / 2
  np.testing.assert_allclose(float(loss), want, rtol=1e-6)


def test_huber_loss_by_hand():
  np.testing.assert_allclose(
      float(objectives.huber_loss(f32([0.5, 3.0]), 1.0)),
      (0.5 * 0.25 + (3.0 - 0.5)) / 2)


def test_shortest_path_table_by_hand():
  graph = hand_graph()
  sources, table = objectives.shortest_path_table(graph, 5, seed=0)
  want = np.array([[0.0, 1.0, 3.0, 3.5, np.inf],      # from 0
                   [3.5, 0.0, 2.0, 2.5, np.inf],      # from 1 (cheaper 1->2)
                   [1.5, 2.5, 0.0, 0.5, np.inf],      # from 2
                   [1.0, 2.0, 4.0, 0.0, np.inf],      # from 3
                   [np.inf, np.inf, np.inf, np.inf, 0.0]])
  np.testing.assert_allclose(table, want[sources], rtol=1e-6)
  assert sorted(sources.tolist()) == [0, 1, 2, 3, 4]
  assert objectives.largest_path_cost(graph, seed=0, sources=5) == 4.0


def chain_chunk(objective, head="l2", steps=100):
  optimizer = optax.adam(3e-3)
  chunk = plan2vec.make_train_chunk(
      NET, optimizer, uniform_batch=64, rollout_agents=16, rollout_horizon=4,
      epsilon=0.3, her_fraction=0.5, target_tau=0.1, steps_per_call=steps,
      refresh_every=1, seed=0, huber_delta=1.0, head=head,
      objective=objective, qrl_cap=15.0, qrl_penalty=10.0)
  return chunk, optimizer


N = 12
OBS = np.random.default_rng(0).normal(size=(N, 8)).astype(np.float32)
NET, PARAMS = embedding_net(OBS, hidden=(32,), latent=8)


def fresh_params():
  """A copy of PARAMS: a train chunk donates (deletes) what it is given."""
  return jax.tree_util.tree_map(jnp.copy, PARAMS)


@pytest.mark.parametrize("objective,head", [
    ("value_iteration", "iqe"), ("expectile", "l2"), ("distillation", "mrn"),
    ("qrl", "iqe")])
def test_each_objective_learns_a_chain(objective, head):
  """Every objective, on a chain of 12 nodes at cost 1, orders distances
  along the chain: d to the far end grows with the hops."""
  graph = line_graph(N, cost=1.0)
  table = None
  if objective == "distillation":
    table = tuple(jnp.asarray(a) for a in
                  objectives.shortest_path_table(graph, N, seed=0))
  chunk, optimizer = chain_chunk(objective, head)
  state = plan2vec.init_state(fresh_params(), optimizer)
  for _ in range(12 if objective == "qrl" else 6):
    state, metrics = chunk(state, jnp.asarray(OBS), graph, table)
    assert np.isfinite(float(metrics["plan2vec/loss"]))
  emb = np.asarray(plan2vec.embed_nodes(NET, state.params, jnp.asarray(OBS)))
  d = np.asarray(heads.to_goal(heads.get(head), jnp.asarray(emb),
                               jnp.asarray(emb[-1])))
  rank = np.corrcoef(np.argsort(np.argsort(-d)), np.arange(N))[0, 1]
  assert rank > 0.9, (objective, head, d)


def test_distillation_needs_its_table():
  chunk, optimizer = chain_chunk("distillation")
  state = plan2vec.init_state(fresh_params(), optimizer)
  with pytest.raises(ValueError, match="shortest-path table"):
    chunk(state, jnp.asarray(OBS), line_graph(N))
  with pytest.raises(ValueError, match="plan2vec.objective"):
    objectives.check_objective("td3")


def test_value_iteration_default_is_unchanged_by_the_head_argument():
  """head='l2' through heads.py gives today's Plan2Vec step bit for bit."""
  graph = line_graph(N)
  outs = []
  for kw in ({}, {"head": "l2", "objective": "value_iteration"}):
    chunk = plan2vec.make_train_chunk(
        NET, optax.adam(1e-3), uniform_batch=32, rollout_agents=8,
        rollout_horizon=4, epsilon=0.3, her_fraction=0.5, target_tau=0.1,
        steps_per_call=5, refresh_every=1, seed=3, huber_delta=1.0, **kw)
    state, _ = chunk(plan2vec.init_state(fresh_params(), optax.adam(1e-3)),
                     jnp.asarray(OBS), graph)
    outs.append(jax.tree_util.tree_leaves(state.params))
  for a, b in zip(*outs):
    np.testing.assert_array_equal(a, b)
