"""Flax NNX networks, used through the functional split -> jit -> merge loop.

`init_network(module_fn, seed)` returns a `Network` (a static graphdef) and
its parameters as an `nnx.State` pytree; every jitted function in the project
takes the parameters explicitly and rebuilds the module with `net.bind`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from p2v_jax import initializers


@dataclasses.dataclass(frozen=True, eq=False)
class Network:
  """A module's static structure; `bind(params)` gives a callable module."""

  graphdef: nnx.GraphDef
  constants: nnx.State  # non-trained variables (input normalisation)

  def bind(self, params: nnx.State) -> nnx.Module:
    return nnx.merge(self.graphdef, params, self.constants)


def init_network(module_fn: Callable[[nnx.Rngs], nnx.Module],
                 seed: int) -> tuple[Network, nnx.State]:
  """Builds a module with `nnx.Rngs(seed)` and splits off its parameters."""
  module = module_fn(nnx.Rngs(seed))
  graphdef, params, constants = nnx.split(module, nnx.Param, ...)
  return Network(graphdef, constants), params


def count_params(params: nnx.State) -> int:
  return int(sum(np.prod(x.shape) for x in jax.tree_util.tree_leaves(params)))


class Normalizer(nnx.Module):
  """Fixed affine input normalisation, statistics computed from `obs`.

  The statistics are constants (nnx.Variable, not nnx.Param): not trained.
  """

  def __init__(self, mean: np.ndarray, std: np.ndarray):
    self.mean = nnx.Variable(jnp.asarray(mean, jnp.float32))
    self.inv_std = nnx.Variable(1.0 / jnp.maximum(
        jnp.asarray(std, jnp.float32), 1e-6))

  def __call__(self, x: jax.Array) -> jax.Array:
    """[..., D] -> [..., D]."""
    shape = (1,) * (x.ndim - 1) + (-1,)
    return ((x - self.mean[...].reshape(shape))
            * self.inv_std[...].reshape(shape))


class MLP(nnx.Module):
  """ReLU MLP; no activation after the last layer."""

  def __init__(self, sizes: Sequence[int], *, rngs: nnx.Rngs):
    self.layers = nnx.List([
        initializers.linear(a, b, rngs=rngs)
        for a, b in itertools.pairwise(sizes)])

  def __call__(self, x: jax.Array) -> jax.Array:
    for layer in self.layers[:-1]:
      x = jax.nn.relu(layer(x))
    return self.layers[-1](x)


