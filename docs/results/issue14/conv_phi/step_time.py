"""Seconds per value-iteration step of the conv Phi (plan2vec.input =
"pixels"), the image config's batch (256 uniform + 32 x 8 rollout pairs),
1 000 random 64x64 frames on a random 16-neighbour graph, a target refresh
every 10 steps: the second call of a 10-step chunk, timed.

  python docs/results/issue14/conv_phi/step_time.py
"""
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from experiments.configs import nav
from p2v_jax import graph as graph_lib
from p2v_jax import models
from p2v_jax import plan2vec

config = nav.get_config("c_maze_image")
config.plan2vec.input = "pixels"
p = config.plan2vec
rng = np.random.default_rng(0)
n, k = 1000, 16
frames = rng.integers(0, 256, (n, 64, 64)).astype(np.uint8)
net, params = models.build_embedding(config, frames, 0)
graph = graph_lib.from_neighbors(
    rng.integers(0, n, (n, k)).astype(np.int32), np.ones((n, k), np.float32),
    np.ones((n, k), bool))
optimizer = optax.adam(1e-3)
chunk = plan2vec.make_train_chunk(
    net, optimizer, uniform_batch=p.uniform_batch,
    rollout_agents=p.rollout_agents, rollout_horizon=p.rollout_horizon,
    epsilon=p.epsilon, her_fraction=p.her_fraction, target_tau=p.target_tau,
    steps_per_call=10, refresh_every=10, seed=0, huber_delta=p.huber_delta)
state = plan2vec.init_state(jax.tree_util.tree_map(jnp.array, params),
                            optimizer)
obs = jnp.asarray(frames)
state, metrics = chunk(state, obs, graph)
jax.block_until_ready(metrics)
start = time.perf_counter()
state, metrics = chunk(state, obs, graph)
jax.block_until_ready(metrics)
print(f"{(time.perf_counter() - start) / 10:.3f} s per step")
