"""The 1-D `data` device mesh that data-parallel stages run on.

Data parallelism here is the compiler's: a stage's batch is constrained
to be split over the mesh's `data` axis (`shard_rows`), parameters and
optimiser state are replicated (`replicate`), and XLA partitions the
jitted step and averages the gradients itself; no collective is written
by hand. With one device every helper is the identity, so a stage built
with a mesh runs unchanged on a laptop.

  mesh = mesh_lib.data_mesh()          # all devices (or data_mesh(2))
  state = mesh_lib.replicate(state, mesh)
  ... inside a jitted step: obs = mesh_lib.shard_rows(obs, mesh)

Forcing several CPU devices for testing:
`XLA_FLAGS=--xla_force_host_platform_device_count=4` before jax starts.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "data"


def data_mesh(num_devices: int = 0) -> Mesh:
  """A 1-D mesh over the first `num_devices` devices (0: all of them,
  across every process)."""
  devices = jax.devices()
  if num_devices < 0 or num_devices > len(devices):
    raise ValueError(f"data_mesh: {num_devices} devices asked for, "
                     f"{len(devices)} available")
  chosen = devices[:num_devices or len(devices)]
  return Mesh(np.asarray(chosen), (AXIS,))


def describe(mesh: Mesh | None) -> dict[str, int]:
  """results.json's `devices` (in the data mesh) and `processes`."""
  return {"devices": 1 if mesh is None else int(mesh.devices.size),
          "processes": int(jax.process_count())}


def replicated(mesh: Mesh) -> NamedSharding:
  return NamedSharding(mesh, PartitionSpec())


def rows(mesh: Mesh) -> NamedSharding:
  """Leading axis split over `data`, the rest whole."""
  return NamedSharding(mesh, PartitionSpec(AXIS))


def replicate(tree: Any, mesh: Mesh | None) -> Any:
  """Every leaf whole on every device of the mesh (None: unchanged)."""
  if mesh is None:
    return tree
  if jax.process_count() > 1:
    # across processes device_put takes host data (equal in every process);
    # a process-local jax.Array would make a malformed global one
    tree = jax.tree_util.tree_map(
        lambda x: np.asarray(x) if isinstance(x, jax.Array) and not
        jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x, tree)
  return jax.device_put(tree, replicated(mesh))


def shard_rows(x: Any, mesh: Mesh | None) -> Any:
  """Inside jit: constrain every leaf's leading axis to be split over the
  mesh (its length must divide by the device count). None: unchanged."""
  if mesh is None or mesh.devices.size == 1:
    return x

  def constrain(leaf):
    if leaf.shape[0] % mesh.devices.size:
      raise ValueError(f"shard_rows: leading axis {leaf.shape[0]} does not "
                       f"divide over {mesh.devices.size} devices")
    return jax.lax.with_sharding_constraint(leaf, rows(mesh))

  return jax.tree_util.tree_map(constrain, x)
