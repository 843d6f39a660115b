"""The VAE baseline's networks and per-example ELBO terms (see vae.py).

The original trained a ResNet-18 VAE with latent 2 and beta = 1 on the
maze images and planned greedily on the L2 distance between encoder means.
Here the encoder is our space-to-depth `ConvEncoder` (images) or an MLP
(states); the image decoder mirrors it with sub-pixel convolutions (conv,
then depth-to-space), keeping every convolution at 16x16 or below.

Likelihoods, per example, summed over pixels / dimensions:
- images (uint8 [N, H, W] or [N, H, W, C]): Bernoulli on x / 255 (default)
  or a Gaussian with fixed std on x / 255;
- states (float32 [N, D]): a Gaussian with fixed std on the normalised
  state (mean / std of the training frames).
The decoder adds a constant base (the logit of the mean training image, or
zero for normalised states), so the static background is free from step 0
and training spends its steps on what moves.

Two measures against posterior collapse, both needed on c_maze images
(measured: dropping either one, KL -> 0 and reconstructions stay the mean
image): the encoder's log-variance starts at -4, and the KL weight warms up
linearly to beta over the first third of training (vae.make_train_chunk).

The VAE sees only `obs`: no positions, no trajectory structure.
"""

from __future__ import annotations

from collections.abc import Sequence
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from p2v_jax import initializers
from p2v_jax import nets

LIKELIHOODS = ("bernoulli", "gaussian")


def depth_to_space(x: jax.Array, block: int) -> jax.Array:
  """[B, H, W, C*block^2] -> [B, H*block, W*block, C]; inverts
  `nets.space_to_depth`."""
  b, h, w, c = x.shape
  c_out = c // (block * block)
  x = x.reshape(b, h, w, block, block, c_out)
  return x.transpose(0, 1, 3, 2, 4, 5).reshape(b, h * block, w * block, c_out)


