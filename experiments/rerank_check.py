r"""Candidate recall of the stacked image metric against exact all-pairs.

  python -m experiments.rerank_check --workdir=workdirs/rerank \
      [--n_rollouts=1000 --rows=200 --num_candidates=64 --num_neighbors=32]

Generates c_maze images, trains the channel-stacked local metric, builds
the graph from pixel-space candidates reranked by it, and scores `rows`
random nodes against all N exactly; prints and writes WORKDIR/recall.json.
"""

import json
import os

from absl import app
from absl import flags
from absl import logging

from p2v_jax import files
from p2v_jax.data.sources import make_dataset
from experiments.configs import nav
from p2v_jax.paper import rerank_recall as rerank_check

_WORKDIR = flags.DEFINE_string("workdir", None, "Output folder.")
_N_ROLLOUTS = flags.DEFINE_integer("n_rollouts", 1000, "Rollouts of 10.")
_ROWS = flags.DEFINE_integer("rows", 200, "Query rows checked exactly.")
_CANDIDATES = flags.DEFINE_integer("num_candidates", 64, "Candidates/node.")
_LAYOUT = flags.DEFINE_string("layout", "c_maze", "Layout.")
_STEPS = flags.DEFINE_integer("steps", 2000, "Stacked-metric train steps.")
_K = flags.DEFINE_integer("num_neighbors", 32,
                          "K kept per node, in both the candidate graph and "
                          "the exact rows it is checked against.")
_POOL = flags.DEFINE_integer("pool", 1, "Mean-pool frames by this factor "
                             "before the pixel-space candidate search.")
_ONCE = flags.DEFINE_bool("once_per_pair", False, "Score a pair proposed "
                          "from both ends once.")
_CHANNELS = flags.DEFINE_list("conv_channels", ["32", "64"],
                              "Conv channels of the stacked network.")
flags.mark_flags_as_required(["workdir"])


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  config = nav.get_config(f"{_LAYOUT.value}_image")
  config.local_metric.arch = "stacked"
  config.local_metric.steps = _STEPS.value
  config.data.n_rollouts = _N_ROLLOUTS.value
  config.graph.num_neighbors = _K.value
  config.local_metric.conv_channels = tuple(int(c) for c in _CHANNELS.value)
  out = rerank_check.run(config, make_dataset(config), _WORKDIR.value,
                         _ROWS.value, _CANDIDATES.value, pool=_POOL.value,
                         once_per_pair=_ONCE.value)
  path = os.path.join(_WORKDIR.value, "recall.json")
  files.write_json(path, out)
  print(json.dumps(out, indent=1))


if __name__ == "__main__":
  app.run(main)
