"""Shared by the experiment binaries (no flags defined here)."""


def make_dataset(config):
  """Navigation data from the MuJoCo generator (the only mujoco user)."""
  from data_gen import layouts, navigation  # pylint: disable=import-outside-toplevel
  seed = config.seed if config.data.seed < 0 else config.data.seed
  return navigation.generate(
      layouts.load_layout(config.layout), n_rollouts=config.data.n_rollouts,
      rollout_len=config.data.rollout_len, seed=seed, obs=config.obs)


def make_heldout(config):
  """Fresh rollouts (their own seed) for the clean-v1-heldout protocol."""
  from data_gen import layouts, navigation  # pylint: disable=import-outside-toplevel
  return navigation.generate(
      layouts.load_layout(config.layout),
      n_rollouts=config.eval.heldout_rollouts,
      rollout_len=config.data.rollout_len, seed=config.eval.heldout_seed,
      obs=config.obs)


def nav_data_config(layout: str, n_rollouts: int, seed: int,
                    rollout_len: int = 10):
  """The smallest config `make_dataset` accepts (for benchmarks, tests)."""
  import ml_collections  # pylint: disable=import-outside-toplevel
  return ml_collections.ConfigDict(dict(
      seed=seed, layout=layout, obs="state",
      data=dict(n_rollouts=n_rollouts, rollout_len=rollout_len, seed=seed)))


def dqn_run(layout: str, n_rollouts: int, seed: int, workdir: str, *,
            reach_threshold: float = 1.0, num_envs: int = 8,
            updates_per_step: float = 1.0, smoke: bool = False) -> dict:
  """DQN baseline (paper Fig. 6 centre) with as much experience as a
  Plan2Vec dataset: a state local metric trained, as the pipeline trains
  it, on n_rollouts x 10 passive frames is the reward (reached when
  f(s', g) <= reach_threshold); DQN gets n_rollouts x 10 environment steps;
  greedy evaluation uses the environment's own success (true distance).

  Returns {"success_rate", "env_steps", "local_metric_accuracy"}.
  """
  import os  # pylint: disable=import-outside-toplevel
  from data_gen import nav_env  # pylint: disable=import-outside-toplevel
  from experiments.configs import nav  # pylint: disable=import-outside-toplevel
  from p2v_jax import dqn, pipeline  # pylint: disable=import-outside-toplevel
  from p2v_jax.metrics import MetricWriter  # pylint: disable=import-outside-toplevel
  config = nav.get_config(f"{layout}_state")
  config.seed, config.data.n_rollouts, config.quiet = seed, n_rollouts, True
  if smoke:
    config.local_metric.steps = 200
  env_steps = n_rollouts * config.data.rollout_len
  os.makedirs(workdir, exist_ok=True)
  ds = pipeline.load_dataset(config, workdir, make_dataset)
  metric, lm_params, accuracy = pipeline.train_local_metric(
      config, pipeline.without_ground_truth(ds), workdir,
      MetricWriter(os.path.join(workdir, "metrics.jsonl")))

  def reached(obs, goal):
    return metric.scores(lm_params, obs, goal) <= reach_threshold

  env = nav_env.NavEnv(layout, num_envs, seed=10_000 + seed)
  q, _ = dqn.train_dqn(env, reached, env_steps=env_steps, seed=seed,
                       updates_per_step=updates_per_step)
  episodes = 100 if smoke else config.eval.episodes
  success = dqn.evaluate_dqn(nav_env.NavEnv(layout, episodes, seed=0), q,
                             episodes=episodes, horizon=config.eval.horizon,
                             seed=config.eval.seed)
  return {"success_rate": float(success), "env_steps": env_steps,
          "local_metric_accuracy": accuracy["accuracy"]}
