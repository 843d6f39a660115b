"""flax's default initialisers, the same bits, compiled once per size class.

flax draws each `nnx.Linear` / `nnx.Conv` kernel with `lecun_normal`: an
eager `jax.random.truncated_normal` jitted for that kernel's shape, which
XLA:CPU takes 0.25-1.5 s to compile (the threefry rounds), so a conv net of
ten layers spent several seconds compiling its initialisation before its
first step (measured: docs/results/suite_time/init_compile.txt).

With JAX's default partitionable threefry, element i of a draw depends only
on the key and i, so the first n draws of a longer flat draw are the draws
of shape [n], in row-major order. `lecun_normal` here draws a power-of-two
length (at least `MIN_DRAW`) and keeps the first n: one compile per size
class, shared by every shape in it, and the same kernel bit for bit
(tests/test_initializers.py compares it with flax's on many shapes). Where
that property is not known to hold (threefry not partitionable, another
PRNG, another dtype) it calls flax's initialiser.

`linear` and `conv` build the flax layers with these initialisers (biases
are zeros, put on the device without a compiled broadcast).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

_FLAX_LECUN_NORMAL = nnx.initializers.lecun_normal()
_TRUNCATED_NORMAL_STD = .87962566103423978  # of N(0, 1) truncated to (-2, 2)
# the smallest draw: every kernel of the default networks fits (the largest
# is 1 024 x 128), so they share one compile; a draw of 2^17 takes ~2 ms
MIN_DRAW = 1 << 17


@functools.partial(jax.jit, static_argnums=1)
def _scaled_draws(key: jax.Array, length: int,
                  stddev: jax.Array) -> jax.Array:
  """float32 [length]: truncated-normal draws on (-2, 2) times `stddev`."""
  return jax.random.truncated_normal(key, -2, 2, (length,),
                                     jnp.float32) * stddev


def _prefix_stable(key: jax.Array) -> bool:
  if not jax.config.jax_threefry_partitionable:
    return False
  if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
    return str(jax.random.key_impl(key)) == "threefry2x32"
  return key.shape == (2,) and key.dtype == jnp.uint32  # a raw threefry key


def lecun_normal(key: jax.Array, shape, dtype=jnp.float32) -> jax.Array:
  """`nnx.initializers.lecun_normal()(key, shape, dtype)`, bit for bit:
  truncated normal with variance 1 / fan_in, fan_in = prod(shape[:-1])."""
  shape = tuple(int(d) for d in shape)
  if (jnp.dtype(dtype) != jnp.float32 or len(shape) < 2
      or not _prefix_stable(key)):
    return _FLAX_LECUN_NORMAL(key, shape, dtype)
  n = math.prod(shape)
  fan_in = n // shape[-1] if shape[-1] else 0
  if n == 0 or fan_in == 0:
    return _FLAX_LECUN_NORMAL(key, shape, dtype)
  # flax's arithmetic, in the same float32 ops
  variance = jnp.array(1.0 / fan_in, dtype=jnp.float32)
  stddev = jnp.sqrt(variance) / jnp.array(_TRUNCATED_NORMAL_STD, jnp.float32)
  length = max(MIN_DRAW, 1 << (n - 1).bit_length())  # a power of two >= n
  draws = np.asarray(_scaled_draws(key, length, stddev))
  return jax.device_put(draws[:n].reshape(shape))  # jnp.asarray compiles


def zeros(key: jax.Array, shape, dtype=jnp.float32) -> jax.Array:
  """`nnx.initializers.zeros_init()`, without a compile per shape."""
  del key
  return jax.device_put(np.zeros(shape, jnp.dtype(dtype)))


def linear(in_features: int, out_features: int, *, rngs: nnx.Rngs,
           **kwargs) -> nnx.Linear:
  """`nnx.Linear` with flax's default initialisers, compiled once a size
  class (`lecun_normal`, `zeros`)."""
  return nnx.Linear(in_features, out_features, kernel_init=lecun_normal,
                    bias_init=zeros, rngs=rngs, **kwargs)


def conv(in_features: int, out_features: int, *, rngs: nnx.Rngs,
         **kwargs) -> nnx.Conv:
  """`nnx.Conv` with flax's default initialisers (see `linear`)."""
  return nnx.Conv(in_features, out_features, kernel_init=lecun_normal,
                  bias_init=zeros, rngs=rngs, **kwargs)
