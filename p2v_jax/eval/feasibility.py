"""Whether the hops of a greedy walk could be taken (evaluation only).

A greedy walk on the learned graph (`planning.greedy_walks`: int node
indices [E, H + 1]) counts every hop as a step, even an edge through a wall
or between two ropes no single poke connects. This module checks each hop
against ground truth, per domain (`HopRule`):

- navigation (`navigation_rule`): the hop's length (true positions, [N, 2])
  is at most NAV_MAX_STEPS x the NAV_STEP_QUANTILE quantile of the distance
  between consecutive frames of the dataset (a couple of environment steps),
  and the agent's body, an axis-aligned square of half-size `agent_half`,
  sweeps the straight segment between the two positions without entering a
  wall box. Sweeping a square along a segment overlaps a box exactly when the
  segment crosses the box grown by the square's half-size, so the segment is
  tested against walls grown by agent_half - WALL_CONTACT_TOLERANCE (contacts
  let the agent sink ~0.003 into a wall, so recorded positions sit slightly
  inside the fully grown box). The arena's border walls are not listed: the
  interior is convex, so a segment between two free points never leaves it.
- rope (`rope_rule`): the ground-truth displacement between the two ropes
  (segments [N, S, 2]: the mean distance between corresponding segments, as
  success is scored) is at most ROPE_POKE_SLACK x the ROPE_STEP_QUANTILE
  quantile of that displacement between consecutive frames (one poke).
- StreetLearn (`streetlearn_rule`): the two panoramas are true street
  neighbours, GPS distance (normalised positions [N, 2]) at most
  STREET_NEIGHBOUR_SPACINGS x meta["node_spacing"], the radius of the
  ground-truth street graph (eval.metrics.true_path_lengths as used by
  clean_v1.evaluation_pairs).

A hop that stays on its node (greedy_step's fallback when a node has no
valid edge) moves nothing: `hop_feasibility` marks it feasible and
`summarize` leaves it out of the hop count. Hops after an episode's first
success are not part of the episode (planning.score_walks ends it there) and
are left out too.

Numpy only; ground truth is read here and nowhere in training.
"""

from __future__ import annotations

import dataclasses

import numpy as np

NAV_STEP_QUANTILE = 0.99
NAV_MAX_STEPS = 2.0
# MuJoCo contacts let the agent sink up to ~0.003 into a wall
# (data_gen.navigation: CONTACT_SOLREF / CONTACT_SOLIMP).
WALL_CONTACT_TOLERANCE = 0.005
ROPE_STEP_QUANTILE = 0.99
ROPE_POKE_SLACK = 1.1
STREET_NEIGHBOUR_SPACINGS = 1.5


def truth_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
  """Ground-truth distance of matching rows: points [M, 2] -> [M], or rope
  segments [M, S, 2] -> [M] (mean over corresponding segments; the same
  measure as planning.truth_distance)."""
  d = np.linalg.norm(a - b, axis=-1)
  return d.mean(-1) if d.ndim == 2 else d


def consecutive_step_quantile(truth: np.ndarray, next_index: np.ndarray,
                              quantile: float) -> float:
  """The `quantile` of truth_distance between each frame and the next one.

  Args:
    truth: [N, 2] or [N, S, 2] ground truth of every frame.
    next_index: int [N] next frame of the same trajectory, -1 at the end
      (TrajectoryDataset.next_index).
  """
  has = next_index >= 0
  if not has.any():
    raise ValueError("the dataset has no consecutive frames to measure a "
                     "step on")
  step = truth_distance(truth[has], truth[next_index[has]])
  return float(np.quantile(step, quantile))


def segments_cross_boxes(a: np.ndarray, b: np.ndarray,
                         walls: np.ndarray) -> np.ndarray:
  """Whether each segment a -> b passes through the interior of any box.

  Slab method: the segment's parameter interval inside every axis' open
  slab, intersected over the axes and with [0, 1]; a non-empty interval is a
  crossing. Touching a box's edge or corner is not a crossing.

  Args:
    a, b: float [M, 2] segment ends.
    walls: float [W, 2, 2] rows of (center_xy, half_size_xy); W may be 0.

  Returns:
    bool [M].
  """
  a = np.asarray(a, np.float64)[:, None, :]  # [M, 1, 2]
  d = np.asarray(b, np.float64)[:, None, :] - a  # [M, 1, 2]
  walls = np.asarray(walls, np.float64).reshape(-1, 2, 2)
  lo = (walls[:, 0] - walls[:, 1])[None]  # [1, W, 2]
  hi = (walls[:, 0] + walls[:, 1])[None]
  still = d == 0
  step = np.where(still, 1.0, d)
  t_lo, t_hi = (lo - a) / step, (hi - a) / step  # [M, W, 2]
  inside_slab = (a > lo) & (a < hi)
  # an axis the segment does not move along: always or never in the slab
  enter = np.where(still, np.where(inside_slab, -np.inf, np.inf),
                   np.minimum(t_lo, t_hi))
  leave = np.where(still, np.where(inside_slab, np.inf, -np.inf),
                   np.maximum(t_lo, t_hi))
  first = np.maximum(enter.max(-1), 0.0)  # [M, W]
  last = np.minimum(leave.min(-1), 1.0)
  return (first < last).any(-1)


