r"""DQN vs data (paper Fig. 6 centre): success against environment steps.

  python -m experiments.dqn --config=experiments/configs/dqn.py \
      --config.layout=open_room --config.n_rollouts=10,30,100,300,1000 \
      --config.seeds=0,1,2 --workdir=DIR [--config.obs=image]
  python -m experiments.dqn --config=experiments/configs/dqn.py:smoke \
      --workdir=DIR                                           # < 1 minute

For each (n_rollouts, seed): generate n_rollouts x 10 passive frames, train
the state local metric on them as the pipeline does, then train a
goal-conditioned DQN with n_rollouts x 10 environment steps whose reward is
that learned metric (reached: f(s', g) <= config.reach_threshold), and
evaluate it greedily with the environment's true-distance success on
Plan2Vec's test pairs of the same dataset (success_rate) and on free-space
starts and goals (success_rate_free_space). Rows go to DIR/dqn.json
(written atomically; rows already there are not recomputed).
"""

import functools
import os

from absl import app
from absl import flags
from absl import logging
from ml_collections import config_flags

from p2v_jax.baselines import dqn_sweep

_CONFIG = config_flags.DEFINE_config_file(
    "config", os.path.join(os.path.dirname(__file__), "configs", "dqn.py"),
    "Config file (default experiments/configs/dqn.py).", lock_config=True)
_WORKDIR = flags.DEFINE_string("workdir", None, "Output folder.")
flags.mark_flags_as_required(["workdir"])


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  log = functools.partial(print, flush=True)
  rows = dqn_sweep.run_sweep(_CONFIG.value, _WORKDIR.value, log=log)
  for line in dqn_sweep.summary_lines(_CONFIG.value, rows):
    log(line)
  return 0


if __name__ == "__main__":
  app.run(main)
