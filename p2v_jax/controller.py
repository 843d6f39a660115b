"""The low-level controller: an inverse-dynamics model learned from actions.

The only place in the project where a dataset's actions are used. The
local metric, the graph and Phi never see them; the agent
(p2v_jax/agent.py) asks this model how to move from where it is toward the
waypoint that Phi and the graph chose.

  a = clip(g(x_t, x_{t+k}), -1, 1)

`g` is an MLP on (x_t, x_{t+k} - x_t), trained by squared error to the
action a_t that was taken at x_t, over pairs k = 1..max_offset frames
apart within one episode. With noisy demonstrations (OGBench: oracle
direction plus N(0, 0.5)) the regression learns the mean action toward the
target, which is what a waypoint follower needs.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx, struct

from p2v_jax import nets
from p2v_jax import training
from p2v_jax.checkpoint import Checkpointer
from p2v_jax.metric_writer import MetricWriter


class InverseDynamics(nnx.Module):
  """(obs [B, D], target [B, D]) -> action [B, A] (unclipped)."""

  def __init__(self, obs_dim: int, action_dim: int, mean: np.ndarray,
               std: np.ndarray, offset_std: np.ndarray, *,
               hidden: tuple[int, ...] = (256, 256), rngs: nnx.Rngs):
    self.normalize = nets.Normalizer(mean, std)
    self.normalize_offset = nets.Normalizer(np.zeros_like(offset_std),
                                            offset_std)
    self.mlp = nets.MLP([2 * obs_dim, *hidden, action_dim], rngs=rngs)

  def __call__(self, obs: jax.Array, target: jax.Array) -> jax.Array:
    x = jnp.concatenate([self.normalize(obs),
                         self.normalize_offset(target - obs)], axis=-1)
    return self.mlp(x)


@struct.dataclass
class ControlData:
  """Training pairs' source: observations [T, D], actions [T, A], and for
  each frame how many frames follow it in its episode (`room` int32 [T])."""

  obs: jax.Array
  actions: jax.Array
  room: jax.Array


def control_data(obs: np.ndarray, actions: np.ndarray,
                 episode: np.ndarray) -> ControlData:
  """ControlData from frame arrays; `episode` int [T] (contiguous runs)."""
  ends = np.concatenate([np.nonzero(np.diff(episode))[0], [len(episode) - 1]])
  last = ends[np.searchsorted(ends, np.arange(len(episode)))]
  return ControlData(obs=jnp.asarray(obs, jnp.float32),
                     actions=jnp.asarray(actions, jnp.float32),
                     room=jnp.asarray(last - np.arange(len(episode)),
                                      jnp.int32))


def sample_batch(key: jax.Array, data: ControlData, batch_size: int,
                 max_offset: int) -> tuple[jax.Array, jax.Array, jax.Array]:
  """(obs [B, D], target [B, D], action [B, A]) with target k in
  1..max_offset frames after obs in its episode (frames with no successor
  are resampled away by drawing among those that have one)."""
  key_i, key_k = jax.random.split(key)
  has_next = data.room > 0
  p = has_next / jnp.sum(has_next)
  i = jax.random.choice(key_i, data.obs.shape[0], (batch_size,), p=p)
  room = jnp.minimum(data.room[i], max_offset)
  k = 1 + jnp.floor(jax.random.uniform(key_k, (batch_size,)) * room
                    ).astype(jnp.int32)
  return data.obs[i], data.obs[i + k], data.actions[i]


def build(obs: np.ndarray, actions: np.ndarray, hidden: tuple[int, ...],
          max_offset: int, seed: int):
  """(Network, params) sized and normalised for this data."""
  offsets = obs[max_offset:] - obs[:-max_offset] if len(obs) > max_offset \
      else obs - obs.mean(0)
  return nets.init_network(
      lambda rngs: InverseDynamics(
          obs.shape[1], actions.shape[1], obs.mean(0), obs.std(0),
          offsets.std(0) + 1e-3, hidden=tuple(hidden), rngs=rngs), seed)


def make_train_chunk(net: nets.Network,
                     optimizer: optax.GradientTransformation,
                     batch_size: int, max_offset: int, steps_per_call: int,
                     seed: int):
  """Jitted `chunk(state, data) -> (state, metrics)`, state donated; step
  t's batch comes from fold_in(key(seed), t)."""
  base_key = jax.random.key(seed)

  def loss_fn(params, obs, target, action):
    predicted = net.bind(params)(obs, target)
    return jnp.mean(jnp.sum(jnp.square(predicted - action), axis=-1))

  def one_step(state: training.TrainState, data: ControlData):
    key = jax.random.fold_in(base_key, state.step)
    obs, target, action = sample_batch(key, data, batch_size, max_offset)
    loss, grads = jax.value_and_grad(loss_fn)(state.params, obs, target,
                                              action)
    updates, opt_state = optimizer.update(grads, state.opt_state,
                                          state.params)
    return state.replace(params=optax.apply_updates(state.params, updates),
                         opt_state=opt_state, step=state.step + 1), loss

  def chunk(state: training.TrainState, data: ControlData):
    state, losses = jax.lax.scan(lambda s, _: one_step(s, data), state,
                                 None, length=steps_per_call)
    return state, {"controller/loss": jnp.mean(losses)}

  return jax.jit(chunk, donate_argnums=0)


