r"""Times each stage of the pipeline and writes the entries as a JSON list.

  python -m experiments.benchmark --config=experiments/configs/benchmark.py \
      --out=FILE.json [--config.n=10000 --config.image=False ...]
  python -m experiments.benchmark \
      --config=experiments/configs/benchmark.py:smoke --out=FILE.json
  python -m experiments.benchmark --config=experiments/configs/benchmark.py \
      --config.only=matmul_f32,graph_build --config.graph_n=100000 \
      --out=FILE.json
  python -m experiments.benchmark --config=experiments/configs/benchmark.py \
      --config.only=knn_embedding --config.knn_n=100000 --out=FILE.json

The config's fields are the settings (experiments/configs/benchmark.py);
`only` runs just the entries it names (matmul_f32, graph_build,
knn_embedding, planning_cost). p2v_jax/paper/timing_suite.py runs them;
knn_embedding times faiss-cpu too when it is installed (pip install -e
".[bench]").
"""

import os
import sys

from absl import app
from absl import flags
from absl import logging
from ml_collections import config_flags

from experiments.configs import nav
from p2v_jax import files
from p2v_jax.paper import timing_suite

_CONFIG = config_flags.DEFINE_config_file(
    "config", "experiments/configs/benchmark.py", "Benchmark config file.",
    lock_config=True)
_OUT = flags.DEFINE_string("out", None, "Output .json path.")
flags.mark_flag_as_required("out")


def main(argv):
  if len(argv) > 1:
    raise app.UsageError(f"unexpected arguments: {argv[1:]}")
  logging.set_verbosity(logging.WARNING)  # orbax logs every save at INFO
  entries = timing_suite.run(
      _CONFIG.value, nav.get_config,
      log=lambda line: print(line, file=sys.stderr, flush=True))
  files.write_json(_OUT.value, entries, allow_nan=False)
  print(timing_suite.format_table(entries))
  print(f"wrote {os.path.abspath(_OUT.value)}")


if __name__ == "__main__":
  app.run(main)
