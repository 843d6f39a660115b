"""The training state and the resumable training loop of every learner.

The local metric, Plan2Vec, the VAE baseline and DQN all keep a
`TrainState` and are driven by `run_resumable`, which calls a jitted chunk
of steps until a step budget is spent, writes each chunk's metrics (the
MetricWriter refuses a non-finite loss: the one NaN check) and, where it is
given a Checkpointer, checkpoints and resumes.
"""

from __future__ import annotations

from collections.abc import Callable
import functools
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx, struct

from p2v_jax import mesh as mesh_lib
from p2v_jax import xla_options
from p2v_jax.checkpoint import Checkpointer
from p2v_jax.metric_writer import MetricWriter, Progress


@struct.dataclass
class TrainState:
  """Parameters and optimiser state of one learner.

  Attributes:
    params: the online parameters.
    target_params: a soft-updated copy (Plan2Vec, DQN), or None where the
      learner has no target network (local metric, VAE).
    opt_state: the optimiser's state for `params`.
    step: int32 [] gradient steps taken; learners derive each step's
      randomness from it.
  """

  params: nnx.State
  target_params: nnx.State | None
  opt_state: optax.OptState
  step: jax.Array


def init_state(params: nnx.State, optimizer: optax.GradientTransformation,
               with_target: bool = False) -> TrainState:
  """Step 0: fresh optimiser state; with a target network equal to
  `params` (a copy, so donating one does not delete the other).

  Where `params` are committed to a device or a replicated sharding (e.g.
  restored from a checkpoint), the new leaves (the step, optimiser
  counters) are placed there too: a jitted chunk's outputs are all
  committed, and a state that mixes committed and uncommitted leaves made
  the chunk's second call compile again.
  """
  target = (jax.tree_util.tree_map(jnp.copy, params) if with_target
            else None)
  state = TrainState(params=params, target_params=target,
                     opt_state=optimizer.init(params),
                     step=jnp.zeros((), jnp.int32))
  return _commit_like(state, params)


def _commit_like(tree: Any, params: Any) -> Any:
  """`tree` with its uncommitted arrays placed on the sharding of
  `params`' first leaf, when that leaf is committed and replicated;
  otherwise `tree` unchanged."""
  leaves = [x for x in jax.tree_util.tree_leaves(params)
            if isinstance(x, jax.Array)]
  if not leaves or not leaves[0].committed:
    return tree
  sharding = leaves[0].sharding
  if not sharding.is_fully_replicated:
    return tree

  def place(x):
    if (isinstance(x, jax.Array) and not x.committed
        and not jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)):
      # host data, so that a sharding over several processes takes it
      return jax.device_put(np.asarray(x), sharding)
    return x

  return jax.tree_util.tree_map(place, tree)


def update_fn(optimizer: optax.GradientTransformation,
              fenced: bool = False) -> Callable:
  """`update(grads, opt_state, params) -> (params, opt_state)`: one
  optimiser step. `fenced`: inside `mesh_lib.isolated`, so that it compiles
  to the same bits on every mesh size (`mesh_groups`)."""
  def update(grads, opt_state, params):
    updates, opt_state = optimizer.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state

  return mesh_lib.isolated(update) if fenced else update


class StepwiseChunk:
  """`chunk(state, *args) -> (state, summarize(outs))` that runs the jitted
  `one_step(state, *args) -> (state, out)` (state donated) `steps_per_call`
  times from Python; `outs` stacks the steps' outputs [steps, ...].

  The conv learners (image local metric, image VAE) train this way: a conv
  net inside a scan's loop runs about 30x slower on the CPU, an unrolled
  chunk compiles in about 1 s per step written out (one step compiles
  once), and XLA compiles a straight-line run of two or more Adam steps to
  other bits on one device and on several (measured on the image local
  metric: parameters 1e-8 apart after one call of two steps; one step per
  program gives the same bits under `mesh_groups`).
  """

  def __init__(self, one_step: Callable, steps_per_call: int,
               summarize: Callable):
    self.steps_per_call = steps_per_call
    self._step = jax.jit(one_step, donate_argnums=0,
                         compiler_options=xla_options.conv_compiler_options())
    self._summarize = summarize

  def compile(self, state, *args) -> StepwiseChunk:
    """Compiles the step ahead for these arguments' shapes (as
    `jax.jit(f).lower(...).compile()`); returns the chunk."""
    self._step = self._step.lower(state, *args).compile()
    return self

  def __call__(self, state, *args):
    outs = []
    for _ in range(self.steps_per_call):
      state, out = self._step(state, *args)
      outs.append(out)
    return state, _stack_and_summarize(self._summarize, outs)


