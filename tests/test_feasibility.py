"""Ground-truth hop feasibility of greedy walks (eval/feasibility.py) and
its two results.json keys."""

import ml_collections
import numpy as np
import pytest

from experiments.configs import nav as nav_configs
from p2v_jax import graph as graph_lib
from p2v_jax import models
from p2v_jax.data.dataset import TrajectoryDataset
from p2v_jax.eval import clean_v1
from p2v_jax.eval import feasibility as fz

# One wall box centred at the origin, 0.2 wide and 0.1 tall.
WALL = np.array([[[0.0, 0.0], [0.1, 0.05]]])
AGENT_HALF = 0.04


def straight_line(n, start, step):
  """float [n, 2]: positions start + k * step, k < n (one trajectory)."""
  return np.asarray(start) + np.arange(n)[:, None] * np.asarray(step)


def one_trajectory_next(n):
  nxt = np.arange(1, n + 1)
  nxt[-1] = -1
  return nxt


def nav_rule(pos):
  """The navigation rule with WALL over pos taken as one trajectory."""
  return fz.navigation_rule(pos, one_trajectory_next(len(pos)), WALL,
                            AGENT_HALF)


def test_segments_cross_boxes_by_hand():
  a = np.array([[-0.2, 0.0], [-0.2, 0.2], [-0.2, 0.0], [0.1, 0.05],
                [0.0, 0.0], [0.0, -0.2]])
  b = np.array([[0.2, 0.0], [0.2, 0.2], [-0.15, 0.0], [0.2, 0.2],
                [0.0, 0.0], [0.0, 0.2]])
  # through, above, short of it, from a corner outwards, a point inside,
  # vertically through (no x motion)
  np.testing.assert_array_equal(fz.segments_cross_boxes(a, b, WALL),
                                [True, False, False, False, True, True])
  assert not fz.segments_cross_boxes(a, b, np.zeros((0, 2, 2))).any()


def test_navigation_hop_through_a_wall_is_infeasible():
  # steps of 0.15 make a 0.2 hop short enough: only the wall can refuse it
  far_below = straight_line(4, (-0.25, -0.2), (0.15, 0.0))
  across = np.array([[0.0, -0.1], [0.0, 0.1]])  # free, the wall between
  beside = np.array([[0.2, -0.1], [0.2, 0.1]])  # free, clear of the wall
  rule = nav_rule(np.concatenate([far_below, across, beside]))
  assert rule.max_distance >= 0.2
  np.testing.assert_array_equal(
      rule.feasible(np.array([4, 6]), np.array([5, 7])), [False, True])


def test_navigation_wall_blocks_a_corner_the_agent_cannot_cut():
  # two free positions beside the wall's bottom-right corner, 0.057 apart:
  # the segment misses the wall box itself but the agent's square would
  # overlap it on the way
  below = straight_line(10, (-0.25, -0.2), (0.03, 0.0))
  corner = np.array([[0.11, -0.1], [0.15, -0.06]])
  rule = nav_rule(np.concatenate([below, corner]))
  assert np.linalg.norm(corner[1] - corner[0]) <= rule.max_distance
  assert not fz.segments_cross_boxes(corner[:1], corner[1:], WALL)[0]
  assert not rule.feasible(np.array([10]), np.array([11]))[0]
  # the same hop moved clear of the corner is feasible
  rule = nav_rule(np.concatenate([below, corner + np.array([0.04, 0.0])]))
  assert rule.feasible(np.array([10]), np.array([11]))[0]


def test_navigation_hop_along_a_trajectory_is_feasible():
  # a trajectory sliding along the wall's bottom face, sunk 0.003 into the
  # agent's clearance as contacts allow
  along = straight_line(10, (-0.2, -0.087), (0.03, 0.0))
  rule = nav_rule(along)
  src = np.arange(9)
  assert rule.feasible(src, src + 1).all()


def test_too_long_hop_in_open_space_is_infeasible():
  line = straight_line(10, (-0.25, -0.2), (0.03, 0.0))
  rule = nav_rule(line)
  assert rule.max_distance == pytest.approx(fz.NAV_MAX_STEPS * 0.03)
  assert rule.feasible(np.array([0]), np.array([2]))[0]  # two steps
  assert not rule.feasible(np.array([0]), np.array([3]))[0]  # three


def rope_dataset():
  """Segments [N, S=4, 2] of one trajectory whose pokes each move one
  segment by 0.04 (mean displacement 0.01), in turn along +x."""
  segments = np.zeros((9, 4, 2))
  for k in range(1, 9):
    segments[k] = segments[k - 1]
    segments[k, (k - 1) % 4, 0] += 0.04
  return segments


def test_rope_one_poke_feasible_many_pokes_infeasible():
  segments = rope_dataset()
  rule = fz.rope_rule(segments, one_trajectory_next(len(segments)))
  assert rule.max_distance == pytest.approx(fz.ROPE_POKE_SLACK * 0.01)
  src = np.arange(8)
  assert rule.feasible(src, src + 1).all()
  # two pokes of different segments: mean displacement 0.02
  assert not rule.feasible(np.array([0]), np.array([2]))[0]
  assert not rule.feasible(np.array([0]), np.array([8]))[0]


def test_streetlearn_neighbour_vs_non_neighbour():
  pos = np.array([[0.0, 0.0], [0.1, 0.0], [0.24, 0.0], [0.1, 0.1]])
  rule = fz.streetlearn_rule(pos, node_spacing=0.1)
  ok = rule.feasible(np.array([0, 0, 1, 0]), np.array([1, 2, 2, 3]))
  # 1 spacing, 2.4 spacings, 1.4 spacings, 1.41 spacings (diagonal)
  np.testing.assert_array_equal(ok, [True, False, True, True])
  with pytest.raises(ValueError, match="node_spacing"):
    fz.streetlearn_rule(pos, node_spacing=0.0)


