r"""closed-loop-v1 for a finished navigation run (BUILD.md).

  python -m experiments.closed_loop --config=experiments/configs/nav.py:c_maze_state \
      --workdir=DIR [--config.seed=S] [--config.agent.lookahead=8] \
      [--config.eval.closed_loop_seed=999] [--update_results]

DIR holds a finished `experiments.run` of the same config (its agent,
controller and closed-loop settings may differ). Nothing is retrained but
the controller, when DIR has none for these settings; writes
DIR/closed_loop.json (and with --update_results, results.json's
`closed_loop`: never with a validation seed). With a
validation seed (--config.eval.closed_loop_seed) it scores settings apart
from the reported episodes.
"""

import json
import sys

from absl import app
from absl import flags
from absl import logging
from ml_collections import config_flags

from p2v_jax.data.dataset import DataError

_CONFIG = config_flags.DEFINE_config_file("config", None, "The run's config.",
                                          lock_config=True)
_WORKDIR = flags.DEFINE_string("workdir", None, "The run's workdir.")
_UPDATE_RESULTS = flags.DEFINE_bool(
    "update_results", False, "Also make this evaluation the `closed_loop` "
    "of DIR/results.json (what tables read).")
flags.mark_flags_as_required(["config", "workdir"])


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  # pylint: disable-next=import-outside-toplevel
  from p2v_jax.eval import closed_loop
  try:
    result = closed_loop.evaluate_workdir(_CONFIG.value, _WORKDIR.value,
                                          _UPDATE_RESULTS.value)
  except (DataError, ValueError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 1
  print(json.dumps({k: result[k] for k in ("success_rate", "episodes",
                                           "success_ci95", "mean_steps",
                                           "seed")}))
  return 0


if __name__ == "__main__":
  app.run(main)