class ImageVAE(nnx.Module):
  """uint8 [B, S, S(, C)] <-> latent [B, L]; S divisible by 16.

  Encoder: `nets.ConvEncoder` with 2L outputs (mean, log-variance), the
  log-variance shifted by `logvar_offset` so the posterior starts narrow
  (std e^-2 = 0.14 at the default -4). Frames that differ in a few pixels
  give nearly equal encoder means at init; under unit-variance noise the
  decoder cannot read them and the latent collapses (KL -> 0; measured on
  c_maze even with a KL warm-up).
  Decoder: dense to [S/16, S/16, 64], two (conv, depth-to-space x2) stages
  to [S/4, S/4, 32], a conv to 16 C channels and depth-to-space x4.
  """

  def __init__(self, mean_image: np.ndarray, *, latent: int = 2,
               likelihood: str = "bernoulli", obs_std: float = 0.1,
               squeeze: bool = True, logvar_offset: float = -4.0,
               channels: Sequence[int] = (32, 32, 64), dense: int = 128,
               rngs: nnx.Rngs):
    if likelihood not in LIKELIHOODS:
      raise ValueError(f"likelihood must be one of {LIKELIHOODS}, got "
                       f"{likelihood!r}")
    mean_image = np.asarray(mean_image, np.float32)  # [S, S, C] in [0, 1]
    side, _, c = mean_image.shape
    if side % 16 or mean_image.shape[1] != side:
      raise ValueError(f"images must be square with a side divisible by 16, "
                       f"got {mean_image.shape[:2]}")
    self.latent = latent
    self.likelihood = likelihood
    self.obs_std = float(obs_std)
    self.image_channels = c
    self.squeeze = squeeze and c == 1  # output [B, S, S] like the input
    self.logvar_offset = float(logvar_offset)
    self.encoder = nets.ConvEncoder(
        in_channels=c, channels=channels, dense=dense, latent=2 * latent,
        image_size=side, rngs=rngs)
    self.low = side // 16
    top = channels[-1]
    self.dense = initializers.linear(latent, dense, rngs=rngs)
    self.expand = initializers.linear(dense, self.low * self.low * top,
                                      rngs=rngs)
    self.up = nnx.List([
        initializers.conv(a, 4 * b, kernel_size=(3, 3), padding="SAME",
                          rngs=rngs)
        for a, b in ((top, channels[1]), (channels[1], channels[0]))])
    self.out = initializers.conv(channels[0], 16 * c, kernel_size=(3, 3),
                        padding="SAME", rngs=rngs)
    if likelihood == "bernoulli":
      clipped = np.clip(mean_image, 1e-3, 1.0 - 1e-3)
      base = np.log(clipped) - np.log1p(-clipped)
    else:
      base = mean_image
    self.base = nnx.Variable(jnp.asarray(base))

  def encode(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """uint8 [B, S, S(, C)] -> (mean [B, L], log-variance [B, L])."""
    h = self.encoder(obs)
    return h[:, :self.latent], h[:, self.latent:] + self.logvar_offset

  def decode(self, z: jax.Array) -> jax.Array:
    """[B, L] -> float32 [B, S, S, C]: Bernoulli logits or Gaussian means."""
    h = jax.nn.relu(self.dense(z))
    h = jax.nn.relu(self.expand(h))
    h = h.reshape(z.shape[0], self.low, self.low, -1)
    for conv in self.up:
      h = jax.nn.relu(depth_to_space(conv(h), 2))
    return depth_to_space(self.out(h), 4) + self.base[...][None]

  def target(self, obs: jax.Array) -> jax.Array:
    """uint8 [B, S, S(, C)] -> float32 [B, S, S, C] in [0, 1]."""
    return nets.as_image_batch(obs)

  def recon_loss(self, decoded: jax.Array, target: jax.Array) -> jax.Array:
    """Negative log-likelihood of one image: [S, S, C] x [S, S, C] -> []."""
    if decoded.ndim != 3 or decoded.shape != target.shape:
      raise ValueError(f"expected two [S, S, C], got {decoded.shape}, "
                       f"{target.shape}")
    if self.likelihood == "bernoulli":
      return jnp.sum(bernoulli_nll(decoded, target))
    return _gaussian_nll(decoded, target, self.obs_std)

  def to_obs(self, decoded: jax.Array) -> jax.Array:
    """Decoder output [B, S, S, C] -> uint8 images (mean of the likelihood),
    [B, S, S] when the input images had no channel axis."""
    mean = (jax.nn.sigmoid(decoded) if self.likelihood == "bernoulli"
            else decoded)
    img = jnp.round(jnp.clip(mean, 0.0, 1.0) * 255.0).astype(jnp.uint8)
    return img[..., 0] if self.squeeze else img


class StateVAE(nnx.Module):
  """float32 [B, D] <-> latent [B, L]: MLP encoder and decoder on the
  normalised state; Gaussian likelihood with fixed std `obs_std`."""

  def __init__(self, mean: np.ndarray, std: np.ndarray, *, latent: int = 2,
               obs_std: float = 0.1, logvar_offset: float = -4.0,
               hidden: Sequence[int] = (128, 128), rngs: nnx.Rngs):
    d = int(np.asarray(mean).shape[0])
    self.latent = latent
    self.likelihood = "gaussian"
    self.obs_std = float(obs_std)
    self.logvar_offset = float(logvar_offset)
    self.normalize = nets.Normalizer(mean, std)
    self.encoder = nets.MLP([d, *hidden, 2 * latent], rngs=rngs)
    self.decoder = nets.MLP([latent, *hidden[::-1], d], rngs=rngs)

  def encode(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """[B, D] -> (mean [B, L], log-variance [B, L])."""
    h = self.encoder(self.normalize(obs))
    return h[:, :self.latent], h[:, self.latent:] + self.logvar_offset

  def decode(self, z: jax.Array) -> jax.Array:
    """[B, L] -> [B, D] means of the normalised state."""
    return self.decoder(z)

  def target(self, obs: jax.Array) -> jax.Array:
    return self.normalize(obs)

  def recon_loss(self, decoded: jax.Array, target: jax.Array) -> jax.Array:
    """Negative log-likelihood of one state: [D] x [D] -> []."""
    if decoded.ndim != 1 or decoded.shape != target.shape:
      raise ValueError(f"expected two [D], got {decoded.shape}, "
                       f"{target.shape}")
    return _gaussian_nll(decoded, target, self.obs_std)

  def to_obs(self, decoded: jax.Array) -> jax.Array:
    """Normalised means [B, D] -> float32 states [B, D]."""
    return (decoded / self.normalize.inv_std[...][None]
            + self.normalize.mean[...][None])


@jax.custom_vjp
def bernoulli_nll(logits: jax.Array, target: jax.Array) -> jax.Array:
  """Elementwise -log p(target | sigmoid(logits)), target in [0, 1]; any
  matching shapes -> the same shape. The same values as
  optax.sigmoid_binary_cross_entropy, in the stable form
  max(x, 0) - x t + log1p(exp(-|x|)).

  Why hand-written: the image VAE evaluates this on 4096 pixels per image
  per step, and XLA:CPU's exp / log1p are costly. The forward pass shares
  one exp(-|x|) with the backward pass, whose gradient is the closed form
  sigmoid(x) - t, with no transcendental of its own. Measured on 2 CPU
  cores: a training step of the 64x64 image VAE takes 0.72 of its time
  with optax's version. Being a `jax.custom_vjp`, it differentiates in
  reverse mode only (grad, vjp).
  """
  return _bernoulli_nll_fwd(logits, target)[0]


def _bernoulli_nll_fwd(logits, target):
  e = jnp.exp(-jnp.abs(logits))
  loss = jnp.maximum(logits, 0.0) - logits * target + jnp.log1p(e)
  return loss, (logits, target, e)


def _bernoulli_nll_bwd(residuals, g):
  logits, target, e = residuals
  sigmoid = jnp.where(logits >= 0.0, 1.0, e) / (1.0 + e)
  return g * (sigmoid - target), -g * logits


bernoulli_nll.defvjp(_bernoulli_nll_fwd, _bernoulli_nll_bwd)


def _gaussian_nll(mean: jax.Array, target: jax.Array,
                  std: float) -> jax.Array:
  """Summed over all axes: 0.5 ((x - mu) / std)^2 + log(std sqrt(2 pi))."""
  z = (target - mean) / std
  const = math.log(std) + 0.5 * math.log(2.0 * math.pi)
  return jnp.sum(0.5 * z * z + const)


def gaussian_kl(mean: jax.Array, logvar: jax.Array) -> jax.Array:
  """KL(N(mean, exp(logvar)) || N(0, I)) of one example: [L] x [L] -> []."""
  if mean.ndim != 1 or logvar.shape != mean.shape:
    raise ValueError(f"expected two [L], got {mean.shape}, {logvar.shape}")
  return 0.5 * jnp.sum(mean**2 + jnp.exp(logvar) - logvar - 1.0)


def example_terms(model, decoded: jax.Array, target: jax.Array,
                  mean: jax.Array, logvar: jax.Array
                  ) -> tuple[jax.Array, jax.Array]:
  """(reconstruction NLL [], KL []) of one example; vmap over the batch."""
  return model.recon_loss(decoded, target), gaussian_kl(mean, logvar)


def batch_terms(model, obs: jax.Array, key: jax.Array | None,
                noise: jax.Array | None = None
                ) -> tuple[jax.Array, jax.Array]:
  """Per-example (recon [B], kl [B]); `key=None` and no `noise` decodes
  the mean; `noise` [B, L]: the standard normal draws themselves."""
  mean, logvar = model.encode(obs)
  z = mean
  if key is not None:
    noise = jax.random.normal(key, mean.shape)
  if noise is not None:
    z = mean + jnp.exp(0.5 * logvar) * noise
  decoded = model.decode(z)
  return jax.vmap(lambda *a: example_terms(model, *a))(
      decoded, model.target(obs), mean, logvar)


def bind(net: nets.Network, variables: tuple[nnx.State, nnx.State]):
  """The module from `(params, constants)`. Jitted functions take the
  constants (normalisation, the decoder's base image) as an argument rather
  than baking them in, so runs of the same shapes share compiled code (and
  the persistent compilation cache)."""
  params, constants = variables
  return nnx.merge(net.graphdef, params, constants)
