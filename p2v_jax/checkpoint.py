"""The one file that talks to orbax: save / restore pytrees by step.

Checkpoints are written synchronously; orbax writes into a temporary folder
and renames it when complete, so a run killed mid-save leaves the previous
checkpoint intact and the half-written one is ignored on restore.

After each save process 0 writes `STEP/p2v_manifest.json`, the size and
sha256 of every file of the step. Opening a Checkpointer checks every step
that has one: a step whose files no longer match (truncated, overwritten,
missing: a fault while or after saving) is moved aside to
`DIRECTORY.damaged/` with a one-line warning, so the run resumes from the
step before it, never from garbage. Steps without a manifest (written
before it existed) are trusted as orbax finalised them.
"""

from __future__ import annotations

import hashlib
import os
import sys
import time
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from p2v_jax import distributed
from p2v_jax import files

MANIFEST = "p2v_manifest.json"


def _digest(path: str) -> str:
  h = hashlib.sha256()
  with open(path, "rb") as f:
    for block in iter(lambda: f.read(1 << 20), b""):
      h.update(block)
  return h.hexdigest()


def _step_files(step_dir: str) -> dict[str, dict[str, Any]]:
  """{relative path: {"bytes", "sha256"}} of every file under `step_dir`
  but the manifest."""
  out = {}
  for root, _, names in os.walk(step_dir):
    for name in names:
      path = os.path.join(root, name)
      rel = os.path.relpath(path, step_dir)
      if rel != MANIFEST:
        out[rel] = {"bytes": os.path.getsize(path), "sha256": _digest(path)}
  return out


def write_manifest(step_dir: str) -> None:
  files.write_json(os.path.join(step_dir, MANIFEST),
                   {"files": _step_files(step_dir)}, sort_keys=True)


def damage(step_dir: str) -> str | None:
  """Why the step in `step_dir` does not match its manifest (None: it
  matches, or it has no manifest)."""
  path = os.path.join(step_dir, MANIFEST)
  if not os.path.exists(path):
    return None
  try:
    expected = files.read_json(path)["files"]
  except (OSError, ValueError, KeyError, TypeError):
    return "its manifest is unreadable"
  found = _step_files(step_dir)
  for rel, want in sorted(expected.items()):
    got = found.get(rel)
    if got is None:
      return f"{rel} is missing"
    if got["bytes"] != want["bytes"]:
      return f"{rel} has {got['bytes']} bytes, {want['bytes']} were saved"
    if got["sha256"] != want["sha256"]:
      return f"{rel} differs from what was saved"
  return None


def _steps_on_disk(directory: str) -> list[int]:
  if not os.path.isdir(directory):
    return []
  return sorted(int(n) for n in os.listdir(directory) if n.isdigit())


def set_aside_damaged(directory: str) -> list[int]:
  """Moves every damaged step of `directory` to `directory.damaged/`
  (process 0 moves, every process decides alike); returns their steps."""
  steps = _steps_on_disk(directory)
  bad = [(s, why) for s in steps
         if (why := damage(os.path.join(directory, str(s)))) is not None]
  if not bad:
    return []
  distributed.barrier(f"checkpoint-check:{directory}")
  kept = [s for s in steps if s not in {b for b, _ in bad}]
  for step, why in bad:
    dest = os.path.join(f"{directory}.damaged", f"{step}-{int(time.time())}")
    if distributed.is_writer():
      os.makedirs(os.path.dirname(dest), exist_ok=True)
      os.replace(os.path.join(directory, str(step)), dest)
      earlier = [s for s in kept if s < step]
      resume = f"step {earlier[-1]}" if earlier else "the start"
      print(f"warning: checkpoint {directory}/{step} is damaged ({why}); "
            f"moved to {dest}, resuming from {resume}", file=sys.stderr,
            flush=True)
  distributed.barrier(f"checkpoint-moved:{directory}")
  return [b for b, _ in bad]


def _process_local_as_numpy(tree: Any) -> Any:
  """In a multi-process run, the leaves that live on this process alone
  (a stage trained outside the mesh, e.g. the closed loop's controller)
  as numpy arrays: orbax saves and restores those as host data, equal in
  every process, where it refuses a process-local jax.Array."""
  if distributed.process_count() == 1:
    return tree

  def local(leaf):
    if isinstance(leaf, jax.Array) and leaf.is_fully_addressable:
      return np.asarray(leaf)
    return leaf

  return jax.tree_util.tree_map(local, tree)


class Checkpointer:
  """Keeps the latest `max_to_keep` checkpoints of one stage in `directory`."""

  def __init__(self, directory: str | os.PathLike, max_to_keep: int = 2):
    self.directory = os.path.abspath(os.fspath(directory))
    self.damaged_steps = set_aside_damaged(self.directory)
    options = ocp.CheckpointManagerOptions(
        max_to_keep=max_to_keep, create=True,
        enable_async_checkpointing=False)
    self._manager = ocp.CheckpointManager(self.directory, options=options)

  def latest_step(self) -> int | None:
    return self._manager.latest_step()

  def save(self, step: int, state: Any) -> None:
    state = _process_local_as_numpy(state)
    self._manager.save(int(step), args=ocp.args.StandardSave(state),
                       force=True)
    self._manager.wait_until_finished()
    if distributed.is_writer():
      write_manifest(os.path.join(self.directory, str(int(step))))

  def restore(self, step: int, like: Any) -> Any:
    """Restores `step` against the structure, shapes and dtypes of `like`."""
    abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct,
                                      _process_local_as_numpy(like))
    return self._manager.restore(
        int(step), args=ocp.args.StandardRestore(abstract))

  def close(self) -> None:
    self._manager.close()