@dataclasses.dataclass(frozen=True)
class HopRule:
  """When a hop between two nodes is feasible, by ground truth.

  Attributes:
    truth: float [N, 2] positions or [N, S, 2] rope segments of every node.
    max_distance: the longest feasible hop, in truth_distance.
    walls: float [W, 2, 2] (center_xy, half_size_xy) boxes, already grown by
      the agent's clearance, that no hop's straight segment may cross
      ([0, 2, 2]: none; 2-D truth only).
  """

  truth: np.ndarray
  max_distance: float
  walls: np.ndarray = dataclasses.field(
      default_factory=lambda: np.zeros((0, 2, 2)))

  def feasible(self, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """bool [M] for hops src[i] -> dst[i] (int node indices [M])."""
    a, b = self.truth[src], self.truth[dst]
    ok = truth_distance(a, b) <= self.max_distance
    if len(self.walls):
      ok &= ~segments_cross_boxes(a, b, self.walls)
    return ok


def navigation_rule(pos: np.ndarray, next_index: np.ndarray,
                    walls: np.ndarray, agent_half: float) -> HopRule:
  """Hops of at most NAV_MAX_STEPS steps (the NAV_STEP_QUANTILE quantile of
  consecutive-frame distance) whose straight segment the agent's square
  (half-size `agent_half`) sweeps without entering a wall.

  Args:
    pos: float [N, 2] true agent positions.
    next_index: int [N] (TrajectoryDataset.next_index).
    walls: float [W, 2, 2] (center_xy, half_size_xy) of the layout.
  """
  step = consecutive_step_quantile(pos, next_index, NAV_STEP_QUANTILE)
  walls = np.asarray(walls, np.float64).reshape(-1, 2, 2).copy()
  walls[:, 1] += max(agent_half - WALL_CONTACT_TOLERANCE, 0.0)
  return HopRule(truth=np.asarray(pos, np.float64),
                 max_distance=NAV_MAX_STEPS * step, walls=walls)


def rope_rule(segments: np.ndarray, next_index: np.ndarray) -> HopRule:
  """Hops whose mean segment displacement is at most ROPE_POKE_SLACK x the
  ROPE_STEP_QUANTILE quantile of one poke's (consecutive frames).

  Args:
    segments: float [N, S, 2] true rope segment positions.
    next_index: int [N] (TrajectoryDataset.next_index).
  """
  poke = consecutive_step_quantile(segments, next_index, ROPE_STEP_QUANTILE)
  return HopRule(truth=np.asarray(segments, np.float64),
                 max_distance=ROPE_POKE_SLACK * poke)


def streetlearn_rule(pos: np.ndarray, node_spacing: float) -> HopRule:
  """Hops between true street neighbours: GPS distance (pos [N, 2]) at most
  STREET_NEIGHBOUR_SPACINGS x `node_spacing` (dataset meta)."""
  if not node_spacing > 0:
    raise ValueError(f"node_spacing must be > 0, got {node_spacing}")
  return HopRule(truth=np.asarray(pos, np.float64),
                 max_distance=STREET_NEIGHBOUR_SPACINGS * float(node_spacing))


def moved_hops(paths: np.ndarray) -> np.ndarray:
  """bool [E, H]: hop h of walk e leaves its node (paths int [E, H + 1])."""
  return paths[:, 1:] != paths[:, :-1]


def hop_feasibility(paths: np.ndarray, rule: HopRule) -> np.ndarray:
  """bool [E, H]: whether hop h (node paths[e, h] -> paths[e, h + 1]) of
  each walk is feasible by `rule`; a hop that stays put is feasible.

  Args:
    paths: int [E, H + 1] node indices (planning.greedy_walks).
  """
  paths = np.asarray(paths)
  out = np.ones((paths.shape[0], paths.shape[1] - 1), bool)
  moved = moved_hops(paths)
  out[moved] = rule.feasible(paths[:, :-1][moved], paths[:, 1:][moved])
  return out


def episode_hops(paths: np.ndarray, success: np.ndarray,
                 hops_to_success: np.ndarray) -> np.ndarray:
  """bool [E, H]: the real hops of each episode, i.e. hops that leave their
  node, before the first success (all H hops of a failed episode).

  Args:
    paths: int [E, H + 1]; success: bool [E]; hops_to_success: int [E],
      the hop count at the first success (planning.score_walks).
  """
  paths = np.asarray(paths)
  horizon = paths.shape[1] - 1
  ends = np.where(success, hops_to_success, horizon)
  in_episode = np.arange(horizon)[None] < ends[:, None]
  return in_episode & moved_hops(paths)


def summarize(paths: np.ndarray, feasible: np.ndarray, success: np.ndarray,
              hops_to_success: np.ndarray) -> dict[str, float]:
  """The two feasibility numbers of results.json.

  Args:
    paths: int [E, H + 1]; feasible: bool [E, H] (hop_feasibility);
    success: bool [E]; hops_to_success: int [E] (planning.score_walks).

  Returns:
    feasible_hop_fraction: feasible real hops / real hops, over all
      episodes (episode_hops; NaN when no walk moved);
    feasible_success_rate: the fraction of episodes that succeeded with
      every real hop feasible.
  """
  success = np.asarray(success, bool)
  real = episode_hops(paths, success, np.asarray(hops_to_success))
  if feasible.shape != real.shape:
    raise ValueError(f"feasible has shape {feasible.shape}, paths give "
                     f"{real.shape}")
  count = int(real.sum())
  fraction = float(feasible[real].sum() / count) if count else float("nan")
  clean = ~(real & ~feasible).any(axis=1)
  return {"feasible_hop_fraction": fraction,
          "feasible_success_rate": float(np.mean(success & clean))}
