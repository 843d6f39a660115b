r"""Test-time settings of an OGBench run, scored on validation goals only.

  python -m experiments.ogbench_tune \
      --config=experiments/configs/ogbench.py:pointmaze-large-stitch-v0 \
      --workdir=DIR --set=agent.lookahead=3 --set=agent.full_speed=True

Uses the training the run left in DIR (same --config as the run; trains
what is missing), then runs each mode of eval.validation_modes on the
validation goals (never the 5 evaluation tasks) with the settings given,
and appends the result to DIR/tuning.jsonl (BUILD.md, "OGBench settings").
With --diagnose it prints each failed validation episode instead.
"""

import ast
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
_SET = flags.DEFINE_multi_string("set", [], "key=value test-time setting.")
_DIAGNOSE = flags.DEFINE_bool(
    "diagnose", False, "Print each failed validation episode's cells and "
    "the Phi ranks of the nodes nearest where it ended (ground truth, for "
    "diagnosis); tuning.jsonl is left alone.")
flags.mark_flags_as_required(["config", "workdir"])


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  from p2v_jax import ogbench_pipeline  # pylint: disable=import-outside-toplevel
  try:
    settings = {}
    for item in _SET.value:
      key, sep, value = item.partition("=")
      if not sep:
        raise ValueError(f"--set wants key=value, got {item!r}")
      try:
        settings[key] = ast.literal_eval(value)
      except (ValueError, SyntaxError):
        settings[key] = value
    run = ogbench_pipeline.diagnose if _DIAGNOSE.value else ogbench_pipeline.tune
    row = run(_CONFIG.value, _WORKDIR.value, settings)
  except (DataError, ValueError, FloatingPointError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 1
  print(json.dumps(row, indent=1, sort_keys=True))
  return 0


if __name__ == "__main__":
  app.run(main)
