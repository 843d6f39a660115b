"""The planners of p2v_jax/planners.py on hand-built graphs of 6-12 nodes,
each checked against `planning.greedy_walks`, scipy or a brute force
written out in Python."""

import itertools

import jax.numpy as jnp
import numpy as np
import pytest

from p2v_jax import heads
from p2v_jax import planners
from p2v_jax import planning
from p2v_jax.graph import Graph

L2 = heads.get("l2")
MRN = heads.get("mrn")
IQE = heads.get("iqe")


def graph_from_slots(idx, mask, cost):
  """A Graph from host [N, K] arrays; invalid slots point at their own node
  with an infinite cost."""
  idx, mask = np.asarray(idx), np.asarray(mask, bool)
  own = np.repeat(np.arange(len(idx))[:, None], idx.shape[1], 1)
  return Graph(idx=jnp.asarray(np.where(mask, idx, own), jnp.int32),
               cost=jnp.asarray(np.where(mask, cost, np.inf), jnp.float32),
               mask=jnp.asarray(mask))


def random_graph(n, k, seed, valid=0.8):
  rng = np.random.default_rng(seed)
  idx = rng.integers(0, n, (n, k))
  mask = (rng.random((n, k)) < valid) & (idx != np.arange(n)[:, None])
  return graph_from_slots(idx, mask, rng.uniform(0.1, 1.0, (n, k)))


def undirected_graph(n, edges, cost=0.1):
  """Both directions of every edge, a constant cost, slots in edge order."""
  nbrs = [[] for _ in range(n)]
  for a, b in edges:
    nbrs[a].append(b)
    nbrs[b].append(a)
  k = max(len(row) for row in nbrs)
  idx = np.zeros((n, k), int)
  mask = np.zeros((n, k), bool)
  for i, row in enumerate(nbrs):
    idx[i, :len(row)] = row
    mask[i, :len(row)] = True
  return graph_from_slots(idx, mask, np.full((n, k), cost))


def trap_graph():
  """A dead-end pocket: S's neighbour closest to G in embedding is D, which
  a wall cuts off from G; the way round is S-A-M-B-G. Embeddings are the
  2-D positions, edge costs 0.1 (a hop charge)."""
  names = "SDAMBG"
  pos = np.array([[0, 0], [1, 0], [0.8, 1.3], [1.6, 1.0], [2.5, 1.0], [3, 0]],
                 np.float32)
  edges = [(0, 1), (0, 2), (2, 3), (3, 4), (4, 5)]
  return undirected_graph(6, edges), pos, names


def edge_sets(graph):
  idx, mask = np.asarray(graph.idx), np.asarray(graph.mask)
  return [set(idx[i][mask[i]].tolist()) for i in range(len(idx))]


def assert_follows_edges(walks, graph):
  out = edge_sets(graph)
  for walk in walks:
    for a, b in itertools.pairwise(walk):
      assert a == b or b in out[a], (walk, a, b)


def assert_stays_at_goal(walks, goals):
  for walk, goal in zip(walks, goals):
    hits = np.flatnonzero(walk == goal)
    if hits.size:
      assert np.all(walk[hits[0]:] == goal), (walk, goal)


def test_greedy_matches_planning_greedy_walks():
  graph = random_graph(12, 3, seed=0)
  rng = np.random.default_rng(1)
  emb = rng.normal(size=(12, 4)).astype(np.float32)
  starts = np.concatenate([np.arange(12), np.arange(12)]).astype(np.int32)
  goals = np.concatenate([rng.integers(0, 12, 12), np.arange(12)]
                         ).astype(np.int32)
  ref = np.asarray(planning.greedy_walks(
      graph, jnp.asarray(emb), jnp.asarray(starts), jnp.asarray(goals),
      goal_cost=planning.embedding_cost, horizon=8))
  # goal as an embedding (no goal node, so no stop): the same walks exactly
  as_emb = planners.plan_walks("greedy", graph, emb, starts, None,
                               distance=L2, horizon=8, goal_emb=emb[goals])
  np.testing.assert_array_equal(as_emb, ref)
  # goal as a node: the same walks up to the first arrival, then a stay
  walks = planners.plan_walks("greedy", graph, emb, starts, goals,
                              distance=L2, horizon=8)
  arrived = np.maximum.accumulate(ref == goals[:, None], axis=1)
  np.testing.assert_array_equal(walks, np.where(arrived, goals[:, None], ref))
  # the stay matters here: some reference walks leave their goal
  assert np.any(arrived & (ref != goals[:, None]))


