r"""A short check of the accelerator path: the C-maze state pipeline (smoke
size) on JAX's default backend, with what that backend is.

  pip install -e ".[cuda]"            # CUDA 12 JAX wheels, same version
  python -m experiments.device_check [--out=F.json] [--workdir=DIR]

Prints one JSON object: the backend and its devices, the run's stage
timings and compile seconds, its success rate and the local metric's
held-out accuracy; exits 1 when the run's success is below --min_success
(default 0.8; the smoke run reaches about 0.98 on CPU). On a GPU machine
the same command runs every jitted stage there; on CPU it is the same
pipeline the tests run.
"""

import json
import sys
import tempfile

from absl import app
from absl import flags
from absl import logging

_OUT = flags.DEFINE_string("out", "", "Also write the JSON here.")
_WORKDIR = flags.DEFINE_string("workdir", "",
                               "Run folder (default: a temporary one).")
_MIN_SUCCESS = flags.DEFINE_float("min_success", 0.8,
                                  "Lowest success rate that passes.")


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  # pylint: disable=import-outside-toplevel
  import jax
  from experiments.configs import nav
  from p2v_jax import files
  from p2v_jax import pipeline
  from p2v_jax.data.sources import make_dataset
  config = nav.get_config("c_maze_state,smoke")
  config.figures = False
  config.quiet = True
  with tempfile.TemporaryDirectory() as tmp:
    results = pipeline.train_and_evaluate(config, _WORKDIR.value or tmp,
                                          make_dataset)
  report = {
      "backend": jax.default_backend(),
      "devices": [f"{d.platform}:{d.device_kind}" for d in jax.devices()],
      "jax": jax.__version__,
      "success_rate": results["success_rate"],
      "local_metric_accuracy": results["local_metric"]["accuracy"],
      "timings_s": results["timings_s"],
      "compile_s": results["compile"],
  }
  text = json.dumps(report, indent=2)
  print(text)
  if _OUT.value:
    files.write_text(_OUT.value, text + "\n")
  if results["success_rate"] < _MIN_SUCCESS.value:
    print(f"error: success {results['success_rate']:.3f} is below "
          f"{_MIN_SUCCESS.value}", file=sys.stderr)
    return 1
  return 0


if __name__ == "__main__":
  app.run(main)
