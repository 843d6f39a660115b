"""Counted Dijkstra / A* and the metrics beyond success, on hand-made cases."""

import numpy as np
import pytest
import scipy.sparse.csgraph

from p2v_jax import eval_metrics
from p2v_jax import graph as graph_lib
from p2v_jax import graph_search


def graph_from_edges(n, edges, k=3):
  """Undirected unit-cost graph from (a, b) pairs, K slots per node."""
  idx = np.tile(np.arange(n, dtype=np.int32)[:, None], (1, k))
  score = np.full((n, k), np.inf, np.float32)
  valid = np.zeros((n, k), bool)
  fill = np.zeros(n, int)
  for a, b in edges:
    for s, d in ((a, b), (b, a)):
      idx[s, fill[s]], score[s, fill[s]], valid[s, fill[s]] = d, 1.0, True
      fill[s] += 1
  return graph_lib.from_neighbors(idx, score, valid, min_cost=0.05)


# 0 - 1 - 2 - 3 (goal)   and a dead-end branch 0 - 5 - 6 - 7; 4 isolated
BRANCH = [(0, 1), (1, 2), (2, 3), (0, 5), (5, 6), (6, 7)]


def test_dijkstra_counts_expansions_by_hand():
  csr = graph_search.Csr.from_graph(graph_from_edges(8, BRANCH))
  res = graph_search.astar(csr, 0, 3)
  assert res.path == [0, 1, 2, 3]
  assert res.cost == pytest.approx(3.0)
  # pops 0 | 1, 5 | 2, 6 | 3 (ties at cost 3 break on node id: 3 before 7)
  assert res.expanded == 6


def test_astar_with_exact_heuristic_expands_only_the_path():
  csr = graph_search.Csr.from_graph(graph_from_edges(8, BRANCH))
  h = np.array([3, 2, 1, 0, 9, 9, 9, 9], float)
  res = graph_search.astar(csr, 0, 3, heuristic=h)
  assert res.path == [0, 1, 2, 3]
  assert res.expanded == 4


def test_astar_unreachable_and_bad_heuristic():
  csr = graph_search.Csr.from_graph(graph_from_edges(8, BRANCH))
  res = graph_search.astar(csr, 0, 4)
  assert res.path == [] and res.cost == np.inf and res.expanded == 7
  with pytest.raises(ValueError, match="heuristic"):
    graph_search.astar(csr, 0, 3, heuristic=np.zeros(3))


def test_astar_cost_matches_scipy_on_a_random_graph():
  rng = np.random.default_rng(0)
  n, k = 60, 6
  idx = rng.integers(0, n, (n, k)).astype(np.int32)
  score = rng.uniform(0.1, 1.0, (n, k)).astype(np.float32)
  valid = rng.random((n, k)) < 0.8
  graph = graph_lib.from_neighbors(idx, score, valid)
  csr = graph_search.Csr.from_graph(graph)
  ref = scipy.sparse.csgraph.dijkstra(csr.to_scipy(), indices=[0])[0]
  for goal in range(1, n):
    res = graph_search.astar(csr, 0, goal)
    assert res.cost == pytest.approx(ref[goal]) if np.isfinite(
        ref[goal]) else res.cost == np.inf


def test_greedy_descent_follows_the_heuristic():
  csr = graph_search.Csr.from_graph(graph_from_edges(8, BRANCH))
  h = np.array([3, 2, 1, 0, 9, 9, 9, 9], float)
  res = graph_search.greedy_descent(csr, 0, 3, h, horizon=10)
  assert res.path == [0, 1, 2, 3] and res.expanded == 3
  trap = np.array([3, 9, 9, 0, 9, 1, 0.5, 0.2], float)  # lures into 5-6-7
  res = graph_search.greedy_descent(csr, 0, 3, trap, horizon=5)
  assert res.cost == np.inf and 3 not in res.path


def test_spl_by_hand():
  # (1 + 3/6 + 0) / 3
  value = eval_metrics.spl(np.array([True, True, False]), np.array([4, 6, -1]),
                           np.array([4.0, 3.0, 5.0]))
  assert value == pytest.approx(0.5)
  # a walk shorter than the "optimum" (start inside the region) counts 1
  assert eval_metrics.spl(np.array([True]), np.array([0]),
                          np.array([0.0])) == pytest.approx(1.0)


def test_rank_correlation_by_hand():
  true = np.array([1.0, 2.0, 3.0, 4.0, np.inf])
  assert eval_metrics.rank_correlation(np.array([0.1, 0.5, 0.7, 9.0, 1.0]),
                                       true) == pytest.approx(1.0)
  assert eval_metrics.rank_correlation(np.array([4.0, 3.0, 2.0, 1.0, 0.0]),
                                       true) == pytest.approx(-1.0)
  # one swapped pair of 4: rho = 1 - 6 * 2 / (4 * 15) = 0.8
  assert eval_metrics.rank_correlation(np.array([1.0, 3.0, 2.0, 4.0]),
                                       true[:4]) == pytest.approx(0.8)


def test_true_path_lengths_go_around_gaps():
  pos = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.2, 0.1],
                  [1.0, 1.0]])
  out = eval_metrics.true_path_lengths(pos, np.array([0]), radius=0.12)
  np.testing.assert_allclose(out[0, :4], [0.0, 0.1, 0.2, 0.3])
  assert np.isinf(out[0, 4])


def test_success_by_plan_length():
  rows = eval_metrics.success_by_plan_length(
      np.array([True, False, True, True]), np.array([1, 3, 3, 9]),
      edges=(0, 2, 4, 8, 16))
  assert rows == [
      {"min_hops": 0, "max_hops": 2, "episodes": 1, "success_rate": 1.0},
      {"min_hops": 2, "max_hops": 4, "episodes": 2, "success_rate": 0.5},
      {"min_hops": 8, "max_hops": 16, "episodes": 1, "success_rate": 1.0}]