def brute_force_paths(graph, start, depth):
  """Every path of 1..depth hops along valid edges: (first hop, end, cost)."""
  idx, mask = np.asarray(graph.idx), np.asarray(graph.mask)
  cost = np.asarray(graph.cost, np.float64)
  paths, frontier = [], [(None, start, 0.0)]
  for _ in range(depth):
    longer = []
    for first, end, total in frontier:
      for slot in range(idx.shape[1]):
        if mask[end, slot]:
          nxt = int(idx[end, slot])
          longer.append((nxt if first is None else first, nxt,
                         total + cost[end, slot]))
    paths += longer
    frontier = longer
  return paths


@pytest.mark.parametrize("depth", [2, 3])
def test_lookahead_first_hop_matches_brute_force(depth):
  graph = random_graph(10, 3, seed=2)
  emb = np.random.default_rng(3).normal(size=(10, 3)).astype(np.float32)
  starts = np.repeat(np.arange(10), 3).astype(np.int32)
  goals = np.tile([0, 4, 9], 10).astype(np.int32)
  walks = planners.plan_walks("lookahead", graph, emb, starts, goals,
                              distance=L2, horizon=1, lookahead=depth)
  assert walks.shape == (30, 2)
  for (start, goal), hop in zip(zip(starts, goals), walks[:, 1]):
    if start == goal:
      assert hop == start
      continue
    paths = brute_force_paths(graph, start, depth)
    if not paths:
      assert hop == start
      continue
    value = {}
    for first, end, total in paths:
      v = total + np.linalg.norm(emb[end] - emb[goal])
      value[first] = min(value.get(first, np.inf), v)
    # the chosen first hop starts a best path (robust to exact ties)
    assert hop in value, (start, goal, hop)
    np.testing.assert_allclose(value[hop], min(value.values()), rtol=1e-5)


def floyd_warshall(idx, cost):
  """Least summed cost between all pairs: [N, N]; a pair joined by several
  slots keeps the cheapest (scipy's csr_matrix would sum them)."""
  n = len(idx)
  best = np.full((n, n), np.inf)
  for a in range(n):
    for slot in range(idx.shape[1]):
      best[a, idx[a, slot]] = min(best[a, idx[a, slot]], cost[a, slot])
  np.fill_diagonal(best, 0.0)
  for via in range(n):
    best = np.minimum(best, best[:, via:via + 1] + best[via:via + 1])
  return best


def test_astar_cost_matches_dijkstra_with_zero_heuristic():
  graph = random_graph(12, 3, seed=4)
  emb = np.zeros((12, 2), np.float32)  # h = 0: A* is Dijkstra
  starts, goals = (a.ravel().astype(np.int32)
                   for a in np.meshgrid(np.arange(12), np.arange(12)))
  walks = planners.plan_walks("astar", graph, emb, starts, goals,
                              distance=L2, horizon=11)
  assert_follows_edges(walks, graph)
  idx, cost = np.asarray(graph.idx), np.asarray(graph.cost, np.float64)
  best = floyd_warshall(idx, cost)
  assert np.isfinite(best[starts, goals]).mean() > 0.5
  for walk, start, goal in zip(walks, starts, goals):
    if np.isinf(best[start, goal]):
      assert np.all(walk == start)
      continue
    hops = np.flatnonzero(walk == goal)[0]
    total = sum(cost[a][idx[a] == b].min()
                for a, b in itertools.pairwise(walk[:hops + 1]))
    np.testing.assert_allclose(total, best[start, goal], rtol=1e-6)
  assert_stays_at_goal(walks, goals)


def test_astar_line_graph_truncates_and_pads():
  graph = undirected_graph(8, [(i, i + 1) for i in range(7)], cost=1.0)
  emb = np.arange(8, dtype=np.float32)[:, None]
  walks = planners.plan_walks("astar", graph, emb, [0, 0, 5], [7, 7, 5],
                              distance=L2, horizon=10)
  np.testing.assert_array_equal(walks[0], [0, 1, 2, 3, 4, 5, 6, 7, 7, 7, 7])
  np.testing.assert_array_equal(walks[2], np.full(11, 5))
  short = planners.plan_walks("astar", graph, emb, [0], [7], distance=L2,
                              horizon=3)
  np.testing.assert_array_equal(short, [[0, 1, 2, 3]])
  # a goal embedding that is no node: A* aims at the nearest node, 6
  near = planners.plan_walks("astar", graph, emb, [2], None, distance=L2,
                             horizon=5, goal_emb=np.array([[6.2]]))
  np.testing.assert_array_equal(near, [[2, 3, 4, 5, 6, 6]])


