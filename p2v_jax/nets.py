"""Flax NNX networks, used through the functional split -> jit -> merge loop.

`init_network(module_fn, seed)` returns a `Network` (a static graphdef) and
its parameters as an `nnx.State` pytree; every jitted function in the project
takes the parameters explicitly and rebuilds the module with `net.bind`.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx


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
        nnx.Linear(a, b, rngs=rngs) for a, b in zip(sizes[:-1], sizes[1:])])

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
    self.embed = nnx.Linear(obs_dim, embed, rngs=rngs)
    self.first_query = nnx.Linear(embed, hidden[0], rngs=rngs)
    self.first_key = nnx.Linear(embed, hidden[0], use_bias=False, rngs=rngs)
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
