"""The one file that talks to orbax: save / restore pytrees by step.

Checkpoints are written synchronously; orbax writes into a temporary folder
and renames it when complete, so a run killed mid-save leaves the previous
checkpoint intact and the half-written one is ignored on restore.
"""

from __future__ import annotations

import os
from typing import Any

import jax
import orbax.checkpoint as ocp


class Checkpointer:
  """Keeps the latest `max_to_keep` checkpoints of one stage in `directory`."""

  def __init__(self, directory: str | os.PathLike, max_to_keep: int = 2):
    self.directory = os.path.abspath(os.fspath(directory))
    options = ocp.CheckpointManagerOptions(
        max_to_keep=max_to_keep, create=True,
        enable_async_checkpointing=False)
    self._manager = ocp.CheckpointManager(self.directory, options=options)

  def latest_step(self) -> int | None:
    return self._manager.latest_step()

  def save(self, step: int, state: Any) -> None:
    self._manager.save(int(step), args=ocp.args.StandardSave(state),
                       force=True)
    self._manager.wait_until_finished()

  def restore(self, step: int, like: Any) -> Any:
    """Restores `step` against the structure, shapes and dtypes of `like`."""
    abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, like)
    return self._manager.restore(
        int(step), args=ocp.args.StandardRestore(abstract))

  def close(self) -> None:
    self._manager.close()
