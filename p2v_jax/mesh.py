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
import jax.numpy as jnp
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


def split_rows(x: np.ndarray, mesh: Mesh | None) -> Any:
  """x [N, ...] as one array whose rows are split over the mesh's devices:
  each holds ceil(N / D) consecutive rows (the last device's tail padded
  with copies of row 0, rows >= N, which nothing should index). Each
  process reads only the rows of its own devices from `x`. Indexing it
  inside jit (`x[idx]`) is left to the compiler, which gathers on each
  device the rows it holds and sums the masked parts in one all-reduce, so
  no device ever holds all N rows. None, or one device: `x` on the default
  device, unpadded."""
  if mesh is None or mesh.devices.size == 1:
    return jnp.asarray(x)
  n, parts = x.shape[0], mesh.devices.size
  padded = -(-n // parts) * parts

  def local_rows(index):
    lo, hi, _ = index[0].indices(padded)
    part = np.asarray(x[lo:min(hi, n)])
    if hi > n:
      part = np.concatenate([part, np.repeat(x[:1], hi - max(lo, n), 0)])
    return part

  return jax.make_array_from_callback((padded, *x.shape[1:]), rows(mesh),
                                      local_rows)


def process_row_ranges(n: int, mesh: Mesh) -> list[tuple[int, int]]:
  """[lo, hi) of the rows of [0, n) that each process's devices hold under
  `split_rows`, by process index (a process's devices are consecutive in
  the mesh, as `data_mesh` orders them)."""
  per = -(-n // mesh.devices.size)
  ranges: dict[int, tuple[int, int]] = {}
  for i, device in enumerate(mesh.devices.flat):
    lo, hi = min(i * per, n), min((i + 1) * per, n)
    p = int(device.process_index)
    if p in ranges and ranges[p][1] != lo:
      raise ValueError(f"process_row_ranges: process {p}'s devices are not "
                       "consecutive in the mesh")
    ranges[p] = (ranges[p][0], hi) if p in ranges else (lo, hi)
  return [ranges.get(p, (n, n)) for p in range(jax.process_count())]


def gather_process_rows(local: np.ndarray, n: int, mesh: Mesh | None = None,
                        ranges: list[tuple[int, int]] | None = None
                        ) -> np.ndarray:
  """This process's rows of an [n, ...] result (`local`, its
  `process_row_ranges` entry, or its entry of `ranges`: consecutive
  [lo, hi) per process covering [0, n)) gathered with every other
  process's into the whole [n, ...], on every process. Collective: every
  process calls it. One process: `local`, which is then all n rows."""
  if jax.process_count() == 1:
    return np.asarray(local)
  ranges = ranges or process_row_ranges(n, mesh or data_mesh())
  lo, hi = ranges[jax.process_index()]
  if len(local) != hi - lo:
    raise ValueError(f"gather_process_rows: {len(local)} local rows, this "
                     f"process holds [{lo}, {hi})")
  block = max(b - a for a, b in ranges)
  padded = np.zeros((block, *local.shape[1:]), local.dtype)
  padded[:len(local)] = local
  # pylint: disable-next=import-outside-toplevel
  from jax.experimental import multihost_utils
  gathered = np.asarray(multihost_utils.process_allgather(padded))
  return np.concatenate([gathered[p, :b - a]
                         for p, (a, b) in enumerate(ranges)])


def by_process_rows(fn, n: int, mesh: Mesh | None = None) -> np.ndarray:
  """`fn(lo, hi)` -> [hi - lo, ...] run on this process's rows of [0, n)
  only (`process_row_ranges`), gathered into the whole [n, ...] on every
  process (`gather_process_rows`). One process: `fn(0, n)`."""
  if jax.process_count() == 1:
    return np.asarray(fn(0, n))
  mesh = mesh or data_mesh()
  lo, hi = process_row_ranges(n, mesh)[jax.process_index()]
  return gather_process_rows(np.asarray(fn(lo, hi)), n, mesh)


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


def _ordered_mean(stacked: jax.Array) -> jax.Array:
  """Mean over the leading axis, added in index order (one fixed order
  however the mesh is laid out)."""
  total = stacked[0]
  for i in range(1, stacked.shape[0]):
    total = total + stacked[i]
  return total / stacked.shape[0]


def _per_group(fn, groups: int, mesh: Mesh | None, replicated_args,
               batch) -> Any:
  """`fn(*replicated_args, *group)` for each of `groups` equal slices of
  `batch` (leaves [B, ...]), stacked: leaves [groups, ...].

  Each device runs its own groups one by one (an unrolled loop, so conv
  nets stay out of a while loop) on [B / groups, ...] rows, the same
  computation whichever device and mesh size runs it; the results are then
  gathered. On one device (mesh None) the same groups run in the same loop.
  """
  lengths = {leaf.shape[0] for leaf in jax.tree_util.tree_leaves(batch)}
  if len(lengths) != 1 or lengths.pop() % groups:
    raise ValueError(f"grouped batch: leading axes "
                     f"{[x.shape for x in jax.tree_util.tree_leaves(batch)]}"
                     f" must be equal and divide into {groups} groups")
  split = jax.tree_util.tree_map(
      lambda a: a.reshape(groups, a.shape[0] // groups, *a.shape[1:]), batch)

  def local(args, part):
    n = jax.tree_util.tree_leaves(part)[0].shape[0]
    outs = []
    for i in range(n):
      rows_i = jax.tree_util.tree_map(lambda a: a[i], part)  # noqa: B023
      if outs:
        # chain each group behind the last one: XLA would otherwise merge
        # the groups' matmuls on a device that runs several (and a merged
        # matmul adds in another order)
        rows_i, _ = jax.lax.optimization_barrier((rows_i, outs[-1]))
      outs.append(fn(*args, *rows_i))
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *outs)
    if mesh is None or mesh.devices.size == 1:
      return stacked
    return jax.lax.all_gather(stacked, AXIS, tiled=True)

  if mesh is None or mesh.devices.size == 1:
    return local(replicated_args, split)
  if groups % mesh.devices.size:
    raise ValueError(f"mesh_groups={groups} does not divide over "
                     f"{mesh.devices.size} devices")
  return jax.shard_map(local, mesh=mesh, in_specs=(PartitionSpec(),
                                                   PartitionSpec(AXIS)),
                       out_specs=PartitionSpec(), check_vma=False)(
                           replicated_args, split)


def grouped_value_and_grad(loss_fn, groups: int, mesh: Mesh | None):
  """`jax.value_and_grad(loss_fn, has_aux=True)` of a batch mean, computed
  so that it is bit-identical on every mesh whose size divides `groups`.

  `loss_fn(params, *batch) -> (mean loss, aux)`; the returned
  `f(params, *batch, shared=None)` gives ((loss, aux), grads) with loss
  and grads the mean over `groups` equal slices of the batch, added in a
  fixed order; aux leaves that are scalars per slice are averaged the same
  way, per-example ones [b, ...] put back together ([B, ...]). With
  `shared` (replicated values, not split) the loss is called as
  `loss_fn(params, shared, *batch)`. The compiler's own data parallelism
  (`shard_rows`) reduces the gradient in an order that depends on the
  device count, which the optimiser then amplifies; this costs smaller
  matmuls instead.
  """
  value_and_grad = jax.value_and_grad(loss_fn, has_aux=True)

  def f(params, *batch, shared=None):
    args = (params,) if shared is None else (params, shared)
    (loss, aux), grads = _per_group(value_and_grad, groups, mesh, args,
                                    batch)
    aux = jax.tree_util.tree_map(
        lambda a: _ordered_mean(a) if a.ndim == 1 else a.reshape(
            a.shape[0] * a.shape[1], *a.shape[2:]), aux)
    return (_ordered_mean(loss), aux), jax.tree_util.tree_map(
        _ordered_mean, grads)

  return f


def grouped_rows(fn, groups: int, mesh: Mesh | None, x: Any) -> Any:
  """`fn(x)` for a row-wise `fn` (leaves [B, ...] -> [B, ...]), in
  `groups` fixed slices: bit-identical on every mesh whose size divides
  `groups` (see `grouped_value_and_grad`)."""
  out = _per_group(fn, groups, mesh, (), (x,))
  return jax.tree_util.tree_map(
      lambda a: a.reshape(a.shape[0] * a.shape[1], *a.shape[2:]), out)



def isolated(fn):
  """`fn` with optimisation barriers around its inputs and outputs, so the
  compiler fuses it with nothing else. Where fusions end decides where
  the CPU backend contracts a * b + c into one rounding (FMA), and a mesh
  of several devices ends them elsewhere than one device (its collectives
  split them): an optimiser update fused with the gradient's mean comes out
  in other bits on 1 and on 2 devices."""
  def wrapped(*args):
    return jax.lax.optimization_barrier(fn(*jax.lax.optimization_barrier(
        args)))
  return wrapped
