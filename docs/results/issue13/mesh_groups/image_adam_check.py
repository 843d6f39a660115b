"""The image local metric's train chunk with mesh_groups=4 on 1 and on 2
forced devices: loss equality and the largest parameter difference after
each of three calls.

  python image_adam_check.py DATASET.npz sgd|adam STEPS_PER_CALL

Run at `08c11fc`'s tree: it calls make_train_chunk(..., unroll=True), the
argument that chose the unrolled chunk then. Since 99e3385 the conv
learners always train stepwise, and the argument is `stepwise`
(run it from a worktree of that commit to repeat the measurement).
"""
import os
import sys

os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"

import jax
import numpy as np
import optax

from experiments.configs import nav
from p2v_jax import local_metric as lm_lib
from p2v_jax import mesh as mesh_lib
from p2v_jax import models
from p2v_jax.data import pairs as pairs_lib
from p2v_jax.data.dataset import TrajectoryDataset


def run(ds, config, devices, optimizer, steps_per_call):
  c = config.local_metric
  ids, _ = pairs_lib.split_trajectories(ds, c.holdout_fraction, config.seed)
  tables = pairs_lib.build_pair_tables(ds, ids, c.max_k)
  mesh = mesh_lib.data_mesh(devices)
  metric, params = models.build_local_metric(config, ds.obs, config.seed)
  chunk = lm_lib.make_train_chunk(metric, optimizer, c.batch_size,
                                  steps_per_call, config.seed, unroll=True,
                                  mesh=mesh, mesh_groups=4)
  state = mesh_lib.replicate(lm_lib.init_state(params, optimizer), mesh)
  data = mesh_lib.replicate(lm_lib.PairData.from_tables(ds.obs, tables),
                            mesh)
  out = []
  for _ in range(3):
    state, metrics = chunk(state, data)
    out.append((float(metrics["local_metric/loss"]),
                jax.device_get(state.params)))
  return out


def main(path, opt_name, steps_per_call):
  config = nav.get_config("c_maze_image")
  ds = TrajectoryDataset.load(path)
  make = lambda: (optax.sgd(1e-3) if opt_name == "sgd"
                  else optax.adam(config.local_metric.learning_rate))
  one = run(ds, config, 1, make(), steps_per_call)
  two = run(ds, config, 2, make(), steps_per_call)
  for call, ((loss_a, pa), (loss_b, pb)) in enumerate(zip(one, two)):
    diff = max(float(np.max(np.abs(a - b))) for a, b in zip(
        jax.tree_util.tree_leaves(pa), jax.tree_util.tree_leaves(pb)))
    print(f"{opt_name}, {steps_per_call} steps per call, call {call}: "
          f"losses equal {loss_a == loss_b}, largest parameter difference "
          f"{diff:.3g}")


if __name__ == "__main__":
  main(sys.argv[1], sys.argv[2], int(sys.argv[3]))
