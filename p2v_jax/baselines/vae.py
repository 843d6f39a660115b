"""VAE baseline (paper §5 baselines): the encoder mean is Phi.

Training (`train_vae`, on `obs` alone: no positions, no trajectory
structure), encoding every frame, and the registry's baseline (`fit`:
greedy on L2 between encoder means, cached in the run's workdir). The
networks and the ELBO terms are in vae_nets.py.
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import functools
import json
import os
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx

from p2v_jax import distributed
from p2v_jax import files
from p2v_jax import mesh as mesh_lib
from p2v_jax import nets
from p2v_jax import planning
from p2v_jax import training
from p2v_jax import xla_options
from p2v_jax.baselines import base
from p2v_jax.baselines.vae_nets import ImageVAE, StateVAE, batch_terms, bind
from p2v_jax.data.dataset import TrajectoryDataset
from p2v_jax.metric_writer import MetricWriter

METRIC_KEYS = ("recon_loss", "kl", "elbo")


def _summarize(rows: jax.Array) -> dict[str, jax.Array]:
  """[steps, 3] (loss, recon, kl) -> the chunk's logged means."""
  mean = jnp.mean(rows, axis=0)
  return {"vae/loss": mean[0], "vae/recon_loss": mean[1],
          "vae/kl": mean[2]}


