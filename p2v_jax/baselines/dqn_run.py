"""The DQN baseline run on a navigation config: a local metric trained as
the pipeline trains it is DQN's reward; DQN acts in data_gen's MuJoCo env."""

from __future__ import annotations

import os

import numpy as np

from p2v_jax import neighbors
from p2v_jax import pipeline
from p2v_jax.baselines import dqn_agent
from p2v_jax.data.sources import make_dataset
from p2v_jax.eval import clean_v1 as evaluation
from p2v_jax.metric_writer import MetricWriter


def dqn_run(layout: str, n_rollouts: int, seed: int, workdir: str, *,
            obs: str = "state", env_steps: int | None = None,
            reach_threshold: float = 1.0, num_envs: int = 8,
            updates_per_step: float = 1.0, smoke: bool = False) -> dict:
  """DQN baseline (paper Fig. 6 centre) with as much experience as a
  Plan2Vec dataset: a local metric trained, as the pipeline trains it, on
  n_rollouts x 10 passive frames is the reward (reached when f(s', g) <=
  reach_threshold); DQN gets n_rollouts x 10 environment steps; greedy
  evaluation uses the environment's own success (true distance) on
  Plan2Vec's test pairs of the same dataset (`success_rate`) and on
  free-space starts and goals (`success_rate_free_space`). `env_steps`
  overrides the budget (smoke runs).

  With obs="image" the agent sees rendered frames through the trained
  siamese local metric's conv encoder (frozen; the features Phi reads for
  images), and the reward is that metric on those features.

  Returns {"success_rate", "success_rate_free_space", "test_pairs",
  "env_steps", "local_metric_accuracy", "updates", "train_reached"}.
  """
  from data_gen import nav_env  # pylint: disable=import-outside-toplevel
  from experiments.configs import nav  # pylint: disable=import-outside-toplevel
  config = nav.get_config(f"{layout}_{obs}")
  config.seed, config.data.n_rollouts, config.quiet = seed, n_rollouts, True
  if smoke:
    config.local_metric.steps = 200
  if env_steps is None:
    env_steps = n_rollouts * config.data.rollout_len
  os.makedirs(workdir, exist_ok=True)
  ds = pipeline.load_dataset(config, workdir, make_dataset)
  metric, lm_params, accuracy = pipeline.train_local_metric(
      config, pipeline.without_ground_truth(ds), workdir,
      MetricWriter(os.path.join(workdir, "metrics.jsonl")))
  episodes = 100 if smoke else config.eval.episodes
  radius = config.eval.success_radius
  if obs == "image":
    def featurize(frames):
      return np.asarray(neighbors.encode_all(metric, lm_params, frames)[0])

    def reached(x, goal):
      return metric.combine(lm_params, x, goal) <= reach_threshold

    def make_env(batch, env_seed):
      return nav_env.ImageNavEnv(layout, batch, env_seed, featurize,
                                 image_size=ds.obs.shape[-1],
                                 success_radius=radius)
  else:
    def reached(x, goal):
      return metric.scores(lm_params, x, goal) <= reach_threshold

    def make_env(batch, env_seed):
      return nav_env.NavEnv(layout, batch, env_seed, success_radius=radius)

  train_env = make_env(num_envs, 10_000 + seed)
  q, log = dqn_agent.train_dqn(train_env, reached,
                         env_steps=env_steps, seed=seed,
                         updates_per_step=updates_per_step, quiet=not smoke)
  eval_env = make_env(episodes, 0)
  # Plan2Vec's test pairs on this dataset (clean-v1): start and goal at the
  # true positions of the pair's nodes (ground truth, for evaluation only)
  pairs = evaluation.evaluation_pairs(config.eval, ds, ds.pos, radius)
  pairs = pairs[:episodes]
  success = dqn_agent.evaluate_dqn(eval_env, q, horizon=config.eval.horizon,
                             starts=ds.pos[pairs[:, 0]],
                             goals=ds.pos[pairs[:, 1]])
  free_space = dqn_agent.evaluate_dqn(eval_env, q, episodes=episodes,
                                horizon=config.eval.horizon,
                                seed=config.eval.seed)
  for env in (train_env, eval_env):
    getattr(env, "close", lambda: None)()
  return {"success_rate": float(success),
          "success_rate_free_space": float(free_space),
          "test_pairs": len(pairs), "env_steps": env_steps, "obs": obs,
          "local_metric_accuracy": accuracy["accuracy"],
          "updates": log[-1]["updates"], "train_reached": log[-1]["reached"]}
