"""The conv nets' steps with XLA:CPU's default convolutions (YNNPACK) and
with xla_options.CONV_PROGRAMS (Eigen's), interleaved in one process.

  python docs/results/issue13/conv_eigen/conv_steps.py [ROUNDS]

Times (median of 20 calls, ms) per round, for the image local metric's
encoder (c_maze image config: space-to-depth 8, channels 32/64, latent 32)
value-and-grad on 256 frames and its embedding of 1 024 frames, and the image
VAE's value-and-grad on a batch of 64, then the same programs' outputs side
by side (max relative difference).
"""
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from p2v_jax import nets, xla_options
from p2v_jax.baselines import vae, vae_nets

ROUNDS = int(sys.argv[1]) if len(sys.argv) > 1 else 3
rng = np.random.default_rng(0)
frames = (rng.random((2000, 64, 64)) < 0.1).astype(np.uint8) * 255

encoder = nets.ConvEncoder(block=8, channels=(32, 64), dense=128, latent=32,
                           rngs=nnx.Rngs(0))
enc_def, enc_params = nnx.split(encoder)


def lm_loss(params, x):
  z = nnx.merge(enc_def, params)(x)
  return jnp.mean((z[:128] - z[128:]) ** 2)


def lm_embed(params, x):
  return nnx.merge(enc_def, params)(x)


_, vae_net, vae_params = vae._build(frames, np.arange(2000), 2, None, None, 0)
constants = vae_net.constants


def vae_loss(params, batch, key):
  recon, kl = vae_nets.batch_terms(
      vae_nets.bind(vae_net, (params, constants)), batch, key)
  return jnp.mean(recon + kl)


programs = {
    "local metric grad, 256 frames": (jax.value_and_grad(lm_loss),
                                      (enc_params, jnp.asarray(frames[:256]))),
    "local metric embed, 1024 frames": (lm_embed,
                                        (enc_params, jnp.asarray(frames[:1024]))),
    "VAE grad, batch 64": (jax.value_and_grad(vae_loss),
                           (vae_params, jnp.asarray(frames[:64]),
                            jax.random.key(0))),
}
variants = {"default": {}, "CONV_PROGRAMS": dict(xla_options.CONV_PROGRAMS)}
compiled = {(p, v): jax.jit(fn, compiler_options=opts)
            for p, (fn, _) in programs.items() for v, opts in variants.items()}


def median_ms(fn, args, calls=20):
  jax.block_until_ready(fn(*args))
  times = []
  for _ in range(calls):
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    times.append(time.perf_counter() - start)
  return 1e3 * float(np.median(times))


print(f"jax {jax.__version__}, {jax.devices()[0].device_kind}")
for r in range(ROUNDS):
  for p, (_, args) in programs.items():
    ms = {v: median_ms(compiled[p, v], args) for v in variants}
    print(f"round {r + 1}  {p:34s} default {ms['default']:6.2f} ms   "
          f"CONV_PROGRAMS {ms['CONV_PROGRAMS']:6.2f} ms   "
          f"ratio {ms['CONV_PROGRAMS'] / ms['default']:.2f}", flush=True)
for p, (_, args) in programs.items():
  a = jax.tree_util.tree_leaves(compiled[p, "default"](*args))
  b = jax.tree_util.tree_leaves(compiled[p, "CONV_PROGRAMS"](*args))
  # over all outputs (one leaf, the encoder's last bias, has a gradient of
  # zero up to rounding: the pair differences cancel it)
  diff = max(float(np.max(np.abs(np.asarray(x) - np.asarray(y))))
             for x, y in zip(a, b))
  scale = max(float(np.max(np.abs(np.asarray(x)))) for x in a)
  print(f"{p:34s} outputs: max |difference| / max |output| {diff / scale:.1e}")
