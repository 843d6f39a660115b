"""DQN-vs-data configs (paper Fig. 6 centre): `get_config("")` or "smoke".

  --config=experiments/configs/dqn.py
  --config=experiments/configs/dqn.py:smoke --config.obs=image
  --config=experiments/configs/dqn.py --config.n_rollouts=10,30,100,300,1000 \
      --config.seeds=0,1,2

One row of DIR/dqn.json per (n_rollouts, seed): the state local metric is
trained on n_rollouts x 10 passive frames of `layout` and is the reward of
a goal-conditioned DQN given n_rollouts x 10 environment steps (at most
`max_env_steps` when that is > 0). The smoke variant runs in under a minute.
"""

import ml_collections


def get_config(arg: str = "") -> ml_collections.ConfigDict:
  if arg not in ("", "full", "smoke"):
    raise ValueError(f"config arg must be '', 'full' or 'smoke', got "
                     f"{arg!r}")
  smoke = arg == "smoke"
  c = ml_collections.ConfigDict()
  c.layout = "open_room"  # a layout name or a layout JSON file
  c.obs = "state"  # or "image": frames through the local metric's encoder
  c.n_rollouts = (10, 100, 1000)  # passive rollouts of 10 frames
  c.seeds = (0,)
  c.max_env_steps = 0  # > 0: cap on n_rollouts * 10 env steps
  c.reach_threshold = 1.0  # reached when f(s', g) <= this
  c.updates_per_step = 1.0  # gradient steps per env step
  c.num_envs = 8  # parallel training envs
  c.smoke = False  # 200 local-metric steps, 100 eval episodes, verbose DQN
  if smoke:
    c.n_rollouts = (10, 100)
    c.max_env_steps = 200
    c.smoke = True
  return c