class StatePairMetric(nnx.Module):
  """Local metric f(x, x') for state vectors (paper appendix A.1.1).

  A shared per-point embedding, then a concatenating MLP. The first layer of
  that MLP is linear in concat(e(x), e(x')), so it splits into
  `A e(x) + B e(x')`: `encode` computes both halves once per point and
  `pair_scores` adds them for every pair, so the per-pair cost is only the
  hidden layers.
  """

  def __init__(self, obs_dim: int, mean: np.ndarray, std: np.ndarray, *,
               embed: int = 64, hidden: Sequence[int] = (64, 64, 64),
               rngs: nnx.Rngs):
    self.normalize = Normalizer(mean, std)
    self.embed = initializers.linear(obs_dim, embed, rngs=rngs)
    self.first_query = initializers.linear(embed, hidden[0], rngs=rngs)
    self.first_key = initializers.linear(embed, hidden[0], use_bias=False,
                                         rngs=rngs)
    self.head = MLP(list(hidden) + [1], rngs=rngs)

  def encode(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """[B, D] -> (query half [B, H], key half [B, H])."""
    e = jax.nn.relu(self.embed(self.normalize(obs)))
    return self.first_query(e), self.first_key(e)

  def combine(self, query: jax.Array, key: jax.Array) -> jax.Array:
    """Scores from pre-encoded halves, broadcasting: [..., H] x [..., H] -> [...]."""
    return self.head(jax.nn.relu(query + key))[..., 0]

  def __call__(self, x: jax.Array, x_other: jax.Array) -> jax.Array:
    """[B, D], [B, D] -> [B] scores."""
    query, _ = self.encode(x)
    _, key = self.encode(x_other)
    return self.combine(query, key)

  def pair_flops(self) -> int:
    """Multiply-add FLOPs per scored pair once both halves are encoded."""
    flops = 2 * self.first_query.out_features  # add + relu
    for layer in self.head.layers:
      flops += 2 * layer.in_features * layer.out_features
    return flops


def fourier_features(x: jax.Array, octaves: int) -> jax.Array:
  """[..., D] -> [..., D * (1 + 2 * octaves)]: x, sin(2^k pi x), cos(...).

  Lets an MLP represent sharp changes (e.g. a cost-to-go kinking round a
  wall corner) that a plain ReLU MLP of a low-dimensional input smooths
  over.
  """
  if octaves == 0:
    return x
  freqs = jnp.pi * 2.0 ** jnp.arange(octaves, dtype=x.dtype)
  freqs = freqs.reshape((1,) * x.ndim + (octaves,))
  angles = (x[..., None] * freqs).reshape(*x.shape[:-1], -1)
  return jnp.concatenate([x, jnp.sin(angles), jnp.cos(angles)], axis=-1)


class StateEmbedding(nnx.Module):
  """Phi: state [B, D] -> embedding [B, latent] (paper appendix A.1.1)."""

  def __init__(self, obs_dim: int, mean: np.ndarray, std: np.ndarray, *,
               hidden: Sequence[int] = (256, 256), latent: int = 16,
               fourier_octaves: int = 0, rngs: nnx.Rngs):
    self.normalize = Normalizer(mean, std)
    self.fourier_octaves = fourier_octaves
    self.mlp = MLP([obs_dim * (1 + 2 * fourier_octaves), *hidden, latent],
                   rngs=rngs)

  def __call__(self, obs: jax.Array) -> jax.Array:
    return self.mlp(fourier_features(self.normalize(obs),
                                     self.fourier_octaves))


def space_to_depth(images: jax.Array, block: int) -> jax.Array:
  """[B, H, W, C] -> [B, H/block, W/block, C*block^2] (blocks as channels).

  On XLA's CPU backend a first convolution over 64x64 pixels dominates the
  cost; folding 4x4 blocks into channels makes it a cheap 16x16 one.
  """
  b, h, w, c = images.shape
  x = images.reshape(b, h // block, block, w // block, block, c)
  return x.transpose(0, 1, 3, 2, 4, 5).reshape(b, h // block, w // block,
                                               block * block * c)


def as_image_batch(obs: jax.Array) -> jax.Array:
  """uint8 [B, H, W] or [B, H, W, C] -> float32 [B, H, W, C] in [0, 1]."""
  x = obs.astype(jnp.float32) / 255.0
  return x[..., None] if x.ndim == 3 else x


class ConvEncoder(nnx.Module):
  """64x64 grey image -> [latent]: space-to-depth, 3 convs, 2 dense."""

  def __init__(self, in_channels: int = 1, *, block: int = 4,
               channels: Sequence[int] = (32, 32, 64), dense: int = 128,
               latent: int = 32, image_size: int = 64, rngs: nnx.Rngs):
    self.block = block
    c_in = in_channels * block * block
    strides = (1,) + (2,) * (len(channels) - 1)
    self.convs = nnx.List([
        initializers.conv(a, b, kernel_size=(3, 3), strides=(s, s),
                          padding="SAME", rngs=rngs)
        for a, b, s in zip((c_in, *channels[:-1]), channels, strides)])
    side = image_size // block // 2 ** (len(channels) - 1)
    self.dense = initializers.linear(side * side * channels[-1], dense,
                                     rngs=rngs)
    self.out = initializers.linear(dense, latent, rngs=rngs)

  def __call__(self, obs: jax.Array) -> jax.Array:
    """uint8 [B, 64, 64(, C)] -> float32 [B, latent]."""
    x = space_to_depth(as_image_batch(obs), self.block)
    for conv in self.convs:
      x = jax.nn.relu(conv(x))
    x = jax.nn.relu(self.dense(x.reshape(x.shape[0], -1)))
    return self.out(x)

  def flops_per_image(self, image_size: int = 64) -> int:
    side = image_size // self.block
    flops = 0
    for conv in self.convs:
      side //= conv.strides[0] if isinstance(conv.strides, tuple) else (
          conv.strides)
      k = conv.kernel_size[0] * conv.kernel_size[1]
      flops += 2 * side * side * k * conv.in_features * conv.out_features
    for layer in (self.dense, self.out):
      flops += 2 * layer.in_features * layer.out_features
    return flops


def _l2(a: jax.Array, b: jax.Array) -> jax.Array:
  """||a - b|| over the last axis, zero (finite) gradient at a = b."""
  sq = jnp.sum((a - b) ** 2, axis=-1)
  safe = jnp.where(sq > 0, sq, 1.0)
  return jnp.where(sq > 0, jnp.sqrt(safe), 0.0)


class SiameseMetric(nnx.Module):
  """f(x, x') = ||E(x) - E(x')||, E a shared conv encoder (paper §A.1.2's
  L2 variant). Scoring all pairs is a distance between embeddings."""

  def __init__(self, *, latent: int = 32, rngs: nnx.Rngs, **encoder_kw):
    self.encoder = ConvEncoder(latent=latent, rngs=rngs, **encoder_kw)

  def encode(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    z = self.encoder(obs)
    return z, z

  def combine(self, query: jax.Array, key: jax.Array) -> jax.Array:
    return _l2(query, key)

  def __call__(self, x: jax.Array, x_other: jax.Array) -> jax.Array:
    return _l2(self.encoder(x), self.encoder(x_other))

  def pair_flops(self) -> int:
    return 3 * self.encoder.out.out_features


class StackedConvMetric(nnx.Module):
  """f(x, x') from the two frames stacked as channels (paper §A.1.2).

  Every pair goes through the whole network, so all-pairs scoring is
  expensive; use it to rerank candidates (see neighbors.rerank).
  """

  def __init__(self, *, rngs: nnx.Rngs, **encoder_kw):
    self.trunk = ConvEncoder(in_channels=2, latent=1, rngs=rngs, **encoder_kw)

  def encode(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    return obs, obs

  def combine(self, query: jax.Array, key: jax.Array) -> jax.Array:
    """Broadcast [..., H, W] frames to pairs, stack, score: [...]."""
    shape = jnp.broadcast_shapes(query.shape, key.shape)
    q = jnp.broadcast_to(query, shape).reshape(-1, *shape[-2:])
    k = jnp.broadcast_to(key, shape).reshape(-1, *shape[-2:])
    return self(q, k).reshape(shape[:-2])

  def __call__(self, x: jax.Array, x_other: jax.Array) -> jax.Array:
    pair = jnp.stack([x, x_other], axis=-1)  # [B, H, W, 2] uint8
    return self.trunk(pair)[:, 0]

  def pair_flops(self) -> int:
    return self.trunk.flops_per_image()
