"""Tests of neighbour selection / search and of the graph helpers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from p2v_jax import candidates
from p2v_jax import graph as graph_lib
from p2v_jax import local_metric as lm
from p2v_jax import neighbors
from p2v_jax import nets

TOL = 1e-5


def check_row(q, idx, score, valid, brute, forced, k, radius, tol=0.0):
  """One row of neighbour output against brute-force scores [N] of row q.

  Allows ties within `tol` between kept and dropped candidates.
  """
  idx, score, valid = map(np.asarray, (idx, score, valid))
  forced = {int(f) for f in forced if f >= 0}
  kept = [int(j) for j in idx[valid]]
  assert len(kept) == len(set(kept)), "a neighbour appears twice"
  assert q not in kept, "self pair kept"
  assert forced <= set(kept), "a forced neighbour was dropped"
  # Invalid slots point at the row's own node with an infinite score.
  assert np.all(idx[~valid] == q)
  assert np.all(np.isinf(score[~valid]))
  np.testing.assert_allclose(score[valid], brute[idx[valid]], atol=max(tol,
                                                                      1e-7))
  chosen = [j for j in kept if j not in forced]
  budget = k - len(forced)
  assert len(chosen) <= budget
  assert all(brute[j] <= radius + tol for j in chosen)
  others = np.array([j for j in range(len(brute))
                     if j != q and j not in forced and j not in chosen], int)
  if chosen:
    # Nothing left out is clearly closer than the farthest one kept.
    assert np.all(brute[others] >= max(brute[j] for j in chosen) - tol)
  if len(chosen) < budget:
    # Fewer than K kept: everything left out is outside the radius.
    assert np.all(brute[others] > radius - tol)
  # The non-forced neighbours come sorted by score after the forced ones.
  non_forced_slots = [s for s in range(len(idx))
                      if valid[s] and int(idx[s]) not in forced]
  assert all(s >= len(forced) for s in non_forced_slots)
  ordered = brute[idx[non_forced_slots]]
  assert np.all(np.diff(ordered) >= -tol)


# select_neighbors.


@pytest.mark.parametrize("radius", [0.3, 0.6, np.inf])
def test_select_neighbors_against_brute_force(radius):
  rng = np.random.default_rng(0)
  c, n, k = 7, 20, 5
  scores = rng.uniform(0.0, 1.0, (c, n)).astype(np.float32)
  query = rng.choice(n, c, replace=False).astype(np.int32)
  forced = np.full((c, 2), -1, np.int32)
  for row, q in enumerate(query):
    # Trajectory-like neighbours q - 1, q + 1 (never the node itself),
    # some dropped, and forced nodes often have scores above the radius.
    if row % 3 != 0 and q > 0:
      forced[row, 0] = q - 1
    if row % 2 == 0 and q + 1 < n:
      forced[row, 1] = q + 1
    scores[row, forced[row][forced[row] >= 0]] = 0.9
  idx, score, valid = neighbors.select_neighbors(
      jnp.asarray(scores), jnp.asarray(query), jnp.asarray(forced), k, radius)
  assert idx.shape == score.shape == valid.shape == (c, k)
  assert idx.dtype == jnp.int32 and valid.dtype == jnp.bool_
  for row, q in enumerate(query):
    brute = scores[row].copy()
    check_row(int(q), idx[row], score[row], valid[row], brute, forced[row], k,
              radius)
    # No ties in uniform scores: the kept set is exactly the brute force one.
    fset = {int(f) for f in forced[row] if f >= 0}
    order = [j for j in np.argsort(brute) if j != q and j not in fset]
    expected = fset | {int(j) for j in order[:k - len(fset)]
                       if brute[j] <= radius}
    assert set(np.asarray(idx[row])[np.asarray(valid[row])].tolist()) == (
        expected)
  if np.isinf(radius):
    assert bool(jnp.all(valid))


def test_select_neighbors_rejects_bad_ranks():
  with pytest.raises(ValueError, match="ranks"):
    neighbors.select_neighbors(jnp.zeros((2, 4)), jnp.zeros((2,), jnp.int32),
                               jnp.zeros((2,), jnp.int32), 2, 1.0)


# search_neighbors with a real metric.


def random_metric(obs, seed=0):
  mean = obs.mean(0, keepdims=True)
  std = obs.std(0, keepdims=True)
  net, params = nets.init_network(
      lambda rngs: nets.StatePairMetric(obs.shape[1], mean, std, embed=16,
                                        hidden=(16, 16), rngs=rngs), seed)
  return lm.LocalMetric(net), params


def brute_scores(metric, params, obs):
  n = len(obs)
  a = np.repeat(np.arange(n), n)
  b = np.tile(np.arange(n), n)
  fn = jax.jit(metric.scores)
  return np.asarray(fn(params, obs[a], obs[b])).reshape(n, n)


@pytest.fixture(scope="module")
def search_setup():
  rng = np.random.default_rng(0)
  n = 300
  obs = rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32)
  metric, params = random_metric(obs)
  brute = brute_scores(metric, params, obs)
  # 12 trajectories of 25 frames: prev / next are forced.
  traj = np.repeat(np.arange(12), 25)
  nxt = np.where(np.r_[traj[1:] == traj[:-1], False], np.arange(1, n + 1), -1)
  prv = np.where(np.r_[False, traj[1:] == traj[:-1]], np.arange(-1, n - 1),
                 -1)
  forced = neighbors.trajectory_neighbors(prv, nxt)
  off_diag = brute[~np.eye(n, dtype=bool)]
  # A radius that some rows fill and others do not.
  radius = float(np.quantile(off_diag, 0.01))
  return dict(obs=obs, metric=metric, params=params, brute=brute,
              forced=forced, radius=radius)


def test_trajectory_neighbors():
  forced = neighbors.trajectory_neighbors(np.array([-1, 0, -1]),
                                          np.array([1, -1, -1]))
  np.testing.assert_array_equal(forced, [[-1, 1], [0, -1], [-1, -1]])
  assert forced.dtype == np.int32


def test_search_neighbors_against_brute_force(search_setup, compile_log):
  s = search_setup
  n, k = len(s["obs"]), 8
  kwargs = dict(num_neighbors=k, radius=s["radius"], chunk_size=64,
                key_block=128)  # neither divides 300
  out = neighbors.search_neighbors(s["metric"], s["params"], s["obs"],
                                   s["forced"], **kwargs)
  assert out["idx"].shape == out["score"].shape == out["valid"].shape == (
      n, k)
  counts = out["valid"].sum(1)
  assert counts.min() < k and counts.max() == k  # the radius matters
  for q in range(n):
    check_row(q, out["idx"][q], out["score"][q], out["valid"][q],
              s["brute"][q], s["forced"][q], k, s["radius"], tol=TOL)
  # Same-shaped inputs (new values) do not compile anything again.
  obs2 = s["obs"][::-1].copy()
  params2 = jax.tree_util.tree_map(lambda x: x * 1.01, s["params"])
  with compile_log() as names:
    out2 = neighbors.search_neighbors(s["metric"], params2, obs2,
                                      s["forced"], **kwargs)
  assert names == []
  brute2 = brute_scores(s["metric"], params2, obs2)
  for q in range(0, n, 7):
    check_row(q, out2["idx"][q], out2["score"][q], out2["valid"][q],
              brute2[q], s["forced"][q], k, s["radius"], tol=TOL)


def test_search_neighbors_caps_k_at_n_minus_one():
  obs = np.random.default_rng(1).normal(size=(5, 2)).astype(np.float32)
  metric, params = random_metric(obs)
  forced = np.full((5, 2), -1, np.int32)
  out = neighbors.search_neighbors(metric, params, obs, forced,
                                   num_neighbors=10, radius=np.inf,
                                   chunk_size=4, key_block=8)
  assert out["idx"].shape == (5, 4)
  assert out["valid"].all()
  for q in range(5):
    assert sorted(out["idx"][q].tolist()) == [j for j in range(5) if j != q]


# Graph helpers on a hand-made graph.
#
#   trajectory 0: 0 <-> 1 <-> 2     trajectory 1: 3 -> 4     trajectory 2: 5
#   plus 2 -> 3 across trajectories; node 5 has no edge.


def hand_graph():
  idx = np.array([[1, 0], [0, 2], [1, 3], [4, 3], [4, 4], [5, 5]], np.int32)
  score = np.array([[0.01, np.inf], [0.2, 0.3], [0.4, 1.5], [0.7, np.inf],
                    [np.inf, np.inf], [np.inf, np.inf]], np.float32)
  valid = np.array([[1, 0], [1, 1], [1, 1], [1, 0], [0, 0], [0, 0]], bool)
  traj_id = np.array([0, 0, 0, 1, 1, 2])
  return graph_lib.from_neighbors(idx, score, valid, min_cost=0.05), traj_id


def test_from_neighbors():
  graph, _ = hand_graph()
  assert graph.num_nodes == 6
  assert graph.idx.dtype == jnp.int32 and graph.mask.dtype == jnp.bool_
  cost = np.asarray(graph.cost)
  np.testing.assert_allclose(cost[0], [0.05, np.inf])  # floored at min_cost
  np.testing.assert_allclose(cost[2], [0.4, 1.5])
  assert np.all(np.isinf(cost[~np.asarray(graph.mask)]))
  src, dst, c = graph_lib.edge_list(graph)
  assert sorted(zip(src.tolist(), dst.tolist())) == [
      (0, 1), (1, 0), (1, 2), (2, 1), (2, 3), (3, 4)]
  assert np.all(np.isfinite(c))


def test_graph_is_a_pytree():
  graph, _ = hand_graph()
  leaves = jax.tree_util.tree_leaves(graph)
  assert len(leaves) == 3
  doubled = jax.tree_util.tree_map(lambda x: x, graph)
  np.testing.assert_array_equal(doubled.idx, graph.idx)


def test_summary():
  graph, traj_id = hand_graph()
  info = graph_lib.summary(graph, traj_id)
  assert info["nodes"] == 6
  assert info["edges"] == 6
  assert info["components"] == 2  # {0..4}, {5}
  assert info["strong_components"] == 4  # {0,1,2}, {3}, {4}, {5}
  assert info["largest_strong_component_fraction"] == pytest.approx(0.5)
  assert info["out_of_traj_edges"] == 1
  assert info["mean_degree"] == pytest.approx(1.0)
  assert info["max_degree_fraction"] == pytest.approx(2 / 6)


def test_hop_distances():
  graph, _ = hand_graph()
  hops = graph_lib.hop_distances(graph, np.array([0, 3, 5]))
  inf = np.inf
  np.testing.assert_array_equal(hops, [[0, 1, 2, 3, 4, inf],
                                       [inf, inf, inf, 0, 1, inf],
                                       [inf, inf, inf, inf, inf, 0]])


def test_dijkstra_costs_and_weights():
  graph, _ = hand_graph()
  costs = graph_lib.dijkstra_costs(graph, np.array([0]))
  np.testing.assert_allclose(
      costs[0], [0, 0.05, 0.35, 1.85, 2.55, np.inf], rtol=1e-6)
  with pytest.raises(ValueError, match="weights"):
    graph_lib.to_csr(graph, "meters")


# rerank and edge_recall against plain-Python references.


def reference_rerank(cand, scores, forced, k, radius):
  """rerank's contract, one row at a time in plain Python."""
  n = len(cand)
  idx = np.repeat(np.arange(n, dtype=np.int32)[:, None], k, 1)
  score = np.full((n, k), np.inf, np.float32)
  valid = np.zeros((n, k), bool)
  for i in range(n):
    row = list(zip(cand[i].tolist(), np.float32(scores[i]).tolist()))
    last_score = dict(row)  # a node listed twice: its last listing's score
    keep = [j for j in forced[i].tolist() if j >= 0][:k]
    inside = sorted((s, pos, j) for pos, (j, s) in enumerate(row)
                    if s <= radius)  # by score, ties in candidate order
    for _, _, j in inside:
      if len(keep) == k:
        break
      if j not in keep:
        keep.append(j)
    for slot, j in enumerate(keep):
      idx[i, slot] = j
      score[i, slot] = last_score.get(j, radius)
      valid[i, slot] = True
  return idx, score, valid


