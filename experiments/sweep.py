r"""Runs navigation configs over several seeds and tabulates clean-v1 results.

  python -m experiments.sweep --configs=open_room_state,table_state,c_maze_state \
      --seeds=0,1,2 --out=workdirs/sweep [--override=data.n_rollouts=100]
  python -m experiments.sweep --config_module=streetlearn --configs=small,medium \
      --seeds=0,1,2 --out=workdirs/streetlearn

Each (config, seed) runs in OUT/<config>[<tag>]/seed<k> (resumable: finished
runs are read back, not recomputed). Writes OUT/summary.json and prints a
markdown table of mean ± std over seeds.
"""

import os

from absl import app
from absl import flags
from absl import logging

from p2v_jax import files
from p2v_jax.data.sources import make_dataset, make_heldout
import importlib
from p2v_jax import pipeline
from p2v_jax.paper import seed_sweeps as sweep_lib

_CONFIGS = flags.DEFINE_list("configs", ["c_maze_state"],
                             "get_config args of --config_module.")
_MODULE = flags.DEFINE_enum("config_module", "nav",
                            ["nav", "rope", "streetlearn"],
                            "experiments/configs/<module>.py")
_SEEDS = flags.DEFINE_list("seeds", ["0", "1", "2"], "Training seeds.")
_OUT = flags.DEFINE_string("out", None, "Output folder.")
_OVERRIDE = flags.DEFINE_multi_string(
    "override", [], "dotted.key=value applied to every config.")
_TAG = flags.DEFINE_string("tag", "", "Suffix of the per-config folders.")
flags.mark_flags_as_required(["out"])

def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  rows = []
  configs = importlib.import_module(f"experiments.configs.{_MODULE.value}")
  for arg in _CONFIGS.value:
    for seed in map(int, _SEEDS.value):
      config = configs.get_config(arg)
      config.seed = seed
      config.quiet = True
      sweep_lib.apply_overrides(config, _OVERRIDE.value)
      name = (arg or _MODULE.value).replace(",", "_")
      workdir = os.path.join(_OUT.value, name + _TAG.value, f"seed{seed}")
      results = sweep_lib.read_results(workdir)
      if results is None:
        results = pipeline.train_and_evaluate(
            config, workdir, make_dataset, make_heldout=make_heldout)

      rows.append(dict(results, config=name, tag=_TAG.value))
      print(f"{name}{_TAG.value} seed {seed}: success "
            f"{results['success_rate']:.3f} path_ratio "
            f"{results['path_ratio']:.3f} total "
            f"{results['timings_s']['total']:.1f}s", flush=True)
  summary = sweep_lib.summarize(rows)
  os.makedirs(_OUT.value, exist_ok=True)
  path = os.path.join(_OUT.value, f"summary{_TAG.value}.json")
  files.write_json(path, {"rows": rows, "summary": summary})
  print(sweep_lib.markdown(summary, _OVERRIDE.value))
  return 0

if __name__ == "__main__":
  app.run(main)
