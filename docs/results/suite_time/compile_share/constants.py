"""Whether a Plan2Vec chunk's lowered program changes with the data's
normalisation statistics or with the seed (both closed over, so HLO
constants): `python docs/results/suite_time/compile_share/constants.py`."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                "..", "..", "..", ".."))
import jax.numpy as jnp
import numpy as np
import optax

from experiments.configs import nav
from p2v_jax import graph as graph_lib
from p2v_jax import models
from p2v_jax import plan2vec as p2v_lib

config = nav.get_config("c_maze_state"); p = config.plan2vec
rng = np.random.default_rng(0); n = 200
graph = graph_lib.from_neighbors(rng.integers(0, n, (n, 16)).astype(np.int32),
    rng.uniform(0.1, 1.0, (n, 16)).astype(np.float32), np.ones((n, 16), bool))
def text(inputs, seed):
  net, params = models.build_embedding(config, inputs, 7)
  opt = optax.adam(p.learning_rate)
  chunk = p2v_lib.make_train_chunk(net, opt, uniform_batch=p.uniform_batch,
      rollout_agents=p.rollout_agents, rollout_horizon=p.rollout_horizon, epsilon=p.epsilon,
      her_fraction=p.her_fraction, target_tau=p.target_tau, steps_per_call=25, refresh_every=1, seed=seed,
      huber_delta=p.huber_delta)
  return chunk.lower(p2v_lib.init_state(params, opt), jnp.asarray(inputs), graph).as_text()
a = rng.uniform(size=(n, 2)).astype(np.float32)
b = a * 3.0 + 1.0
ta, tb, tc = text(a, 0), text(b, 0), text(a, 1)
print("data changes HLO:", ta != tb, " seed changes HLO:", ta != tc)