def random_rerank_inputs(rng, n, m, f, nodes):
  """Candidates drawn from `nodes` values (repeats when nodes is small),
  scores on a coarse grid (ties) with some NaN, forced nodes some of which
  are not candidates, some -1 (also between valid ones) and some repeated."""
  cand = rng.integers(0, nodes, (n, m)).astype(np.int32)
  scores = (rng.integers(0, 25, (n, m)) / 10).astype(np.float32)
  scores[rng.random((n, m)) < 0.05] = np.nan
  forced = rng.integers(-2, nodes + 3, (n, f)).astype(np.int32)
  forced = np.where(forced < 0, -1, forced)
  from_cand = rng.random((n, f)) < 0.4
  forced = np.where(from_cand, cand[:, np.arange(f) % m], forced)
  if f > 1:
    forced[::7, 1] = forced[::7, 0]  # the same node forced twice
  return cand, scores, forced


@pytest.mark.parametrize("seed,n,m,f,nodes,k,radius", [
    (0, 200, 10, 2, 8, 4, 1.0),      # many repeats, K binds
    (1, 200, 10, 2, 1000, 16, 1.0),  # few repeats, rows short of K
    (2, 200, 12, 3, 20, 2, 1.5),     # K below the forced count
    (3, 100, 6, 2, 50, 5, np.inf),   # every finite score inside
    (4, 100, 1, 1, 3, 3, 0.5),
    (5, 50, 8, 0, 30, 4, 1.0)])      # no forced neighbours