def make_train_chunk(net: nets.Network, optimizer: optax.GradientTransformation,
                     *, batch_size: int, steps_per_call: int, beta: float,
                     kl_warmup_steps: int, stepwise: bool, seed: int,
                     mesh=None, mesh_groups: int = 0, latent: int = 0):
  """Returns jitted `chunk(state, constants, obs, train_idx)
  -> (state, metrics)`, state (a training.TrainState) donated.

  With a `mesh` (p2v_jax/mesh.py; state, constants, obs and train_idx
  replicated on it) each step's batch is split over its devices. With
  `mesh_groups` > 0 (and the `latent` size) the gradient is the mean over
  that many fixed slices of the batch (`mesh_lib.grouped_value_and_grad`:
  the same bits on every mesh whose size divides it), with the same noise
  as without.

  Step s draws its batch and its reparameterisation noise from
  `fold_in(key(seed), s)`, so results do not depend on the chunking.
  The KL weight rises linearly from 0 to `beta` over the first
  `kl_warmup_steps` steps and stays there: with beta = 1 from step 0 the
  latent of c_maze images collapses (KL -> 0) before the decoder learns to
  use it.
  `stepwise=True` (conv nets: XLA-CPU runs convolutions inside a while loop
  ~30x slower) runs one jitted step at a time (`training.StepwiseChunk`),
  which compiles one step however many a call runs; otherwise the steps
  are a `lax.scan`.
  """
  base_key = jax.random.key(seed)

  def loss_fn(params, constants, obs, key, beta_t):
    recon, kl = batch_terms(bind(net, (params, constants)), obs, key)
    loss = jnp.mean(recon + beta_t * kl)
    return loss, (jnp.mean(recon), jnp.mean(kl))

  def grouped_loss_fn(params, shared, obs, noise):
    constants, beta_t = shared
    recon, kl = batch_terms(bind(net, (params, constants)), obs, None, noise)
    return jnp.mean(recon + beta_t * kl), (jnp.mean(recon), jnp.mean(kl))

  apply_update = training.update_fn(optimizer, fenced=bool(mesh_groups))
  if mesh_groups and latent <= 0:
    raise ValueError("make_train_chunk: mesh_groups needs the latent size")

  def one_step(state: training.TrainState, constants, obs: jax.Array,
               train_idx: jax.Array):
    k_batch, k_noise = jax.random.split(
        jax.random.fold_in(base_key, state.step))
    idx = jax.random.choice(k_batch, train_idx, (batch_size,))
    beta_t = beta * jnp.minimum(
        1.0, (state.step + 1).astype(jnp.float32) / max(kl_warmup_steps, 1))
    if mesh_groups:
      # the draws jax.random.normal(k_noise, [B, L]) makes in batch_terms
      noise = jax.random.normal(k_noise, (batch_size, latent))
      (loss, aux), grads = mesh_lib.grouped_value_and_grad(
          grouped_loss_fn, mesh_groups, mesh)(
              state.params, obs[idx], noise, shared=(constants, beta_t))
    else:
      batch = mesh_lib.shard_rows(obs[idx], mesh)
      (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(
          state.params, constants, batch, k_noise, beta_t)
    params, opt_state = apply_update(grads, state.opt_state, state.params)
    state = state.replace(params=params, opt_state=opt_state,
                          step=state.step + 1)
    return state, jnp.stack([loss, *aux])

  if stepwise:
    return training.StepwiseChunk(one_step, steps_per_call, _summarize)

  def chunk(state: training.TrainState, constants, obs: jax.Array,
            train_idx: jax.Array):
    state, rows = jax.lax.scan(
        lambda s, _: one_step(s, constants, obs, train_idx), state, None,
        length=steps_per_call)
    return state, _summarize(rows)

  return jax.jit(chunk, donate_argnums=0,
                 compiler_options=xla_options.conv_compiler_options())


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


def _own_positions(idx: np.ndarray, n: int, mesh) -> list[tuple[int, int]]:
  """Per process, the [a, b) of sorted row ids `idx` (into [0, n)) that
  fall in the rows its devices hold (`mesh_lib.process_row_ranges`)."""
  ranges = mesh_lib.process_row_ranges(n, mesh or mesh_lib.data_mesh())
  return [(int(np.searchsorted(idx, lo)), int(np.searchsorted(idx, hi)))
          for lo, hi in ranges]


def _mean_image(obs: np.ndarray, train_idx: np.ndarray, mesh) -> np.ndarray:
  """float64 [H, W, C] mean of the training frames, in [0, 1]. With
  several processes each adds up the frames of its own rows (exact int64
  sums, gathered): the same float64 as `mean` over all of them, whose
  partial sums of uint8 are exact too, without reading other rows."""
  if jax.process_count() == 1:
    images = obs[train_idx]
    images = images[..., None] if images.ndim == 3 else images
    return images.mean(axis=0, dtype=np.float64) / 255.0
  a, b = _own_positions(train_idx, len(obs), mesh)[jax.process_index()]
  total = np.zeros(obs.shape[1:], np.int64)
  for lo in range(a, b, 1024):
    total += obs[train_idx[lo:min(lo + 1024, b)]].sum(axis=0, dtype=np.int64)
  total = distributed.gather_from_processes(total).sum(axis=0)
  mean = total.astype(np.float64) / len(train_idx)
  return (mean[..., None] if obs.ndim == 3 else mean) / 255.0


def _build(obs: np.ndarray, train_idx: np.ndarray, latent: int,
           likelihood: str | None, obs_std: float | None, seed: int,
           mesh=None):
  if obs.dtype == np.uint8 and obs.ndim in (3, 4):
    kind = "image"
    likelihood = likelihood or "bernoulli"
    std = 0.1 if obs_std is None else obs_std
    mean_image = _mean_image(obs, train_idx, mesh)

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
              eval_fn: Callable, mesh=None) -> dict[str, float]:
  """Held-out metrics, decoding the encoder mean (no sampling noise). With
  several processes each computes the per-frame terms of the held-out
  frames in its own rows, gathered in `idx` order (sorted)."""
  if jax.process_count() == 1:
    terms = _chunked(eval_fn, variables, obs[idx], chunk)  # [M, 2]
  else:
    positions = _own_positions(idx, len(obs), mesh)
    a, b = positions[jax.process_index()]
    terms = mesh_lib.gather_process_rows(
        _chunked(eval_fn, variables, obs[idx[a:b]], chunk), len(idx),
        ranges=positions)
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
              writer: MetricWriter | None = None, quiet: bool = True,
              mesh=None, mesh_groups: int = 0) -> VaeResult:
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
    steps_per_call: steps per chunk; default 5 (images: one jitted step
      at a time) / 500 (states, `lax.scan`).
    likelihood: images 'bernoulli' (default) or 'gaussian'; states
      'gaussian' only.
    obs_std: std of the Gaussian likelihood (on x / 255, or on the
      normalised state); default 0.1.
    holdout_fraction: the share of frames (chosen at random with `seed`)
      kept out of training and used for `metrics`.
    writer: gets a row {'vae/loss', 'vae/recon_loss', 'vae/kl'} (training
      means) after every chunk, stage 'vae'.
    quiet: no progress lines on stderr.
    mesh: a data mesh (p2v_jax/mesh.py): batches split over its devices,
      parameters and optimiser state replicated (batch_size must divide by
      its size), the frames split by rows (`mesh_lib.split_rows`); None:
      one device.
    mesh_groups: > 0: the gradient in that many fixed slices of each
      batch, the same bits on every mesh whose size divides it
      (`make_train_chunk`).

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
  n_hold = round(n * holdout_fraction)
  if n - n_hold < 1 or n_hold < 1:
    raise ValueError(f"need frames for both training and held-out, got N={n}")
  perm = np.random.default_rng(seed).permutation(n)
  holdout_idx, train_idx = np.sort(perm[:n_hold]), np.sort(perm[n_hold:])
  kind, net, params = _build(obs, train_idx, latent, likelihood, obs_std, seed,
                             mesh)
  image = kind == "image"
  batch_size = batch_size or (64 if image else 256)
  steps_per_call = steps_per_call or (5 if image else 500)
  steps = default_steps(obs) if steps is None else steps
  calls = max(1, -(-steps // steps_per_call))
  if kl_warmup_steps is None:
    kl_warmup_steps = calls * steps_per_call // 3

  encode_fn = functools.partial(_encode_mean, net)
  eval_fn = functools.partial(_heldout_terms, net)
  eval_chunk = min(eval_chunk, n_hold)
  constants = net.constants
  init_metrics = _evaluate((params, constants), obs, holdout_idx, eval_chunk,
                           eval_fn, mesh)

  optimizer = optax.adam(learning_rate)
  state = training.init_state(params, optimizer)
  chunk = make_train_chunk(net, optimizer, batch_size=batch_size,
                           steps_per_call=steps_per_call, beta=beta,
                           kl_warmup_steps=kl_warmup_steps, stepwise=image,
                           seed=seed, mesh=mesh, mesh_groups=mesh_groups,
                           latent=latent)
  if mesh is not None and batch_size % mesh.devices.size:
    raise ValueError(f"train_vae: batch_size {batch_size} does not divide "
                     f"over {mesh.devices.size} devices")
  state, constants, idx_dev = mesh_lib.replicate(
      (state, constants, jnp.asarray(train_idx)), mesh)
  obs_dev = mesh_lib.split_rows(obs, mesh)  # N / D frames per device
  start = time.perf_counter()
  # compiled ahead, so that steps_per_s counts steps only
  compiled = (chunk.compile(state, constants, obs_dev, idx_dev)
              if isinstance(chunk, training.StepwiseChunk) else
              chunk.lower(state, constants, obs_dev, idx_dev).compile())
  compiled_at = time.perf_counter()
  state = training.run_resumable(
      stage="vae", state=state,
      chunk_fn=lambda s: compiled(s, constants, obs_dev, idx_dev),
      total_steps=calls * steps_per_call, steps_per_call=steps_per_call,
      writer=writer, quiet=quiet)
  jax.block_until_ready(state.params)
  end = time.perf_counter()
  params = distributed.to_host(state.params) if mesh is not None else (
      state.params)
  metrics = _evaluate((params, constants), obs, holdout_idx, eval_chunk,
                      eval_fn, mesh)
  return VaeResult(
      net=net, params=params, kind=kind, metrics=metrics,
      init_metrics=init_metrics, obs_shape=tuple(obs.shape[1:]),
      holdout_idx=holdout_idx, steps=calls * steps_per_call,
      train_time_s=end - start,
      steps_per_s=calls * steps_per_call / (end - compiled_at),
      encode_fn=encode_fn,
      reconstruct_fn=functools.partial(_reconstruct, net),
      decode_fn=functools.partial(_decode, net))


# Jitted once per network (static): every VaeResult of the same network and
# shapes reuses the compiled executables.
@functools.partial(jax.jit, static_argnums=0)
def _encode_mean(net, variables, x):
  return bind(net, variables).encode(x)[0]


@functools.partial(jax.jit, static_argnums=0)
def _heldout_terms(net, variables, x):
  return jnp.stack(batch_terms(bind(net, variables), x, None), axis=-1)


@functools.partial(jax.jit, static_argnums=0)
def _reconstruct(net, variables, x):
  model = bind(net, variables)
  return model.to_obs(model.decode(model.encode(x)[0]))


@functools.partial(jax.jit, static_argnums=0)
def _decode(net, variables, z):
  model = bind(net, variables)
  return model.to_obs(model.decode(z))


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


def vae_embedding(config, ds: TrajectoryDataset, workdir: str,
                  mesh=None) -> tuple[np.ndarray, dict[str, Any]]:
  """The VAE baseline's latent means of every node, trained on `obs` only.

  Cached in workdir (vae_embedding.npy, vae.json) so a resumed run does not
  retrain; also writes figures/vae_samples.png (reconstructions and prior
  samples) for images when `config.figures`.

  Returns:
    (float32 [N, latent] encoder means, vae.json's dict).
  """
  emb_path = os.path.join(workdir, "vae_embedding.npy")
  info_path = os.path.join(workdir, "vae.json")
  if os.path.exists(emb_path) and os.path.exists(info_path):
    with open(info_path) as f:
      return np.load(emb_path), json.load(f)
  c = config.eval
  result = train_vae(ds.obs, latent=c.vae_latent, steps=c.vae_steps or None,
                     seed=config.seed, mesh=mesh,
                     mesh_groups=config.get("mesh_groups", 0))
  # several processes: each encodes the frames of its own rows
  emb = mesh_lib.by_process_rows(
      lambda lo, hi: encode_all(result, ds.obs[lo:hi]), ds.num_frames, mesh)
  info = {"latent": c.vae_latent, "steps": result.steps,
          "train_seconds": round(result.train_time_s, 1),
          "heldout": result.metrics, "heldout_at_init": result.init_metrics}
  if ds.is_image and config.figures:
    # matplotlib only when figures are asked for
    # pylint: disable-next=import-outside-toplevel
    from p2v_jax.plots import figures as viz
    rng = np.random.default_rng(0)
    frames = ds.obs[rng.choice(ds.num_frames, 8, replace=False)]
    viz.plot_vae_samples(os.path.join(workdir, "figures", "vae_samples.png"),
                         frames, reconstructions(result, frames),
                         samples(result, 8, seed=config.seed))
  files.save_npy(emb_path, emb)
  files.write_json(info_path, info)
  return emb, info


def fit(inputs: base.FitInputs) -> base.Fitted:
  """The registry's `vae` baseline: greedy on L2 between encoder means;
  results.json gains `vae` (vae.json: steps, held-out ELBO terms)."""
  emb, info = vae_embedding(inputs.config, inputs.dataset, inputs.workdir,
                            inputs.mesh)
  return base.Fitted(
      note="greedy on L2 in a VAE's latent space (encoder mean), trained "
           "on the same observations", goal_cost=planning.embedding_cost,
      aux=jnp.asarray(emb), results={"vae": info})