@functools.partial(jax.jit, static_argnums=0)
def _stack_and_summarize(summarize: Callable, outs: list) -> Any:
  """`summarize(stack(outs))`, jitted once per `summarize` (a module-level
  function, so every chunk and every training shares the compile)."""
  return summarize(jnp.stack(outs))


def _crossed(before: int, after: int, every: int) -> bool:
  """Whether a multiple of `every` lies in (before, after]."""
  return every > 0 and after // every > before // every


def _restore(checkpointer: Checkpointer, step: int, state: Any) -> Any:
  """`checkpointer.restore(step, state)`; a TrainState without a target
  also restores from checkpoints written before TrainState existed (the
  local metric's state then had only params, opt_state and step)."""
  if not (isinstance(state, TrainState) and state.target_params is None):
    return checkpointer.restore(step, state)
  try:
    return checkpointer.restore(step, state)
  except ValueError:  # orbax: the tree on disk has no target_params
    old = checkpointer.restore(step, {"params": state.params,
                                      "opt_state": state.opt_state,
                                      "step": state.step})
    return state.replace(**old)


def run_resumable(*, stage: str, state: Any,
                  chunk_fn: Callable[[Any], tuple[Any, dict[str, Any]]],
                  total_steps: int, steps_per_call: int | None = None,
                  steps_done: Callable[[Any], int] | None = None,
                  checkpointer: Checkpointer | None = None,
                  writer: MetricWriter | None = None,
                  checkpoint_every: int = 0, quiet: bool = False) -> Any:
  """Calls `chunk_fn` until `total_steps`, logging, checkpointing, resuming.

  `chunk_fn(state) -> (state, metrics)` advances either exactly
  `steps_per_call` steps (then `total_steps` must be a multiple of it), or
  a varying number that `steps_done(state)` reads from the state (DQN: a
  round of episodes, counted in environment steps; the loop stops once
  `steps_done(state) >= total_steps`). Give one of the two.

  After every call the metrics go to `writer` as a row at the step reached
  (a non-finite value of a 'loss' key raises FloatingPointError); without a
  writer they are only checked. With a `checkpointer` the state is saved
  whenever the step passes a multiple of `checkpoint_every`, and at the
  end; a run that finds a checkpoint restores the latest one, drops the
  metric rows past it and goes on from there. `chunk_fn` must then derive
  its randomness from the step counter inside `state`, so that the resumed
  run replays exactly the steps it lost.

  Returns:
    The final state.
  """
  if (steps_per_call is None) == (steps_done is None):
    raise ValueError(f"{stage}: give one of steps_per_call and steps_done")
  if steps_per_call is not None and total_steps % steps_per_call:
    raise ValueError(f"{stage}: total_steps={total_steps} is not a multiple "
                     f"of steps_per_call={steps_per_call}")
  if writer is None:
    writer = MetricWriter(os.devnull, enabled=False)
  step = 0
  if checkpointer is not None:
    latest = checkpointer.latest_step()
    if latest is not None:
      state = _restore(checkpointer, latest, state)
      writer.truncate(stage, latest)
      step = latest
  progress = Progress(stage, total_steps, quiet=quiet)
  progress.update(step)
  per_call = steps_per_call or 1
  log_every = max(1, total_steps // per_call // 20) * per_call
  while step < total_steps:
    state, metrics = chunk_fn(state)
    before = step
    step = (step + steps_per_call if steps_done is None
            else int(steps_done(state)))
    row = writer.write(stage, step, **metrics)
    if _crossed(before, step, log_every) or step >= total_steps:
      progress.update(step, **{k: v for k, v in row.items()
                               if k not in ("stage", "step")})
    if checkpointer is not None and (
        _crossed(before, step, checkpoint_every) or step >= total_steps):
      checkpointer.save(step, state)
  return state