def test_rerank_matches_reference(seed, n, m, f, nodes, k, radius):
  rng = np.random.default_rng(seed)
  cand, scores, forced = random_rerank_inputs(rng, n, m, f, nodes)
  out = neighbors.rerank(cand, scores, forced, num_neighbors=k,
                         radius=radius)
  idx, score, valid = reference_rerank(cand, scores, forced, k, radius)
  assert out["idx"].dtype == np.int32 and out["valid"].dtype == bool
  assert out["score"].dtype == np.float32
  np.testing.assert_array_equal(out["idx"], idx)
  np.testing.assert_array_equal(out["valid"], valid)
  np.testing.assert_array_equal(out["score"], score)  # NaN == NaN here


def test_rerank_matches_reference_on_distinct_candidates():
  # As the planning-cost graph builds them: distinct candidates, self
  # excluded, prev / next frame forced, many forced among the candidates.
  from p2v_jax.paper import graph_timings
  cand, scores, forced = graph_timings.synthetic_candidates(
      300, 16, 1.0, seed=0)
  out = neighbors.rerank(cand, scores, forced, num_neighbors=8, radius=1.0)
  idx, score, valid = reference_rerank(cand, scores, forced, 8, 1.0)
  np.testing.assert_array_equal(out["idx"], idx)
  np.testing.assert_array_equal(out["score"], score)
  np.testing.assert_array_equal(out["valid"], valid)
  assert 0 < valid.sum(1).min() and valid.sum(1).max() == 8


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_edge_recall_matches_sets(seed):
  rng = np.random.default_rng(seed)
  found_idx = rng.integers(0, 15, (40, 6))
  found_valid = rng.random((40, 6)) < 0.7
  exact_idx = rng.integers(0, 15, (30, 5))  # fewer rows: zip stops there
  exact_valid = rng.random((30, 5)) < 0.7
  hit = total = 0
  for fi, fv, ei, ev in zip(found_idx, found_valid, exact_idx, exact_valid):
    exact = set(ei[ev].tolist())
    total += len(exact)
    hit += len(exact & set(fi[fv].tolist()))
  assert candidates.edge_recall(found_idx, found_valid, exact_idx,
                               exact_valid) == hit / total
  assert candidates.edge_recall(found_idx, found_valid, exact_idx,
                               np.zeros_like(exact_valid)) == 0.0


