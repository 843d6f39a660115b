r"""The VAE baseline's held-out loss against training steps (BUILD.md).

  python -m experiments.vae_convergence \
      --config=experiments/configs/nav.py:c_maze_image \
      --steps=1200,2400,4800,9600 --out=DIR

Generates the config's dataset (seed `--config.seed`), trains one VAE per
step count as the pipeline's baseline is trained, and writes
DIR/vae_convergence.json (rows and the plateau) and DIR/vae_convergence.png.
Started again with the same command it keeps the rows already written.
"""

import os
import sys

from absl import app
from absl import flags
from absl import logging
from ml_collections import config_flags

from p2v_jax.data.dataset import DataError

_CONFIG = config_flags.DEFINE_config_file("config", None, "Config file.",
                                          lock_config=True)
_STEPS = flags.DEFINE_list("steps", ["1200", "2400", "4800", "9600"],
                           "VAE training lengths.")
_TOLERANCE = flags.DEFINE_float(
    "tolerance", 0.01, "Plateau: within this fraction of every longer run.")
_OUT = flags.DEFINE_string("out", None, "Output folder.")
flags.mark_flags_as_required(["config", "out"])


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  # pylint: disable=import-outside-toplevel
  from p2v_jax import files
  from p2v_jax.baselines import vae_convergence
  from p2v_jax.data.sources import make_dataset
  from p2v_jax.plots import figures
  config = _CONFIG.value
  try:
    steps = [int(s) for s in _STEPS.value]
    ds = make_dataset(config)
    if not ds.is_image:
      raise ValueError(f"{config.get('layout')}: the VAE convergence sweep "
                       "is for image datasets")
    os.makedirs(_OUT.value, exist_ok=True)
    path = os.path.join(_OUT.value, "vae_convergence.json")
    rows = vae_convergence.sweep_steps(ds.obs, steps,
                                       latent=config.eval.vae_latent,
                                       seed=config.seed, path=path)
  except (DataError, ValueError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 1
  plateau = vae_convergence.plateau_steps(rows, _TOLERANCE.value)
  files.write_json(path, {"latent": config.eval.vae_latent,
                          "seed": config.seed, "rows": rows,
                          "tolerance": _TOLERANCE.value,
                          "plateau_steps": plateau,
                          **files.provenance(config)})
  figures.plot_vae_convergence(os.path.join(_OUT.value,
                                            "vae_convergence.png"),
                               rows, plateau)
  print(f"plateau at {plateau} steps; {path}")
  return 0


if __name__ == "__main__":
  app.run(main)
