"""VAE baseline (paper §5 baselines): the encoder mean is Phi.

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
linearly to beta over the first third of training.

The VAE sees only `obs`: no positions, no trajectory structure.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx, struct

from p2v_jax import nets

LIKELIHOODS = ("bernoulli", "gaussian")
METRIC_KEYS = ("recon_loss", "kl", "elbo")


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
    self.dense = nnx.Linear(latent, dense, rngs=rngs)
    self.expand = nnx.Linear(dense, self.low * self.low * top, rngs=rngs)
    self.up = nnx.List([
        nnx.Conv(a, 4 * b, kernel_size=(3, 3), padding="SAME", rngs=rngs)
        for a, b in ((top, channels[1]), (channels[1], channels[0]))])
    self.out = nnx.Conv(channels[0], 16 * c, kernel_size=(3, 3),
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
      return jnp.sum(optax.sigmoid_binary_cross_entropy(decoded, target))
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


def batch_terms(model, obs: jax.Array, key: jax.Array | None
                ) -> tuple[jax.Array, jax.Array]:
  """Per-example (recon [B], kl [B]); `key=None` decodes the mean."""
  mean, logvar = model.encode(obs)
  z = mean
  if key is not None:
    z = mean + jnp.exp(0.5 * logvar) * jax.random.normal(key, mean.shape)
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


@struct.dataclass
class VaeState:
  params: nnx.State
  opt_state: optax.OptState
  key: jax.Array  # typed PRNG key, key(seed)
  step: jax.Array  # int32 []


def make_train_chunk(net: nets.Network, optimizer: optax.GradientTransformation,
                     *, batch_size: int, steps_per_call: int, beta: float,
                     kl_warmup_steps: int, unroll: bool):
  """Returns jitted `chunk(state, constants, obs, train_idx)
  -> (state, metrics)`, state donated.

  Step s draws its batch and its reparameterisation noise from
  `fold_in(state.key, s)`, so results do not depend on the chunking.
  The KL weight rises linearly from 0 to `beta` over the first
  `kl_warmup_steps` steps and stays there: with beta = 1 from step 0 the
  latent of c_maze images collapses (KL -> 0) before the decoder learns to
  use it.
  `unroll=True` writes the steps out as a Python loop inside the one jit
  (XLA-CPU runs convolutions inside a while loop ~30x slower); otherwise
  the steps are a `lax.scan`.
  """
  def loss_fn(params, constants, obs, key, beta_t):
    recon, kl = batch_terms(bind(net, (params, constants)), obs, key)
    loss = jnp.mean(recon + beta_t * kl)
    return loss, (jnp.mean(recon), jnp.mean(kl))

  def one_step(state: VaeState, constants, obs: jax.Array,
               train_idx: jax.Array):
    k_batch, k_noise = jax.random.split(
        jax.random.fold_in(state.key, state.step))
    idx = jax.random.choice(k_batch, train_idx, (batch_size,))
    beta_t = beta * jnp.minimum(
        1.0, (state.step + 1).astype(jnp.float32) / max(kl_warmup_steps, 1))
    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(
        state.params, constants, obs[idx], k_noise, beta_t)
    updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
    state = state.replace(params=optax.apply_updates(state.params, updates),
                          opt_state=opt_state, step=state.step + 1)
    return state, jnp.stack([loss, *aux])

  def chunk(state: VaeState, constants, obs: jax.Array,
            train_idx: jax.Array):
    if unroll:
      rows = []
      for _ in range(steps_per_call):
        state, row = one_step(state, constants, obs, train_idx)
        rows.append(row)
      rows = jnp.stack(rows)
    else:
      state, rows = jax.lax.scan(
          lambda s, _: one_step(s, constants, obs, train_idx), state, None,
          length=steps_per_call)
    mean = jnp.mean(rows, axis=0)
    return state, {"vae/loss": mean[0], "vae/recon_loss": mean[1],
                   "vae/kl": mean[2]}

  return jax.jit(chunk, donate_argnums=0)


@dataclasses.dataclass(frozen=True, eq=False)
class VaeResult:
  """A trained VAE.

  Attributes:
    net, params: the model (`net.bind(params)` is an ImageVAE / StateVAE).
    The jitted `*_fn` take `variables` = (params, net.constants) first.
    kind: 'image' or 'state'.
    metrics: held-out {'recon_loss' (NLL per pixel or per state dimension,
      decoding the encoder mean), 'kl' (nats per example), 'elbo' (nats per
      example, -(summed NLL + KL))}.
    init_metrics: the same at initialisation.
    obs_shape: the shape of one observation, e.g. (64, 64) or (D,).
    holdout_idx: int [M] indices of the held-out frames.
    steps, train_time_s, steps_per_s: what training did.
  """

  net: nets.Network
  params: nnx.State
  kind: str
  metrics: dict[str, float]
  init_metrics: dict[str, float]
  obs_shape: tuple[int, ...]
  holdout_idx: np.ndarray
  steps: int
  train_time_s: float
  steps_per_s: float
  encode_fn: Callable = dataclasses.field(repr=False)
  reconstruct_fn: Callable = dataclasses.field(repr=False)
  decode_fn: Callable = dataclasses.field(repr=False)

  def encode_mean(self, obs_batch: Any) -> jax.Array:
    """obs [B, ...] -> float32 [B, latent] encoder means (jitted)."""
    return self.encode_fn(self.variables, jnp.asarray(obs_batch))

  @property
  def variables(self) -> tuple[nnx.State, nnx.State]:
    return self.params, self.net.constants

  @property
  def latent(self) -> int:
    return self.net.bind(self.params).latent


def _build(obs: np.ndarray, train_idx: np.ndarray, latent: int,
           likelihood: str | None, obs_std: float | None, seed: int):
  if obs.dtype == np.uint8 and obs.ndim in (3, 4):
    kind = "image"
    likelihood = likelihood or "bernoulli"
    std = 0.1 if obs_std is None else obs_std
    images = obs[train_idx]
    images = images[..., None] if images.ndim == 3 else images
    mean_image = images.mean(axis=0, dtype=np.float64) / 255.0

    def module_fn(rngs):
      return ImageVAE(mean_image, latent=latent, likelihood=likelihood,
                      obs_std=std, squeeze=obs.ndim == 3, rngs=rngs)
  elif obs.dtype == np.float32 and obs.ndim == 2:
    kind = "state"
    if likelihood not in (None, "gaussian"):
      raise ValueError("states use the Gaussian likelihood")
    std = 0.1 if obs_std is None else obs_std
    states = obs[train_idx]
    mean, sd = states.mean(axis=0), states.std(axis=0)

    def module_fn(rngs):
      return StateVAE(mean, sd, latent=latent, obs_std=std, rngs=rngs)
  else:
    raise ValueError(f"obs must be uint8 [N, H, W(, C)] images or float32 "
                     f"[N, D] states, got {obs.dtype} {obs.shape}")
  net, params = nets.init_network(module_fn, seed)
  return kind, net, params


def _chunked(fn: Callable, variables, obs: np.ndarray,
             chunk: int) -> np.ndarray:
  """Applies jitted `fn(variables, obs[C, ...])` in chunks of exactly C rows
  (the last one padded with copies of row 0), concatenated."""
  n = obs.shape[0]
  out = []
  for lo in range(0, n, chunk):
    part = obs[lo:lo + chunk]
    pad = chunk - part.shape[0]
    if pad:
      part = np.concatenate([part, np.repeat(obs[:1], pad, axis=0)])
    out.append(np.asarray(fn(variables, jnp.asarray(part)))[:chunk - pad])
  if not out:
    shape = jax.eval_shape(fn, variables, jax.ShapeDtypeStruct(
        (chunk, *obs.shape[1:]), obs.dtype))
    return np.zeros((0, *shape.shape[1:]), shape.dtype)
  return np.concatenate(out)


def _evaluate(variables, obs: np.ndarray, idx: np.ndarray, chunk: int,
              eval_fn: Callable) -> dict[str, float]:
  """Held-out metrics, decoding the encoder mean (no sampling noise)."""
  terms = _chunked(eval_fn, variables, obs[idx], chunk)  # [M, 2]
  recon, kl = terms[:, 0].astype(np.float64), terms[:, 1].astype(np.float64)
  per = int(np.prod(obs.shape[1:]))
  return {"recon_loss": float(recon.mean() / per), "kl": float(kl.mean()),
          "elbo": float(-(recon + kl).mean())}


def default_steps(obs: np.ndarray) -> int:
  """Images: 1200 steps; states: 3000.

  Measured at 64x64, batch 64: 0.057 CPU-seconds per step (XLA-CPU), so
  1200 steps are ~70 CPU-s, under a minute of wall time on 2 free cores
  with the ~10 CPU-s of initialisation and compilation. A state VAE takes
  a few seconds.
  """
  return 1200 if obs.dtype == np.uint8 else 3000


def train_vae(obs: np.ndarray, *, latent: int = 2, steps: int | None = None,
              batch_size: int | None = None, learning_rate: float = 1e-3,
              beta: float = 1.0, seed: int = 0,
              steps_per_call: int | None = None,
              likelihood: str | None = None, obs_std: float | None = None,
              kl_warmup_steps: int | None = None,
              holdout_fraction: float = 0.1, eval_chunk: int = 512,
              log_fn: Callable[[int, dict[str, float]], Any] | None = None
              ) -> VaeResult:
  """Trains a VAE on `obs` alone (no positions, no trajectories).

  Args:
    obs: uint8 [N, H, W] or [N, H, W, C] images (H = W, divisible by 16) or
      float32 [N, D] states.
    latent: latent size L (the paper's baseline: 2).
    steps: Adam steps; default `default_steps(obs)`, rounded up to a whole
      number of chunks.
    batch_size: default 64 (images) / 256 (states).
    beta: weight of the KL term (1: the plain ELBO).
    kl_warmup_steps: the KL weight rises linearly from 0 to `beta` over
      these first steps; default a third of `steps`. Held-out metrics are
      always the plain ELBO terms.
    seed: parameters, the held-out split, batches and noise all follow it.
    steps_per_call: steps per jitted chunk; default 5 (images: unrolled,
      and each unrolled step adds ~1 s of compile) / 500 (states,
      `lax.scan`).
    likelihood: images 'bernoulli' (default) or 'gaussian'; states
      'gaussian' only.
    obs_std: std of the Gaussian likelihood (on x / 255, or on the
      normalised state); default 0.1.
    holdout_fraction: the share of frames (chosen at random with `seed`)
      kept out of training and used for `metrics`.
    log_fn: called as `log_fn(step, {'vae/loss', 'vae/recon_loss',
      'vae/kl'})` after every chunk, with host floats (training means).

  Returns:
    A VaeResult. Raises FloatingPointError on a non-finite training loss
    and ValueError on non-finite or malformed `obs`.
  """
  obs = np.asarray(obs)
  if obs.dtype != np.uint8:
    if not np.issubdtype(obs.dtype, np.floating):
      raise ValueError(f"states must be floating point, got {obs.dtype}")
    if not np.all(np.isfinite(obs)):
      bad = np.flatnonzero(~np.all(np.isfinite(obs.reshape(len(obs), -1)),
                                   axis=1))
      raise ValueError(f"obs has non-finite values in {bad.size} rows "
                       f"(first: {bad[:5].tolist()})")
    obs = obs.astype(np.float32)
  n = obs.shape[0]
  n_hold = int(round(n * holdout_fraction))
  if n - n_hold < 1 or n_hold < 1:
    raise ValueError(f"need frames for both training and held-out, got N={n}")
  perm = np.random.default_rng(seed).permutation(n)
  holdout_idx, train_idx = np.sort(perm[:n_hold]), np.sort(perm[n_hold:])
  kind, net, params = _build(obs, train_idx, latent, likelihood, obs_std, seed)
  image = kind == "image"
  batch_size = batch_size or (64 if image else 256)
  steps_per_call = steps_per_call or (5 if image else 500)
  steps = default_steps(obs) if steps is None else steps
  calls = max(1, -(-steps // steps_per_call))
  if kl_warmup_steps is None:
    kl_warmup_steps = calls * steps_per_call // 3

  encode_fn = jax.jit(lambda v, x: bind(net, v).encode(x)[0])
  eval_fn = jax.jit(lambda v, x: jnp.stack(
      batch_terms(bind(net, v), x, None), axis=-1))

  def reconstruct(v, x):
    model = bind(net, v)
    return model.to_obs(model.decode(model.encode(x)[0]))

  def decode(v, z):
    model = bind(net, v)
    return model.to_obs(model.decode(z))

  eval_chunk = min(eval_chunk, n_hold)
  constants = net.constants
  init_metrics = _evaluate((params, constants), obs, holdout_idx, eval_chunk,
                           eval_fn)

  optimizer = optax.adam(learning_rate)
  state = VaeState(params=params, opt_state=optimizer.init(params),
                   key=jax.random.key(seed), step=jnp.zeros((), jnp.int32))
  chunk = make_train_chunk(net, optimizer, batch_size=batch_size,
                           steps_per_call=steps_per_call, beta=beta,
                           kl_warmup_steps=kl_warmup_steps, unroll=image)
  obs_dev, idx_dev = jnp.asarray(obs), jnp.asarray(train_idx)
  start = time.perf_counter()
  timed_from, timed_start = None, None
  for call in range(calls):
    if call == 1:  # the first call compiles; time the rest
      jax.block_until_ready(state.params)
      timed_from, timed_start = call, time.perf_counter()
    state, metrics = chunk(state, constants, obs_dev, idx_dev)
    row = {k: float(v) for k, v in jax.device_get(metrics).items()}
    if not math.isfinite(row["vae/loss"]):
      raise FloatingPointError(
          f"vae step {(call + 1) * steps_per_call}: loss is {row['vae/loss']}"
          f" (recon {row['vae/recon_loss']}, kl {row['vae/kl']}); stopping")
    if log_fn is not None:
      log_fn((call + 1) * steps_per_call, row)
  jax.block_until_ready(state.params)
  end = time.perf_counter()
  steps_per_s = (
      (calls - timed_from) * steps_per_call / (end - timed_start)
      if timed_from is not None else calls * steps_per_call / (end - start))
  params = state.params
  metrics = _evaluate((params, constants), obs, holdout_idx, eval_chunk,
                      eval_fn)
  return VaeResult(
      net=net, params=params, kind=kind, metrics=metrics,
      init_metrics=init_metrics, obs_shape=tuple(obs.shape[1:]),
      holdout_idx=holdout_idx, steps=calls * steps_per_call,
      train_time_s=end - start, steps_per_s=steps_per_s,
      encode_fn=encode_fn, reconstruct_fn=jax.jit(reconstruct),
      decode_fn=jax.jit(decode))


def encode_all(result: VaeResult, obs: np.ndarray,
               chunk: int = 1024) -> np.ndarray:
  """Encoder means of every frame: float32 [N, latent].

  Runs in chunks of exactly `chunk` frames (the last padded), so any N
  reuses one compiled executable per chunk size.
  """
  return _chunked(result.encode_fn, result.variables, _as_obs(result, obs),
                  chunk).astype(np.float32)


def reconstructions(result: VaeResult, obs: np.ndarray,
                    chunk: int = 256) -> np.ndarray:
  """Decoded encoder means, in the dtype and shape of `obs` (uint8 images
  or float32 states)."""
  return _chunked(result.reconstruct_fn, result.variables,
                  _as_obs(result, obs), chunk)


def samples(result: VaeResult, n: int, seed: int = 0) -> np.ndarray:
  """`n` decoded prior samples z ~ N(0, I): uint8 images or float32 states
  shaped like the training observations ([n, *obs_shape])."""
  z = jax.random.normal(jax.random.key(seed), (n, result.latent))
  return np.asarray(result.decode_fn(result.variables, z))


def _as_obs(result: VaeResult, obs: np.ndarray) -> np.ndarray:
  obs = np.asarray(obs)
  if tuple(obs.shape[1:]) != result.obs_shape:
    raise ValueError(f"expected obs [N, {result.obs_shape}], got {obs.shape}")
  if result.kind == "state":
    obs = obs.astype(np.float32)
  return obs
