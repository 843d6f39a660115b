"""Multi-process runs on JAX's own runtime (`jax.distributed`).

Every process runs the same program (SPMD, one controller per process):
`initialize` joins them into one runtime, after which `jax.devices()` lists
the devices of all processes and the data mesh (p2v_jax/mesh.py) spans
them. A jitted step whose inputs live on that mesh is one collective
computation; anything else (evaluation, figures) runs on each process's
own devices and gives the same numbers everywhere, same seed.

Only process 0 writes files (`is_writer`; p2v_jax/files.py routes the
others' writes to /dev/null) and every stage starts with a `barrier`, so
all processes see the same files when they decide what to resume.

  from p2v_jax import distributed
  distributed.initialize("host0:12355", num_processes=2, process_id=0)

The addresses come from flags or the environment: JAX reads
JAX_COORDINATOR_ADDRESS itself; JAX_NUM_PROCESSES and JAX_PROCESS_ID are
this project's (`experiments.launch` sets all three); on a SLURM or Open
MPI cluster JAX detects all of them when none is given.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import numpy as np

ADDRESS_ENV = "JAX_COORDINATOR_ADDRESS"
NUM_PROCESSES_ENV = "JAX_NUM_PROCESSES"
PROCESS_ID_ENV = "JAX_PROCESS_ID"


def settings_from_env(coordinator_address: str = "", num_processes: int = 0,
                      process_id: int = -1) -> dict[str, Any]:
  """The three settings, each from its argument if given, else from the
  environment ('' / 0 / -1 mean not given); unset ones are None."""
  def env_int(name):
    text = os.environ.get(name, "")
    if not text:
      return None
    try:
      return int(text)
    except ValueError:
      raise ValueError(f"{name}={text!r} is not an integer") from None

  return {
      "coordinator_address": (coordinator_address
                              or os.environ.get(ADDRESS_ENV) or None),
      "num_processes": num_processes or env_int(NUM_PROCESSES_ENV),
      "process_id": process_id if process_id >= 0 else env_int(
          PROCESS_ID_ENV)}


def wanted(settings: dict[str, Any]) -> bool:
  """Whether `settings` ask for more than one process."""
  return (settings["num_processes"] or 1) > 1


def initialize(coordinator_address: str | None = None,
               num_processes: int | None = None,
               process_id: int | None = None,
               timeout_s: int = 120) -> None:
  """Joins this process to the others (call before any other JAX work).

  On CPU the collectives go through gloo. None for a setting lets JAX
  detect it from a cluster's environment (SLURM, Open MPI, ...).
  """
  import jax  # pylint: disable=import-outside-toplevel
  if jax.distributed.is_initialized():
    return
  if (num_processes is not None and process_id is not None
      and not 0 <= process_id < num_processes):
    raise ValueError(f"process_id {process_id} is not in "
                     f"[0, {num_processes})")
  jax.config.update("jax_cpu_collectives_implementation", "gloo")
  jax.distributed.initialize(coordinator_address=coordinator_address,
                             num_processes=num_processes,
                             process_id=process_id,
                             initialization_timeout=timeout_s)


def _initialized_jax():
  """jax, when this process has joined a multi-process runtime, else None
  (never starts a backend: data_gen writes files without one)."""
  jax = sys.modules.get("jax")
  if jax is None or not jax.distributed.is_initialized():
    return None
  return jax


def process_index() -> int:
  jax = _initialized_jax()
  return 0 if jax is None else int(jax.process_index())


def process_count() -> int:
  jax = _initialized_jax()
  return 1 if jax is None else int(jax.process_count())


def is_writer() -> bool:
  """True in the one process that writes files (process 0)."""
  return process_index() == 0


def barrier(name: str) -> None:
  """Waits until every process reaches the barrier `name` (one process:
  returns at once)."""
  jax = _initialized_jax()
  if jax is None or jax.process_count() == 1:
    return
  # pylint: disable-next=import-outside-toplevel
  from jax.experimental import multihost_utils
  multihost_utils.sync_global_devices(name)


def to_host(tree: Any) -> Any:
  """Numpy copies of every leaf, gathering rows that live on other
  processes' devices (one process: `jax.device_get`)."""
  import jax  # pylint: disable=import-outside-toplevel

  def fetch(leaf):
    if isinstance(leaf, jax.Array) and not leaf.is_fully_addressable:
      if leaf.is_fully_replicated:
        return np.asarray(leaf.addressable_data(0))
      # pylint: disable-next=import-outside-toplevel
      from jax.experimental import multihost_utils
      return np.asarray(multihost_utils.process_allgather(leaf, tiled=True))
    return np.asarray(jax.device_get(leaf))

  return jax.tree_util.tree_map(fetch, tree)


def gather_from_processes(x: np.ndarray) -> np.ndarray:
  """`x` (the same shape in every process) from every process: [P, ...],
  by process index, on every process. Collective. One process: x[None]."""
  jax = _initialized_jax()
  if jax is None or jax.process_count() == 1:
    return np.asarray(x)[None]
  # pylint: disable-next=import-outside-toplevel
  from jax.experimental import multihost_utils
  return np.asarray(multihost_utils.process_allgather(np.asarray(x)))
