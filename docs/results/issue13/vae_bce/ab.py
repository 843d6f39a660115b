"""Image VAE step time: optax's Bernoulli NLL against vae_nets.bernoulli_nll.

One variant per process (the jitted train chunk is cached per process), run
in turn by ab.sh. Frames: 2000 random uint8 64x64 (the timing does not
depend on the pixels); compile is excluded (VaeResult.steps_per_s).

  python docs/results/issue13/vae_bce/ab.py optax|custom STEPS
prints one JSON line.
"""

import json
import sys

import numpy as np
import optax

from p2v_jax.baselines import vae
from p2v_jax.baselines import vae_nets

variant, steps = sys.argv[1], int(sys.argv[2])
if variant == "optax":
  vae_nets.bernoulli_nll = optax.sigmoid_binary_cross_entropy
elif variant != "custom":
  raise SystemExit(f"unknown variant {variant!r}: optax or custom")
obs = np.random.default_rng(0).integers(0, 256, (2000, 64, 64), np.uint8)
result = vae.train_vae(obs, steps=steps, seed=0)
print(json.dumps({"variant": variant, "steps": result.steps,
                  "ms_per_step": 1000.0 / result.steps_per_s,
                  "heldout_recon": result.metrics["recon_loss"],
                  "heldout_kl": result.metrics["kl"]}))
