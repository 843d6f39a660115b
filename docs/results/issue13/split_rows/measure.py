"""The image local metric's frames on a forced 4-device CPU mesh:
replicated on every device (before) against split by rows
(`mesh_lib.split_rows`, now), same seed, same steps.

  XLA_FLAGS=--xla_force_host_platform_device_count=4 \
      .venv/bin/python docs/results/issue13/split_rows/measure.py [N] [STEPS]

Prints one JSON line: bytes of frames per device, the process's RSS growth
when the frames are placed, steady seconds per training call (best of
the repeats, the two placements interleaved) and the largest difference
between the two placements' chunk losses. Frames are random uint8
64x64x3 (the c_maze image shape); c_maze_image's network and batch.
"""

import json
import resource
import sys
import time

import jax
import numpy as np
import optax

from experiments.configs import nav
from p2v_jax import local_metric as lm_lib
from p2v_jax import mesh as mesh_lib
from p2v_jax import models
from p2v_jax.data import pairs as pairs_lib
from p2v_jax.data.dataset import TrajectoryDataset


def rss_mb() -> float:
  with open("/proc/self/status") as f:
    for line in f:
      if line.startswith("VmRSS:"):
        return int(line.split()[1]) / 1024
  return float("nan")


def main():
  n = int(sys.argv[1]) if len(sys.argv) > 1 else 10_000
  calls = int(sys.argv[2]) if len(sys.argv) > 2 else 4
  rng = np.random.default_rng(0)
  frames = rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8)
  traj = n // 10
  ds = TrajectoryDataset(
      obs=frames, traj_id=np.repeat(np.arange(traj), 10).astype(np.int32),
      t=np.tile(np.arange(10), traj).astype(np.int32))
  config = nav.get_config("c_maze_image")
  c = config.local_metric
  mesh = mesh_lib.data_mesh(4)
  tables = pairs_lib.build_pair_tables(ds, np.arange(traj), c.max_k)
  metric, params = models.build_local_metric(config, ds.obs, 0)
  optimizer = optax.adam(c.learning_rate)
  chunk = lm_lib.make_train_chunk(metric, optimizer, c.batch_size,
                                  c.steps_per_call, 0, stepwise=True,
                                  mesh=mesh)
  placements, out = {}, {"n": n, "devices": 4, "batch": c.batch_size,
                         "steps_per_call": c.steps_per_call}
  for name in ("replicated", "split"):
    before = rss_mb()
    if name == "replicated":
      data = mesh_lib.replicate(lm_lib.PairData.from_tables(ds.obs, tables),
                                mesh)
    else:
      data = lm_lib.PairData.from_tables(ds.obs, tables, mesh)
    jax.block_until_ready(data.obs)
    out[f"{name}_frame_bytes_per_device"] = max(
        s.data.nbytes for s in data.obs.addressable_shards)
    out[f"{name}_rss_growth_mb"] = round(rss_mb() - before, 1)
    # a host copy each: the chunk donates its state
    state = mesh_lib.replicate(lm_lib.init_state(
        jax.tree_util.tree_map(np.array, params), optimizer), mesh)
    placements[name] = [data, state, [], []]
  for _ in range(calls):
    for name, slot in placements.items():
      start = time.perf_counter()
      slot[1], metrics = chunk(slot[1], slot[0])
      loss = float(metrics["local_metric/loss"])
      slot[2].append(time.perf_counter() - start)
      slot[3].append(loss)
  for name, (_, _, seconds, losses) in placements.items():
    out[f"{name}_seconds_per_call"] = round(min(seconds[1:]), 4)
    out[f"{name}_losses"] = losses
  rel = [abs(a - b) / abs(a) for a, b in zip(out["replicated_losses"],
                                             out["split_losses"])]
  out["max_relative_loss_difference"] = max(rel)
  out["peak_rss_mb"] = round(
      resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
  print(json.dumps(out))


if __name__ == "__main__":
  main()
