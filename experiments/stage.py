r"""Runs the pipeline up to one stage (the stage binaries, in one).

  python -m experiments.stage --stage=local_metric \
      --config=experiments/configs/nav.py:c_maze_state --workdir=DIR

Stages: data, local_metric, graph, plan2vec, eval. Each leaves its outputs
in DIR (dataset.npz, checkpoints/, graph.npz, ...); a later stage, or
experiments.run, on the same DIR and config picks up from there.
"""

import json
import sys

from absl import app
from absl import flags
from absl import logging
from ml_collections import config_flags

from p2v_jax.data.sources import make_dataset, make_heldout
from p2v_jax.data.dataset import DataError

_CONFIG = config_flags.DEFINE_config_file("config", None, "Config file.",
                                          lock_config=True)
_WORKDIR = flags.DEFINE_string("workdir", None, "Output folder.")
_STAGE = flags.DEFINE_enum(
    "stage", "eval", ["data", "local_metric", "graph", "plan2vec", "eval"],
    "Last stage to run.")
flags.mark_flags_as_required(["config", "workdir"])


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  from p2v_jax import pipeline  # pylint: disable=import-outside-toplevel
  try:
    out = pipeline.train_and_evaluate(_CONFIG.value, _WORKDIR.value,
                                      make_dataset, stop_after=_STAGE.value,
                                      make_heldout=make_heldout)
  except (DataError, ValueError, FloatingPointError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 1
  print(json.dumps(out, indent=1, sort_keys=True, default=str))
  return 0


if __name__ == "__main__":
  app.run(main)
