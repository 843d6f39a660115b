"""Plan2Vec's jitted chunk (c_maze state, 10 000 nodes) with today's
embed_all against the old chunking (8 192-row chunks, padded whole: 16 384
rows), in one process, interleaved, so the machine's drift hits both.
  python p2v_step_ab.py WORKDIR   (a finished c_maze_state run)"""
import sys, time
import jax, jax.numpy as jnp, numpy as np, optax
from p2v_jax import pipeline, plan2vec as p2v
from experiments.configs import nav

cfg = nav.get_config("c_maze_state")
cfg.eval.closed_loop_episodes = 0; cfg.agent.practice_episodes = 0
run = pipeline.load_trained(cfg, sys.argv[1])
c = cfg.plan2vec
inputs = jnp.asarray(run.inputs)
today = p2v.embed_all


def old_chunking(net, params, obs, chunk_size=None, mesh=None, mesh_groups=0):
  n = obs.shape[0]
  padded_n = -(-n // 8192) * 8192  # what 8 192-row chunks embedded
  obs = jnp.concatenate([obs, jnp.repeat(obs[:1], padded_n - n, axis=0)])
  return today(net, params, obs, 8192, mesh, mesh_groups)[:n]


def build(embed):
  p2v.embed_all = embed  # read when the chunk is traced
  opt = optax.adam(1e-3)
  chunk = p2v.make_train_chunk(
      run.net, opt, uniform_batch=c.uniform_batch,
      rollout_agents=c.rollout_agents, rollout_horizon=c.rollout_horizon,
      epsilon=c.epsilon, her_fraction=c.her_fraction,
      target_tau=c.target_tau, steps_per_call=50, refresh_every=1, seed=0,
      huber_delta=1.0)
  state = p2v.init_state(jax.tree.map(jnp.array, run.params), opt)
  state, m = chunk(state, inputs, run.graph)
  jax.block_until_ready(m)
  p2v.embed_all = today
  return [chunk, state]


variants = {"today": build(today), "old_chunking": build(old_chunking)}
times = {k: [] for k in variants}
for _ in range(10):
  for name, v in variants.items():
    t = time.perf_counter()
    v[1], m = v[0](v[1], inputs, run.graph)
    jax.block_until_ready(m)
    times[name].append((time.perf_counter() - t) / 50 * 1e3)
for name, ts in times.items():
  print(f"{name}: median {np.median(ts):.2f} ms/step, min {min(ts):.2f} "
        f"(10 calls of 50 steps, interleaved)")
print(f"today / old: {np.median(times['today']) / np.median(times['old_chunking']):.2f}")
