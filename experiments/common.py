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
