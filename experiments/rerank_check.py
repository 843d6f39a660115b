r"""Candidate recall of the stacked image metric against exact all-pairs.

  python -m experiments.rerank_check --workdir=workdirs/rerank \
      [--config=experiments/configs/rerank.py[:smoke]] [--config.rows=200 \
       --config.num_candidates=64 --config.pipeline.graph.num_neighbors=32 \
       --config.pipeline.data.n_rollouts=1000]

Generates c_maze images, trains the channel-stacked local metric, builds
the graph from pixel-space candidates reranked by it, and scores `rows`
random nodes against all N exactly; prints and writes WORKDIR/recall.json.
"""

import json
import os

from absl import app
from absl import flags
from absl import logging
from ml_collections import config_flags

from p2v_jax.data.sources import make_dataset
from p2v_jax.paper import rerank_recall

_CONFIG = config_flags.DEFINE_config_file(
    "config", os.path.join(os.path.dirname(__file__), "configs", "rerank.py"),
    "Config file (default experiments/configs/rerank.py).", lock_config=True)
_WORKDIR = flags.DEFINE_string("workdir", None, "Output folder.")
flags.mark_flags_as_required(["workdir"])


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  out = rerank_recall.check(_CONFIG.value, _WORKDIR.value, make_dataset)
  print(json.dumps(out, indent=1))
  return 0


if __name__ == "__main__":
  app.run(main)
