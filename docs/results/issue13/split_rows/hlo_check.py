"""The collectives of the image local metric's jitted step with its frames
split over a forced 4-device mesh (2 000 random uint8 64x64x3 frames, the
c_maze_image network and batch): the shapes each one moves.

  .venv/bin/python docs/results/issue13/split_rows/hlo_check.py
"""

import os
import re

os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"

import numpy as np
import optax

from experiments.configs import nav
from p2v_jax import local_metric as lm_lib
from p2v_jax import mesh as mesh_lib
from p2v_jax import models
from p2v_jax.data import pairs as pairs_lib
from p2v_jax.data.dataset import TrajectoryDataset


def main():
  n = 2000
  rng = np.random.default_rng(0)
  ds = TrajectoryDataset(
      obs=rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8),
      traj_id=np.repeat(np.arange(n // 10), 10).astype(np.int32),
      t=np.tile(np.arange(10), n // 10).astype(np.int32))
  config = nav.get_config("c_maze_image")
  c = config.local_metric
  mesh = mesh_lib.data_mesh(4)
  tables = pairs_lib.build_pair_tables(ds, np.arange(n // 10), c.max_k)
  metric, params = models.build_local_metric(config, ds.obs, 0)
  optimizer = optax.adam(c.learning_rate)
  chunk = lm_lib.make_train_chunk(metric, optimizer, c.batch_size,
                                  c.steps_per_call, 0, stepwise=True,
                                  mesh=mesh)
  state = mesh_lib.replicate(lm_lib.init_state(params, optimizer), mesh)
  data = lm_lib.PairData.from_tables(ds.obs, tables, mesh)
  hlo = chunk._step.lower(state, data).compile().as_text()
  for op in ("all-gather", "all-reduce", "all-to-all", "collective-permute"):
    pattern = re.compile(r"^\s*\S+ = (.*?) " + op + r"(-start)?\(")
    shapes = [m.group(1) for m in map(pattern.match, hlo.splitlines()) if m]
    frames = [x for x in shapes if "u8[" in x]
    print(f"{op}: {len(shapes)} ops; those moving uint8 frames: {frames}; "
          f"the rest's shapes: {sorted(set(shapes) - set(frames))}")


if __name__ == "__main__":
  main()
