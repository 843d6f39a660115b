r"""Runs the whole Plan2Vec pipeline for one config (BUILD.md, the
`experiments.run` contract).

  python -m experiments.run --config=experiments/configs/nav.py:c_maze_state \
      --workdir=workdirs/c_maze_state [--config.seed=1]

Generates (or loads, with --config.data_path) the data, trains the local
metric and Plan2Vec, evaluates under clean-v1 and writes
WORKDIR/results.json, embedding.npy and figures/. Started again with the same
command it resumes from its checkpoints.
"""

import os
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
flags.mark_flags_as_required(["config", "workdir"])


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)  # orbax logs every save at INFO
  config = _CONFIG.value
  try:
    if config.get("family") == "ogbench":
      return _run_ogbench(config)
    # pylint: disable-next=import-outside-toplevel
    from p2v_jax import pipeline
    results = pipeline.train_and_evaluate(config, _WORKDIR.value,
                                          make_dataset,
                                          make_heldout=make_heldout)
  except (DataError, ValueError, FloatingPointError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 1
  workdir = os.path.abspath(_WORKDIR.value)
  print(f"success_rate {results['success_rate']:.3f} "
        f"(95% CI {results['success_ci95'][0]:.3f}-"
        f"{results['success_ci95'][1]:.3f}), path_ratio "
        f"{results['path_ratio']:.3f}, baselines {results['baselines']}")
  print(f"results: {os.path.join(workdir, 'results.json')}")
  print(f"figures: {os.path.join(workdir, 'figures')}")
  return 0


def _run_ogbench(config) -> int:
  # pylint: disable-next=import-outside-toplevel
  from p2v_jax import ogbench_pipeline
  results = ogbench_pipeline.train_and_evaluate(config, _WORKDIR.value)
  low, high = results["success_ci95"]
  print(f"{config.dataset}: success_rate {results['success_rate']:.3f} "
        f"(95% CI {low:.3f}-{high:.3f}), per task {results['per_task']}, "
        f"{results['timings_s']['total']:.0f} s")
  workdir = os.path.abspath(_WORKDIR.value)
  print(f"results: {os.path.join(workdir, 'results.json')}")
  return 0


if __name__ == "__main__":
  app.run(main)
