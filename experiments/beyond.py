r"""Heads x objectives x planners on the hard columns, one table.

  python -m experiments.beyond --workdir=workdirs/beyond \
      --config=experiments/configs/beyond.py
  python -m experiments.beyond --workdir=/tmp/beyond_smoke \
      --config=experiments/configs/beyond.py:smoke

  python -m experiments.beyond --workdir=DIR --merge=DIR_A,DIR_B

Resumable (finished runs are read back); --merge makes one table of
several folders' finished rows. Writes WORKDIR/beyond.json (rows
{"column", "head", "objective", "planner", "seeds", "success",
"feasible_success", "seconds", ...}; today's method is l2 +
value_iteration + greedy), beyond_per_seed.json, beyond.md and beyond.png
(every combination's gain over today's row per column, a heat map).
"""

import functools
import importlib
import os

from absl import app
from absl import flags
from absl import logging
from ml_collections import config_flags

from p2v_jax.data.sources import make_dataset, make_heldout
from p2v_jax.paper import beyond

_CONFIG = config_flags.DEFINE_config_file(
    "config", os.path.join(os.path.dirname(__file__), "configs", "beyond.py"),
    "Config file (default experiments/configs/beyond.py).", lock_config=True)
_WORKDIR = flags.DEFINE_string("workdir", None, "Output folder.")
_MERGE = flags.DEFINE_list(
    "merge", [], "Beyond folders whose finished rows make WORKDIR's table "
    "(nothing is run).")
flags.mark_flags_as_required(["workdir"])


def get_config(module: str, arg: str):
  configs = importlib.import_module(f"experiments.configs.{module}")
  return configs.get_config(arg) if arg else configs.get_config()


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  if _MERGE.value:
    rows = beyond.merge(_WORKDIR.value, _MERGE.value)
  else:
    rows = beyond.run_beyond(_CONFIG.value, _WORKDIR.value, get_config,
                             make_dataset, make_heldout,
                             log=functools.partial(print, flush=True))
  print(beyond.markdown(rows))
  return 0


if __name__ == "__main__":
  app.run(main)