def test_summary_on_hand_made_walks():
  # nodes on a line, 1 apart; a hop is feasible when it moves at most 1
  rule = fz.HopRule(truth=np.arange(10.0)[:, None] * np.array([1.0, 0.0]),
                    max_distance=1.0)
  paths = np.array([
      [0, 1, 2, 2, 2],  # success at hop 2, then stays: 2 real hops, fine
      [0, 3, 4, 4, 4],  # success at hop 2 after a jump: 1 of 2 bad
      [5, 6, 6, 9, 8],  # fails; one jump (6 -> 9) among 3 real hops
      [7, 7, 7, 7, 7],  # starts in the goal region: no hop
      [1, 2, 3, 9, 9],  # success at hop 2; the jump after it is ignored
  ])
  feasible = fz.hop_feasibility(paths, rule)
  np.testing.assert_array_equal(feasible[2], [True, True, False, True])
  assert feasible[3].all()  # staying put is feasible
  success = np.array([True, True, False, True, True])
  hops = np.array([2, 2, -1, 0, 2])
  out = fz.summarize(paths, feasible, success, hops)
  # real hops: 2 + 2 + 3 + 0 + 2 = 9, infeasible among them: 2
  assert out["feasible_hop_fraction"] == pytest.approx(7 / 9)
  # successes with every real hop feasible: walks 0, 3 and 4
  assert out["feasible_success_rate"] == pytest.approx(3 / 5)
  none = fz.summarize(paths[3:4], feasible[3:4], success[3:4], hops[3:4])
  assert np.isnan(none["feasible_hop_fraction"])
  assert none["feasible_success_rate"] == 1.0


def nav_dataset(with_walls=True):
  """Two trajectories either side of WALL, 0.03 steps, as a dataset."""
  below = straight_line(8, (-0.2, -0.12), (0.03, 0.0))
  above = straight_line(8, (-0.2, 0.12), (0.03, 0.0))
  pos = np.concatenate([below, above]).astype(np.float32)
  meta = {"walls": WALL.tolist()} if with_walls else {}
  return TrajectoryDataset(obs=pos.copy(),
                           traj_id=np.repeat([0, 1], 8).astype(np.int32),
                           t=np.tile(np.arange(8, dtype=np.int32), 2),
                           pos=pos, meta=meta)


def test_hop_rule_follows_the_family_and_refuses_missing_ground_truth():
  config = ml_collections.ConfigDict({"family": "navigation"})
  rule = clean_v1.hop_rule(config, nav_dataset())
  assert rule.walls.shape == (1, 2, 2)
  # across the wall (node 4 below, node 12 above): too long and blocked
  assert not rule.feasible(np.array([4]), np.array([12]))[0]
  assert rule.feasible(np.array([4]), np.array([5]))[0]
  with pytest.raises(ValueError, match="walls"):
    clean_v1.hop_rule(config, nav_dataset(with_walls=False))
  with pytest.raises(ValueError, match="segments"):
    clean_v1.hop_rule(ml_collections.ConfigDict({"family": "rope"}),
                      nav_dataset())
  with pytest.raises(ValueError, match="node_spacing"):
    clean_v1.hop_rule(ml_collections.ConfigDict({"family": "streetlearn"}),
                      nav_dataset())
  with pytest.raises(ValueError, match="ogbench"):
    clean_v1.hop_rule(ml_collections.ConfigDict({"family": "ogbench"}),
                      nav_dataset())


def test_walk_feasibility_counts_a_wall_crossing_edge():
  config = ml_collections.ConfigDict({"family": "navigation"})
  ds = nav_dataset()
  pairs = np.array([[0, 3], [2, 12]])
  paths = np.array([[0, 1, 2, 3, 3],      # along the trajectory: success
                    [2, 10, 11, 12, 12]])  # through the wall: "success"
  out = clean_v1.walk_feasibility(config, ds, paths, pairs, ds.pos, 0.01)
  assert out == {"feasible_hop_fraction": pytest.approx(5 / 6),
                 "feasible_success_rate": 0.5}


def test_evaluate_run_results_carry_the_feasibility_keys(tmp_path):
  config = nav_configs.get_config("open_room_state,smoke")
  config.eval.update(episodes=8, horizon=6, cost_queries=1,
                     true_path_radius=0.0)
  ds = nav_dataset()
  # a hand-made graph: each node to its trajectory neighbours, plus one
  # edge through the wall (4 <-> 12)
  n = ds.num_frames
  nxt, prv = ds.next_index(), ds.prev_index()
  idx = np.stack([np.where(nxt >= 0, nxt, np.arange(n)),
                  np.where(prv >= 0, prv, np.arange(n)),
                  np.arange(n)], axis=1)
  idx[4, 2], idx[12, 2] = 12, 4
  mask = np.stack([nxt >= 0, prv >= 0, np.isin(np.arange(n), [4, 12])], 1)
  graph = graph_lib.from_neighbors(idx, np.ones(idx.shape), mask)
  inputs = ds.pos.astype(np.float32)
  net, params = models.build_embedding(config, inputs, seed=0)
  results = clean_v1.evaluate_run(config, ds, graph, net, params, inputs,
                                  str(tmp_path), baselines={})
  for key in ("feasible_hop_fraction", "feasible_success_rate"):
    assert isinstance(results[key], float)
  assert 0.0 <= results["feasible_success_rate"] <= results["success_rate"]