def test_subgoal_choice_matches_brute_force():
  rng = np.random.default_rng(5)
  node_emb = jnp.asarray(rng.normal(size=(9, 8)), jnp.float32)
  for trial in range(3):
    x_emb, goal_emb = (jnp.asarray(v, jnp.float32)
                       for v in rng.normal(size=(2, 8)))
    exclude = np.arange(9) == trial
    chosen = planners.subgoal_choice(x_emb, goal_emb, node_emb, MRN,
                                     jnp.asarray(exclude))
    split = [np.inf if exclude[w] else
             max(float(MRN(x_emb, node_emb[w])),
                 float(MRN(node_emb[w], goal_emb))) for w in range(9)]
    assert int(chosen) == int(np.argmin(split))
  with pytest.raises(ValueError, match="subgoal_choice"):
    planners.subgoal_choice(node_emb, goal_emb, node_emb, MRN,
                            jnp.asarray(exclude))


def test_dead_end_trap():
  graph, pos, names = trap_graph()
  start, goal = [0], [5]
  path = {}
  for planner in planners.PLANNERS:
    walk = planners.plan_walks(planner, graph, pos, start, goal, distance=L2,
                               horizon=8, lookahead=2)[0]
    path[planner] = "".join(names[i] for i in walk)
  assert path["greedy"] == "SDSDSDSDS"  # caught in the pocket
  assert path["lookahead"] == "SAMBGGGGG"
  assert path["subgoal"] == "SAMBGGGGG"
  assert path["astar"] == "SAMBGGGGG"
  # one hop of lookahead is greedy on path value: it is caught too
  one = planners.plan_walks("lookahead", graph, pos, start, goal,
                            distance=L2, horizon=8, lookahead=1)[0]
  assert 5 not in one


@pytest.mark.parametrize("head", ["mrn", "iqe"])
def test_asymmetric_heads_follow_edges(head):
  graph = random_graph(12, 4, seed=6)
  rng = np.random.default_rng(7)
  emb = rng.normal(size=(12, 8)).astype(np.float32)
  starts = rng.integers(0, 12, 10).astype(np.int32)
  goals = rng.integers(0, 12, 10).astype(np.int32)
  goals[:3] = starts[:3]
  distance = heads.get(head)
  assert float(distance(jnp.asarray(emb[0]), jnp.asarray(emb[1]))) != float(
      distance(jnp.asarray(emb[1]), jnp.asarray(emb[0])))
  for planner in planners.PLANNERS:
    walks = planners.plan_walks(planner, graph, emb, starts, goals,
                                distance=distance, horizon=6)
    assert walks.shape == (10, 7) and walks.dtype == np.int32
    np.testing.assert_array_equal(walks[:, 0], starts)
    assert walks.min() >= 0 and walks.max() < 12
    assert_follows_edges(walks, graph)
    assert_stays_at_goal(walks, goals)
    assert np.all(walks[:3] == starts[:3, None])  # start == goal: stay
    free = planners.plan_walks(planner, graph, emb, starts, None,
                               distance=distance, horizon=6,
                               goal_emb=emb[goals] + 0.1)
    assert free.shape == (10, 7)
    assert_follows_edges(free, graph)


def test_bad_arguments_raise():
  graph, pos, _ = trap_graph()
  with pytest.raises(ValueError, match="planner must be one of"):
    planners.plan_walks("dijkstra", graph, pos, [0], [5], distance=L2,
                        horizon=3)
  with pytest.raises(ValueError, match="node_emb"):
    planners.plan_walks("greedy", graph, pos[:4], [0], [5], distance=L2,
                        horizon=3)
  with pytest.raises(ValueError, match="goals"):
    planners.plan_walks("greedy", graph, pos, [0, 1], [5], distance=L2,
                        horizon=3)
  with pytest.raises(ValueError, match="goals"):
    planners.plan_walks("greedy", graph, pos, [0], [6], distance=L2,
                        horizon=3)
  with pytest.raises(ValueError, match="goal_emb"):
    planners.plan_walks("subgoal", graph, pos, [0], None, distance=L2,
                        horizon=3, goal_emb=pos[:2])
  with pytest.raises(ValueError, match="lookahead=17"):
    planners.plan_walks("lookahead", graph, pos, [0], [5], distance=L2,
                        horizon=3, lookahead=17)  # 2**17 paths
  with pytest.raises(ValueError, match="lookahead"):
    planners.plan_walks("lookahead", graph, pos, [0], [5], distance=L2,
                        horizon=3, lookahead=0)