def reference_symmetrize(idx, score, valid, max_degree):
  """symmetrize's contract in plain Python: the union of i->j and j->i, a
  pair's lowest score, each row's lowest scores first (ties by node)."""
  best = {}
  for i, j, s in zip(*np.nonzero(valid), score[valid].tolist()):
    j = int(idx[i, j])
    for edge in ((int(i), j), (j, int(i))):
      if edge not in best or s < best[edge] or np.isnan(best[edge]):
        best[edge] = s
  n = len(idx)
  out_idx = np.repeat(np.arange(n, dtype=np.int32)[:, None], max_degree, 1)
  out_score = np.full((n, max_degree), np.inf, np.float32)
  out_valid = np.zeros((n, max_degree), bool)
  for i in range(n):
    row = sorted((np.isnan(s), 0.0 if np.isnan(s) else s, j)
                 for (a, j), s in best.items() if a == i)[:max_degree]
    for slot, (_, _, j) in enumerate(row):
      out_idx[i, slot], out_score[i, slot] = j, best[(i, j)]
      out_valid[i, slot] = True
  return out_idx, out_score, out_valid


@pytest.mark.parametrize("seed", range(6))
def test_symmetrize_matches_reference(seed):
  rng = np.random.default_rng(seed)
  n, k = int(rng.integers(1, 40)), int(rng.integers(1, 8))
  idx = rng.integers(0, n, (n, k)).astype(np.int32)  # repeats, self-loops
  score = (rng.integers(-3, 6, (n, k)) / 2).astype(np.float32)  # ties
  score[rng.random((n, k)) < 0.05] = np.nan
  score[rng.random((n, k)) < 0.05] = np.inf
  valid = rng.random((n, k)) < 0.7
  max_degree = int(rng.integers(1, 10))
  got = graph_lib.symmetrize(idx, score, valid, max_degree)
  want = reference_symmetrize(idx, score, valid, max_degree)
  for a, b in zip(got, want):
    assert a.dtype == b.dtype and a.shape == b.shape
    np.testing.assert_array_equal(a, b)


