"""A resumable training loop shared by the local metric and Plan2Vec stages."""

from __future__ import annotations

from typing import Any, Callable

import jax

from p2v_jax.checkpoint import Checkpointer
from p2v_jax.metric_writer import MetricWriter, Progress


def run_resumable(*, stage: str, state: Any,
                  chunk_fn: Callable[[Any], tuple[Any, dict[str, jax.Array]]],
                  total_steps: int, steps_per_call: int,
                  checkpointer: Checkpointer | None, writer: MetricWriter,
                  checkpoint_every: int, quiet: bool = False) -> Any:
  """Calls `chunk_fn` until `total_steps`, checkpointing and logging.

  `chunk_fn(state) -> (state, metrics)` advances `steps_per_call` steps and
  must derive its randomness from the step counter inside `state`, so that a
  run restored from a checkpoint replays exactly the steps it lost.

  Returns:
    The final state.
  """
  if total_steps % steps_per_call:
    raise ValueError(f"{stage}: total_steps={total_steps} is not a multiple "
                     f"of steps_per_call={steps_per_call}")
  step = 0
  if checkpointer is not None:
    latest = checkpointer.latest_step()
    if latest is not None:
      state = checkpointer.restore(latest, state)
      writer.truncate(stage, latest)
      step = latest
  progress = Progress(stage, total_steps, quiet=quiet)
  progress.update(step)
  calls_per_log = max(1, (total_steps // steps_per_call) // 20)
  call = 0
  while step < total_steps:
    state, metrics = chunk_fn(state)
    step += steps_per_call
    call += 1
    row = writer.write(stage, step, **metrics)
    if call % calls_per_log == 0 or step >= total_steps:
      progress.update(step, **{k: v for k, v in row.items()
                               if k not in ("stage", "step")})
    if checkpointer is not None and (step % checkpoint_every == 0
                                     or step >= total_steps):
      checkpointer.save(step, state)
  return state
