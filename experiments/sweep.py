r"""Runs pipeline configs over several seeds and tabulates clean-v1 results.

  python -m experiments.sweep --workdir=workdirs/sweep \
      --config=experiments/configs/sweep.py \
      --config.configs="('open_room_state','table_state','c_maze_state')" \
      [--config.overrides=data.n_rollouts=100 --config.tag=_n100]
  python -m experiments.sweep --workdir=workdirs/streetlearn \
      --config=experiments/configs/sweep.py:streetlearn

Each (config, seed) runs in WORKDIR/<config>[<tag>]/seed<k> (resumable:
finished runs are read back, not recomputed). Writes WORKDIR/summary.json
and prints a markdown table of mean ± std over seeds. --out is an alias of
--workdir.
"""

import functools
import importlib
import os

from absl import app
from absl import flags
from absl import logging
from ml_collections import config_flags

from p2v_jax.data.sources import make_dataset, make_heldout
from p2v_jax.paper import seed_sweeps

_CONFIG = config_flags.DEFINE_config_file(
    "config", os.path.join(os.path.dirname(__file__), "configs", "sweep.py"),
    "Config file (default experiments/configs/sweep.py).", lock_config=True)
_WORKDIR = flags.DEFINE_string("workdir", None, "Output folder.")
flags.DEFINE_alias("out", "workdir")
flags.mark_flags_as_required(["workdir"])


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  sweep = _CONFIG.value
  configs = importlib.import_module(f"experiments.configs.{sweep.module}")
  summary = seed_sweeps.run_sweep(sweep, _WORKDIR.value, configs.get_config,
                                  make_dataset, make_heldout,
                                  log=functools.partial(print, flush=True))
  print(seed_sweeps.markdown(summary, list(sweep.overrides)))
  return 0


if __name__ == "__main__":
  app.run(main)