@dataclasses.dataclass(frozen=True)
class Controller:
  """A trained inverse-dynamics model; `act` is pure and jittable."""

  net: nets.Network
  params: Any

  def act(self, obs: jax.Array, target: jax.Array) -> jax.Array:
    """[B, D], [B, D] -> actions [B, A] in [-1, 1]."""
    return jnp.clip(self.net.bind(self.params)(obs, target), -1.0, 1.0)


def train(obs: np.ndarray, actions: np.ndarray, episode: np.ndarray, *,
          hidden=(256, 256), max_offset: int = 20, steps: int = 3000,
          batch_size: int = 512, learning_rate: float = 1e-3,
          steps_per_call: int = 250, seed: int = 0,
          workdir: str | None = None, writer: MetricWriter | None = None,
          quiet: bool = False) -> Controller:
  """Fits the inverse-dynamics model (resumable when given a workdir).

  Args:
    obs: float32 [T, D] frames; actions: float32 [T, A], actions[t] taken
      at obs[t]; episode: int [T] contiguous episode ids.
  """
  net, params = build(obs, actions, hidden, max_offset, seed)
  optimizer = optax.adam(learning_rate)
  state = training.init_state(params, optimizer)
  chunk = make_train_chunk(net, optimizer, batch_size, max_offset,
                           steps_per_call, seed)
  data = control_data(obs, actions, episode)
  # one checkpoint folder per setting (all but `steps`, which resumes): a
  # re-evaluation with another controller config must not restore this one
  key = hashlib.sha256(json.dumps(dict(
      hidden=list(hidden), max_offset=max_offset, batch_size=batch_size,
      learning_rate=learning_rate, steps_per_call=steps_per_call, seed=seed,
      obs=list(obs.shape), actions=list(actions.shape)),
      sort_keys=True).encode()).hexdigest()[:12]
  ckpt = (Checkpointer(os.path.join(workdir, "checkpoints", "controller",
                                    key)) if workdir else None)
  state = training.run_resumable(
      stage="controller", state=state, chunk_fn=lambda s: chunk(s, data),
      total_steps=steps, steps_per_call=steps_per_call, checkpointer=ckpt,
      writer=writer, checkpoint_every=steps, quiet=quiet)
  if ckpt is not None:
    ckpt.close()
  return Controller(net, state.params)


@functools.partial(jax.jit, static_argnames=("net",))
def act(net: nets.Network, params: Any, obs: jax.Array,
        target: jax.Array) -> jax.Array:
  """Jitted Controller.act for host callers: [B, D], [B, D] -> [B, A]."""
  return Controller(net, params).act(obs, target)
