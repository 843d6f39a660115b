r"""Runs the whole Plan2Vec pipeline for one config (BUILD.md, the
`experiments.run` contract).

  python -m experiments.run --config=experiments/configs/nav.py:c_maze_state \
      --workdir=workdirs/c_maze_state [--config.seed=1]

Generates (or loads, with --config.data_path) the data, trains the local
metric and Plan2Vec, evaluates under clean-v1 and writes
WORKDIR/results.json, embedding.npy and figures/. Started again with the same
command it resumes from its checkpoints.

In a multi-process run (started by `experiments.launch`, or one
`experiments.run` per host with --coordinator_address, --num_processes and
--process_id or the JAX_* variables of p2v_jax/distributed.py) every
process runs this same command and only process 0 writes.
"""

import os
import sys
import traceback

from absl import app
from absl import flags
from absl import logging
from ml_collections import config_flags

from p2v_jax import distributed
from p2v_jax.data.sources import make_dataset, make_heldout
from p2v_jax.data.dataset import DataError

_CONFIG = config_flags.DEFINE_config_file("config", None, "Config file.",
                                          lock_config=True)
_WORKDIR = flags.DEFINE_string("workdir", None, "Output folder.")
_COORDINATOR = flags.DEFINE_string(
    "coordinator_address", "",
    "host:port of process 0 in a multi-process run (default: "
    "$JAX_COORDINATOR_ADDRESS).")
_NUM_PROCESSES = flags.DEFINE_integer(
    "num_processes", 0, "Processes of a multi-process run (default: "
    "$JAX_NUM_PROCESSES, else 1).")
_PROCESS_ID = flags.DEFINE_integer(
    "process_id", -1, "This process's index (default: $JAX_PROCESS_ID).")
_DISTRIBUTED = flags.DEFINE_bool(
    "distributed", False, "Join a multi-process run even when the "
    "settings above are unset (JAX detects them on SLURM / Open MPI).")
flags.mark_flags_as_required(["config", "workdir"])


def main(argv):
  try:
    status = _main(argv)
  except BaseException:  # pylint: disable=broad-exception-caught
    if distributed.process_count() == 1:
      raise
    traceback.print_exc()
    status = 1
  if status and distributed.process_count() > 1:
    # leave at once: a normal exit waits in jax.distributed's shutdown
    # barrier for processes that are themselves waiting on this one
    sys.stderr.flush()
    sys.stdout.flush()
    os._exit(status)  # pylint: disable=protected-access
  return status


def _main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)  # orbax logs every save at INFO
  config = _CONFIG.value
  try:
    settings = distributed.settings_from_env(
        _COORDINATOR.value, _NUM_PROCESSES.value, _PROCESS_ID.value)
    if _DISTRIBUTED.value or distributed.wanted(settings):
      distributed.initialize(**settings)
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
  if not distributed.is_writer():
    return 0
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
  name = ("visual-" if results.get("observation") == "pixels" else ""
          ) + config.dataset
  print(f"{name}: success_rate {results['success_rate']:.3f} "
        f"(95% CI {low:.3f}-{high:.3f}), per task {results['per_task']}, "
        f"{results['timings_s']['total']:.0f} s")
  workdir = os.path.abspath(_WORKDIR.value)
  print(f"results: {os.path.join(workdir, 'results.json')}")
  return 0


if __name__ == "__main__":
  app.run(main)
