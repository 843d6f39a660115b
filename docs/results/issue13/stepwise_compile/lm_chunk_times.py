"""The image local metric's train chunk (10 steps per call) as an unrolled
scan and as `training.StepwiseChunk` (one jitted step called 10 times):
first call (compile + run) and mean of the next three calls, in seconds.

  python docs/results/issue13/stepwise_compile/lm_chunk_times.py DATASET.npz

DATASET.npz: a c_maze image dataset (10 000 frames). The stepwise chunk is
built with mesh_groups=1 and no mesh, the one way make_train_chunk gives it.

Run at `df0bd5f`'s tree: it calls make_train_chunk(..., unroll=True), the
argument that chose the unrolled chunk then. Since 99e3385 the conv
learners always train stepwise, and the argument is `stepwise`
(run it from a worktree of that commit to repeat the measurement).
"""
import sys
import time

import jax
import jax.numpy as jnp
import optax

from experiments.configs import nav
from p2v_jax import local_metric as lm_lib
from p2v_jax import models
from p2v_jax.data import pairs as pairs_lib
from p2v_jax.data.dataset import TrajectoryDataset


def main(path):
  ds = TrajectoryDataset.load(path)
  config = nav.get_config("c_maze_image")
  c = config.local_metric
  ids, _ = pairs_lib.split_trajectories(ds, c.holdout_fraction, 0)
  tables = pairs_lib.build_pair_tables(ds, ids, c.max_k)
  data = lm_lib.PairData.from_tables(jnp.asarray(ds.obs), tables)
  for mode, groups in (("unrolled scan", 0), ("stepwise", 1)):
    metric, params = models.build_local_metric(config, ds.obs, 0)
    optimizer = optax.adam(c.learning_rate)
    chunk = lm_lib.make_train_chunk(metric, optimizer, c.batch_size,
                                    c.steps_per_call, 0, unroll=True,
                                    mesh_groups=groups)
    state = lm_lib.init_state(params, optimizer)
    start = time.perf_counter()
    state, metrics = chunk(state, data)
    jax.block_until_ready(metrics)
    first = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(3):
      state, metrics = chunk(state, data)
    jax.block_until_ready(metrics)
    print(f"{mode}: first call {first:.2f} s, then "
          f"{(time.perf_counter() - start) / 3:.3f} s per call of "
          f"{c.steps_per_call} steps")


if __name__ == "__main__":
  main(sys.argv[1])
