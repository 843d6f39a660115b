"""The image config's Plan2Vec chunk (an MLP Phi over the local metric's
features, no convolution) compiles to the same HLO with and without
xla_options.CONV_PROGRAMS. Random features and graph of the run's shapes.

  python docs/results/issue13/conv_eigen/p2v_same_hlo.py
"""
import re, sys, jax, jax.numpy as jnp, numpy as np, optax
from p2v_jax import plan2vec as p2v_lib, models, graph as graph_lib
sys.path.insert(0, "experiments/configs"); import nav
config = nav.get_config("c_maze_image")
c = config.plan2vec
rng = np.random.default_rng(0)
N, K = 10000, 256
inputs = rng.normal(size=(N, 32)).astype(np.float32)
idx = rng.integers(0, N, size=(N, K)).astype(np.int32); score = rng.random((N, K)).astype(np.float32)
valid = rng.random((N, K)) < 0.2
graph = graph_lib.from_neighbors(idx, score, valid, 1.0, 0.0)
net, params = models.build_embedding(config, inputs, 7)
opt = optax.adam(1e-3)
chunk = p2v_lib.make_train_chunk(net, opt, uniform_batch=c.uniform_batch, rollout_agents=c.rollout_agents,
   rollout_horizon=c.rollout_horizon, epsilon=c.epsilon, her_fraction=c.her_fraction, target_tau=c.target_tau,
   steps_per_call=c.steps_per_call, refresh_every=c.refresh_every, seed=0, huber_delta=c.huber_delta)
obs = jnp.asarray(inputs)
state = p2v_lib.init_state(params, opt)
strip = lambda t: re.sub(r", metadata=\{[^}]*\}", "", t)
ours = chunk.lower(state, obs, graph, None).compile()
theirs = jax.jit(chunk.__wrapped__, donate_argnums=0).lower(state, obs, graph, None).compile()
print("same HLO:", strip(ours.as_text()) == strip(theirs.as_text()), len(ours.as_text()), len(theirs.as_text()))
