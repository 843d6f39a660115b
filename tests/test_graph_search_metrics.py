"""Counted Dijkstra / A* and the metrics beyond success, on hand-made cases."""

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse.csgraph

from p2v_jax.eval import metrics as eval_metrics
from p2v_jax import graph as graph_lib
from p2v_jax import graph_search
from p2v_jax.eval import planning_cost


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


def test_csr_keeps_the_cheapest_of_duplicate_edges():
  idx = np.array([[1, 1, 2], [0, 0, 0], [0, 0, 0]], np.int32)
  score = np.array([[0.7, 0.3, 0.9], [0.5, 0, 0], [0.4, 0, 0]], np.float32)
  valid = np.array([[1, 1, 1], [1, 0, 0], [1, 0, 0]], bool)
  csr = graph_search.Csr.from_graph(
      graph_lib.from_neighbors(idx, score, valid, min_cost=0.0))
  np.testing.assert_array_equal(csr.indptr, [0, 2, 3, 4])
  np.testing.assert_array_equal(csr.indices, [1, 2, 0, 0])
  np.testing.assert_allclose(csr.cost, [0.3, 0.9, 0.5, 0.4], rtol=1e-6)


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


def geometric_graph(n=120, k=8, stretch=(1.0, 1.0), seed=0):
  """k-nearest-neighbour graph of uniform points in the unit square, edge
  cost = Euclidean length x a random factor in `stretch`."""
  rng = np.random.default_rng(seed)
  pos = rng.random((n, 2))
  d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
  idx = np.argsort(d, axis=1)[:, 1:k + 1].astype(np.int32)
  length = np.take_along_axis(d, idx, axis=1)
  score = (length * rng.uniform(*stretch, length.shape)).astype(np.float32)
  graph = graph_lib.from_neighbors(idx, score, np.ones_like(idx, bool),
                                   min_cost=0.0)
  return graph_search.Csr.from_graph(graph), pos


def test_consistent_scale_by_hand():
  # 0 -(1)- 1 -(2)- 2 with embeddings 0, 2, 3: ratios 1/2 and 2/1
  graph = graph_from_edges(3, [(0, 1), (1, 2)])
  csr = graph_search.Csr.from_graph(graph)
  csr = graph_search.Csr(csr.indptr, csr.indices,
                         np.array([1.0, 1.0, 2.0, 2.0]))
  emb = np.array([[0.0], [2.0], [3.0]])
  assert graph_search.consistent_scale(csr, emb) == pytest.approx(0.5)
  with pytest.raises(ValueError, match="emb"):
    graph_search.consistent_scale(csr, emb[:2])


def test_region_heuristic_is_zero_on_the_region_and_keeps_order():
  emb = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [0.5, 0.0]])
  region = np.array([True, False, False, True])
  h = graph_search.region_heuristic(emb, 0, region, scale=2.0)
  np.testing.assert_allclose(h, [0.0, 1.0, 5.0, 0.0])


def test_consistent_scale_makes_astar_optimal_with_fewer_expansions():
  csr, pos = geometric_graph(stretch=(1.0, 3.0))
  emb = pos @ np.array([[1.5, 0.2], [-0.3, 0.8]])  # a distorted map
  scale = graph_search.consistent_scale(csr, emb)
  expanded = {"astar": 0, "dijkstra": 0}
  for start, goal in [(0, 50), (3, 77), (10, 119), (42, 7)]:
    region = np.linalg.norm(pos - pos[goal], axis=1) < 0.05
    h = graph_search.region_heuristic(emb, goal, region, scale)
    best = graph_search.astar(csr, start, region)
    res = graph_search.astar(csr, start, region, h)
    assert res.cost == pytest.approx(best.cost)
    expanded["astar"] += res.expanded
    expanded["dijkstra"] += best.expanded
  assert expanded["astar"] < expanded["dijkstra"]


def test_calibrate_scale_keeps_paths_within_tolerance():
  csr, pos = geometric_graph(stretch=(1.0, 3.0), seed=1)
  pairs = np.array([(0, 60), (5, 90), (17, 33), (80, 2), (44, 111)])
  regions = [np.linalg.norm(pos - pos[g], axis=1) < 0.05 for _, g in pairs]
  scale, tried = planning_cost.calibrate_scale(csr, pos, pairs, regions,
                                               tolerance=0.02)
  assert tried[0]["scale"] == pytest.approx(
      graph_search.consistent_scale(csr, pos))
  assert tried[0]["path_cost_ratio"] == pytest.approx(1.0)
  feasible = [t["scale"] for t in tried if t["path_cost_ratio"] <= 1.02]
  assert scale == max(feasible) and scale > tried[0]["scale"]
  chosen = next(t for t in tried if t["scale"] == scale)
  assert chosen["expanded_per_query"] < tried[0]["expanded_per_query"]
  assert any(t["path_cost_ratio"] > 1.02 for t in tried)


def test_greedy_descent_follows_the_heuristic():
  csr = graph_search.Csr.from_graph(graph_from_edges(8, BRANCH))
  h = np.array([3, 2, 1, 0, 9, 9, 9, 9], float)
  res = graph_search.greedy_descent(csr, 0, 3, h, horizon=10)
  assert res.path == [0, 1, 2, 3] and res.expanded == 3
  trap = np.array([3, 9, 9, 0, 9, 1, 0.5, 0.2], float)  # lures into 5-6-7
  res = graph_search.greedy_descent(csr, 0, 3, trap, horizon=5)
  assert res.cost == np.inf and 3 not in res.path
  # Callables: h asked only of out-neighbours, arrival only of visited nodes.
  asked, visited = [], []
  res = graph_search.greedy_descent(
      csr, 0, lambda node: visited.append(node) or node == 3,
      lambda nodes: asked.append(nodes.tolist()) or h[nodes], horizon=10)
  assert res.path == [0, 1, 2, 3] and res.expanded == 3
  assert asked == [[1, 5], [0, 2], [1, 3]] and set(visited) == {0, 1, 2, 3}


def test_planning_cost_walks_agree():
  """host_walk (numpy, via greedy_descent) and single_walk (jitted) stop at
  the same node after the same number of steps."""
  n = 30
  rng = np.random.default_rng(0)
  pos = rng.uniform(0.0, 1.0, (n, 2)).astype(np.float32)
  dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
  np.fill_diagonal(dist, np.inf)
  edges = {(int(a), int(b)) for a in range(n)
           for b in np.argsort(dist[a])[:3]}
  graph = graph_from_edges(n, sorted(edges), k=12)
  csr = graph_search.Csr.from_graph(graph)
  emb = (pos + rng.normal(scale=0.05, size=pos.shape)).astype(np.float32)
  for start, goal in rng.integers(0, n, (20, 2)):
    host = planning_cost.host_walk(csr, emb, pos, start, goal, 0.1, 15)
    node, steps = planning_cost.single_walk(
        graph, jnp.asarray(emb), jnp.asarray(pos), jnp.int32(start),
        jnp.int32(goal), 0.1, 15)
    assert host == (int(node), int(steps))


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


def test_older_planning_cost_rows_get_the_full_search_name():
  rows = [{"method": "dijkstra", "nodes": 10}, {"method": "astar_phi"}]
  renamed = planning_cost.renamed_rows(rows)
  assert [r["method"] for r in renamed] == ["sptm_full", "astar_phi"]
  assert renamed[0]["nodes"] == 10 and rows[0]["method"] == "dijkstra"
