r"""Table 1 and Figures 4 / 6 from one command (paper §5.1).

  python -m experiments.table1 --workdir=workdirs/table1            # full
  python -m experiments.table1 --workdir=/tmp/t1 \
      --config=experiments/configs/table1_suite.py:smoke            # minutes

Runs every layout x observation x seed through the pipeline (Plan2Vec and
its baselines on the same graph and test pairs), DQN with the local metric
as reward, the sample-efficiency sweep (Fig. 6 centre) and the
planning-cost sweep (Fig. 6 right); writes DIR/table1.md, table1.json,
table1_metrics.json, sample_efficiency.json, planning_cost.json and
DIR/figures/. Started again it resumes: finished pieces are read back,
unless made by another commit or config (see --config.stale).
"""

import os
import sys

from absl import app
from absl import flags
from absl import logging
from ml_collections import config_flags

from experiments.configs import nav
from p2v_jax.baselines import dqn_run
from p2v_jax.data import sources
from p2v_jax.data.dataset import DataError
from p2v_jax.paper import table1_suite as suite_lib

_CONFIG = config_flags.DEFINE_config_file(
    "config", os.path.join(os.path.dirname(__file__), "configs",
                           "table1_suite.py"),
    "Config file (default experiments/configs/table1_suite.py).",
    lock_config=True)
_WORKDIR = flags.DEFINE_string("workdir", None, "Output folder.")
flags.mark_flags_as_required(["workdir"])


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  config = _CONFIG.value
  try:
    suite_lib.Suite(config, _WORKDIR.value, nav.get_config,
                    sources.make_dataset, sources.make_heldout,
                    dqn_run.dqn_run if config.dqn else None).run()
  except (DataError, ValueError, FloatingPointError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 1
  return 0


if __name__ == "__main__":
  app.run(main)