@pytest.mark.parametrize("planner, walk_fn", [
    ("greedy", planners.greedy_walks),
    ("lookahead", planners.lookahead_walks),
    ("subgoal", planners.subgoal_walks)])
def test_second_call_compiles_nothing(compile_log, planner, walk_fn):
  graph, pos, _ = trap_graph()
  rng = np.random.default_rng(8)
  starts, goals = rng.integers(0, 6, (2, 5)).astype(np.int32)
  with compile_log() as names:
    planners.plan_walks(planner, graph, pos, starts, goals, distance=L2,
                        horizon=5)
  assert f"jit({walk_fn.__name__})" in names
  size = walk_fn._cache_size()
  pos2 = pos + rng.normal(size=pos.shape).astype(np.float32)
  graph2 = graph.replace(cost=graph.cost * 2)
  starts2, goals2 = rng.integers(0, 6, (2, 5)).astype(np.int32)
  with compile_log() as names:
    planners.plan_walks(planner, graph2, pos2, starts2, goals2, distance=L2,
                        horizon=5)
  assert names == []
  assert walk_fn._cache_size() == size


@pytest.mark.parametrize("head", ["l2", "mrn", "iqe"])
def test_subgoal_walks_read_the_node_cost_table(head):
  """Walks that read d(node, w) from `node_cost_table` are the walks that
  read the head; the table is the head on every pair."""
  graph = random_graph(40, 4, seed=9)
  rng = np.random.default_rng(10)
  emb = jnp.asarray(rng.normal(size=(40, 16)), jnp.float32)
  starts = jnp.asarray(rng.integers(0, 40, 12), jnp.int32)
  goals = jnp.asarray(rng.integers(0, 40, 12), jnp.int32)
  distance = heads.get(head)
  table = planners.node_cost_table(emb, distance, rows_per_block=7)
  brute = np.array([[float(distance(emb[v], emb[w])) for w in range(40)]
                    for v in range(40)])
  np.testing.assert_allclose(np.asarray(table), brute, rtol=1e-5, atol=1e-6)
  args = (graph, emb, starts, goals, emb[goals])
  by_head = planners.subgoal_walks(*args, distance=distance, horizon=8)
  by_table = planners.subgoal_walks(*args, distance=distance, horizon=8,
                                    node_costs=table)
  np.testing.assert_array_equal(np.asarray(by_table), np.asarray(by_head))
  # plan_walks makes the table itself here (12 walks x 8 steps >= 40 nodes)
  np.testing.assert_array_equal(
      planners.plan_walks("subgoal", graph, emb, starts, goals,
                          distance=distance, horizon=8), np.asarray(by_head))
  with pytest.raises(ValueError, match="node_cost_table"):
    planners.node_cost_table(emb[0], distance)


def test_subgoal_walks_make_the_table_only_where_it_pays(monkeypatch):
  """plan_walks builds the node table only for N <= the cap and P x horizon
  >= N; the walks are the same either way."""
  graph = random_graph(40, 4, seed=11)
  emb = np.random.default_rng(12).normal(size=(40, 8)).astype(np.float32)
  built = []
  real = planners.node_cost_table
  monkeypatch.setattr(planners, "node_cost_table",
                      lambda *a, **k: built.append(1) or real(*a, **k))
  walk = lambda p, horizon: planners.plan_walks(
      "subgoal", graph, emb, np.arange(p), np.arange(p)[::-1].copy(),
      distance=L2, horizon=horizon)
  few = walk(4, 5)  # 20 steps < 40 nodes: no table
  assert not built
  many = walk(4, 10)  # 40 steps: the table
  assert len(built) == 1
  np.testing.assert_array_equal(many[:, :6], few)
  monkeypatch.setattr(planners, "NODE_COST_TABLE_MAX_NODES", 39)
  np.testing.assert_array_equal(walk(4, 10), many)  # past the cap: the head
  assert len(built) == 1
