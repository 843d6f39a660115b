"""What a baseline is fitted from and what a fitted baseline is (registry.py
names them)."""

from __future__ import annotations

import dataclasses
from typing import Any

import ml_collections

from p2v_jax import planning
from p2v_jax.data.dataset import TrajectoryDataset
from p2v_jax.local_metric import LocalMetric


@dataclasses.dataclass(frozen=True)
class FitInputs:
  """What a baseline may be fitted from.

  Attributes:
    config: the run's config.
    dataset: the run's data, without ground truth (`pos`, `segments` are
      None) unless the baseline's registry entry says it uses ground truth.
    metric, lm_params: the run's trained local metric.
    workdir: the run's folder, for caches and figures.
    mesh: the run's data mesh (p2v_jax/mesh.py) for baselines that train
      a network data-parallel, or None (one device).
  """

  config: ml_collections.ConfigDict
  dataset: TrajectoryDataset
  metric: LocalMetric
  lm_params: Any
  workdir: str
  mesh: Any = None


@dataclasses.dataclass(frozen=True)
class Fitted:
  """A fitted baseline: how it plans on the run's learned graph.

  Greedy baselines give `goal_cost` and `aux` for planning.greedy_walks
  (each step moves to the neighbour n of lowest `goal_cost(n, g, aux)`);
  `full_search=True` plans instead by full search on the graph: the fewest
  hops to the goal region, a success when they fit in the horizon.

  Attributes:
    note: one line for results.json's `baseline_notes`.
    goal_cost: planning.GoalCost, hashable (it is a static argument).
    aux: what `goal_cost` reads besides the nodes (embeddings, features).
    full_search: plans by full search; then `goal_cost` is None.
    results: extra top-level entries of results.json, e.g. {"vae": {...}}.
  """

  note: str
  goal_cost: planning.GoalCost | None = None
  aux: Any = None
  full_search: bool = False
  results: dict[str, Any] = dataclasses.field(default_factory=dict)

  def __post_init__(self):
    if (self.goal_cost is None) != self.full_search:
      raise ValueError("a fitted baseline plans greedily (goal_cost) or by "
                       "full search, not both or neither")
