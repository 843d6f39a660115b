r"""Checks that a run killed with SIGKILL and restarted ends like an
uninterrupted one (same results.json metrics, byte-identical embedding.npy).

  python -m experiments.resume_check \
      --config=experiments/configs/resume_check.py:c_maze_state \
      --config.kill_after=3,12,30 --workdir=/tmp/resume_check

Runs the config once uninterrupted (WORKDIR/reference), then into
WORKDIR/killed: starts it, kills it after each --config.kill_after seconds
of that attempt, starts it again, and lets the last attempt finish. Also
runs the reference config a second time (WORKDIR/repeat) to check that the
same seed gives the same bytes. Prints one JSON summary line; exits 1 if
anything differs. --out is an alias of --workdir.
"""

import json
import os
import sys

from absl import app
from absl import flags
from ml_collections import config_flags

from p2v_jax.paper import kill_resume

_CONFIG = config_flags.DEFINE_config_file(
    "config", os.path.join(os.path.dirname(__file__), "configs",
                           "resume_check.py"),
    "Config file (default experiments/configs/resume_check.py).",
    lock_config=True)
_WORKDIR = flags.DEFINE_string("workdir", None, "Folder for the three runs.")
flags.DEFINE_alias("out", "workdir")
flags.mark_flags_as_required(["workdir"])


def main(argv):
  del argv
  try:
    summary = kill_resume.check(_CONFIG.value, _WORKDIR.value)
  except RuntimeError as e:
    print(f"error: {e}", file=sys.stderr)
    return 1
  print(json.dumps(summary))
  return 0 if kill_resume.passed(summary) else 1


if __name__ == "__main__":
  app.run(main)
