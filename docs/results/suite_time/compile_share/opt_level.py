"""Seconds to compile one Plan2Vec training chunk (state input, 200 nodes,
25 steps per call) under XLA_FLAGS given on the command line; run once per
setting, each in a fresh process:

  for f in "" --xla_backend_optimization_level=0; do
    XLA_FLAGS="$f" python docs/results/suite_time/compile_share/opt_level.py; done
"""
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                "..", "..", "..", ".."))

import jax.numpy as jnp
import numpy as np
import optax

from experiments.configs import nav
from p2v_jax import graph as graph_lib
from p2v_jax import models
from p2v_jax import plan2vec as p2v_lib


def lowered_chunk(inputs: np.ndarray, seed: int = 0):
  """Plan2Vec's training chunk over `inputs` [N, 2] (a random 16-edge
  graph on N nodes, 25 steps per call), lowered and not yet compiled."""
  config = nav.get_config("c_maze_state")
  p = config.plan2vec
  rng = np.random.default_rng(0)
  n = inputs.shape[0]
  graph = graph_lib.from_neighbors(
      rng.integers(0, n, (n, 16)).astype(np.int32),
      rng.uniform(0.1, 1.0, (n, 16)).astype(np.float32),
      np.ones((n, 16), bool))
  net, params = models.build_embedding(config, inputs, 7)
  optimizer = optax.adam(p.learning_rate)
  chunk = p2v_lib.make_train_chunk(
      net, optimizer, uniform_batch=p.uniform_batch,
      rollout_agents=p.rollout_agents, rollout_horizon=p.rollout_horizon,
      epsilon=p.epsilon, her_fraction=p.her_fraction,
      target_tau=p.target_tau, steps_per_call=25, refresh_every=1,
      seed=seed, huber_delta=p.huber_delta)
  return chunk.lower(p2v_lib.init_state(params, optimizer),
                     jnp.asarray(inputs), graph)


def main():
  inputs = np.random.default_rng(0).uniform(size=(200, 2))
  lowered = lowered_chunk(inputs.astype(np.float32))
  start = time.perf_counter()
  lowered.compile()
  print(f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r} compile "
        f"{time.perf_counter() - start:.2f} s")


if __name__ == "__main__":
  main()
