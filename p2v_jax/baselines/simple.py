"""The baselines that need no training of their own: SPTM 1-step, SPTM
full search, an untrained Phi, and the ground-truth oracle."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from p2v_jax import models
from p2v_jax import neighbors as nbr_lib
from p2v_jax import plan2vec as p2v_lib
from p2v_jax import planning
from p2v_jax.baselines.base import FitInputs, Fitted
from p2v_jax.eval import clean_v1
from p2v_jax.local_metric import LocalMetric

# Its untrained weights are drawn from config.seed + RANDOM_SEED_OFFSET.
RANDOM_SEED_OFFSET = 1000


@dataclasses.dataclass(frozen=True)
class LocalMetricGoalCost:
  """SPTM 1-step: the local-metric score f(n, g) as the goal cost.

  `aux` = (params, query features, key features) of every node, as
  neighbors.encode_all gives them.
  """

  metric: LocalMetric

  def __call__(self, cand, goals, aux):
    params, query_features, key_features = aux
    query = jax.tree_util.tree_map(lambda f: f[cand], query_features)
    key = jax.tree_util.tree_map(lambda f: f[goals][:, None], key_features)
    return self.metric.combine(params, query, key)


def position_cost(cand, goals, pos):
  """Oracle: true straight-line distance (context only; uses ground truth).
  For segments [N, S, 2], the mean distance over segments."""
  d = jnp.linalg.norm(pos[cand] - pos[goals][:, None], axis=-1)
  return d.mean(-1) if pos.ndim == 3 else d


def fit_sptm_1step(inputs: FitInputs) -> Fitted:
  """Greedy on the trained local metric's score of each neighbour."""
  features = nbr_lib.encode_all(inputs.metric, inputs.lm_params,
                                inputs.dataset.obs)
  return Fitted(note="greedy on the local metric score f(n, g)",
                goal_cost=LocalMetricGoalCost(inputs.metric),
                aux=(inputs.lm_params, *features))


def fit_sptm_full(inputs: FitInputs) -> Fitted:
  """Dijkstra on the learned graph: nothing to fit."""
  del inputs
  return Fitted(note="Dijkstra (fewest hops) on the same learned graph, "
                     "success within the horizon (full search; its cost is "
                     "expanded_per_query.sptm_full)", full_search=True)


def fit_random(inputs: FitInputs) -> Fitted:
  """Phi of the run's architecture with every learned part untrained (for
  images the local metric's conv encoder too)."""
  config, obs = inputs.config, inputs.dataset.obs
  seed = config.seed + RANDOM_SEED_OFFSET
  metric, lm_params = models.build_local_metric(config, obs, seed)
  phi_in = models.phi_inputs(config, metric, lm_params, obs)
  net, params = models.build_embedding(config, phi_in, seed)
  return Fitted(note="Phi with untrained weights, same architecture",
                goal_cost=planning.embedding_cost,
                aux=p2v_lib.embed_every_node(net, params, phi_in))


def fit_oracle(inputs: FitInputs) -> Fitted:
  """Greedy on the true distance to the goal (reads ground truth)."""
  return Fitted(note="greedy on true distance: uses ground truth, context "
                     "only", goal_cost=position_cost,
                aux=jnp.asarray(clean_v1.ground_truth(inputs.dataset)))
