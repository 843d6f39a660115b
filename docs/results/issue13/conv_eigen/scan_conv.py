"""Five SGD steps of a conv encoder (the VAE's: space-to-depth 4, channels
32/32/64, 512 frames) as a lax.scan and as a Python loop inside one jit,
with XLA:CPU's default convolutions and with xla_options.CONV_PROGRAMS.

  python docs/results/issue13/conv_eigen/scan_conv.py
"""
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from p2v_jax import nets, xla_options

encoder = nets.ConvEncoder(block=4, channels=(32, 32, 64), dense=128,
                           latent=64, rngs=nnx.Rngs(0))
graphdef, params = nnx.split(encoder)
frames = jnp.asarray((np.random.default_rng(0).random((512, 64, 64)) < .1)
                     .astype(np.uint8) * 255)


def step(p, _):
  grads = jax.grad(lambda p: jnp.mean(nnx.merge(graphdef, p)(frames) ** 2))(p)
  return jax.tree_util.tree_map(lambda a, b: a - 1e-3 * b, p, grads), None


def scanned(p):
  return jax.lax.scan(step, p, None, length=5)[0]


def looped(p):
  for _ in range(5):
    p, _ = step(p, None)
  return p


for label, options in (("default", {}),
                       ("CONV_PROGRAMS", dict(xla_options.CONV_PROGRAMS))):
  for name, fn in (("scan", scanned), ("loop", looped)):
    jitted = jax.jit(fn, compiler_options=options)
    start = time.perf_counter()
    jax.block_until_ready(jitted(params))
    first = time.perf_counter() - start
    times = []
    for _ in range(3):
      start = time.perf_counter()
      jax.block_until_ready(jitted(params))
      times.append(time.perf_counter() - start)
    print(f"{label} {name} first {first:.2f} s, then "
          f"{np.median(times):.3f} s per 5 steps", flush=True)