def test_stable_argsort_packs_or_falls_back():
  rng = np.random.default_rng(0)
  for top in (5, 2**40, 2**62):  # packed, packed, too wide: argsort
    key = rng.integers(0, top, 1000)
    key[::3] = key[0]  # ties
    np.testing.assert_array_equal(graph_lib._stable_argsort(key),
                                  np.argsort(key, kind="stable"))


def test_unique_edges_keeps_each_pairs_cheapest_edge():
  rng = np.random.default_rng(3)
  n = 9
  src = np.sort(rng.integers(0, n, 200))  # many duplicate (src, dst) pairs
  dst = rng.integers(0, n, 200).astype(np.int32)
  weight = rng.uniform(0.1, 2.0, 200)
  cheapest = {}
  for s, d, w in zip(src.tolist(), dst.tolist(), weight.tolist()):
    cheapest[(s, d)] = min(w, cheapest.get((s, d), np.inf))
  indptr, indices, least = graph_lib.unique_edges(src, dst, weight, n)
  got = {}
  for s in range(n):
    row = indices[indptr[s]:indptr[s + 1]]
    assert np.all(np.diff(row) > 0)  # ascending, no pair twice
    got.update({(s, int(d)): w for d, w in
                zip(row, least[indptr[s]:indptr[s + 1]])})
  assert got == cheapest
  assert indices.dtype == np.int32 and indptr[-1] == len(cheapest)
  empty = graph_lib.unique_edges(src[:0], dst[:0], weight[:0], n)
  assert empty[0].tolist() == [0] * (n + 1) and len(empty[1]) == 0
