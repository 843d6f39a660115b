"""Where a Plan2Vec step's time goes (c_maze state, 10 000 nodes): the
jitted 50-step chunk at refresh periods 1 and 10, and the refresh alone
(embed_all of every node, 50 times in one jit), interleaved in one process
so the machine's drift hits each alike.

  python docs/results/issue13/refresh_period/step_split.py WORKDIR
WORKDIR: a finished c_maze_state run made with --config.eval.baselines="()"
--config.eval.closed_loop_episodes=0 --config.agent.practice_episodes=0.
"""
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from experiments.configs import nav
from p2v_jax import pipeline
from p2v_jax import plan2vec as p2v

cfg = nav.get_config("c_maze_state")
cfg.eval.closed_loop_episodes = 0
cfg.agent.practice_episodes = 0
cfg.eval.baselines = ()  # as the WORKDIR run: --config.eval.baselines="()"
run = pipeline.load_trained(cfg, sys.argv[1])
c = cfg.plan2vec
inputs = jnp.asarray(run.inputs)
params = jax.tree.map(jnp.array, run.params)
STEPS = 50


def build_chunk(period):
  opt = optax.adam(1e-3)
  chunk = p2v.make_train_chunk(
      run.net, opt, uniform_batch=c.uniform_batch,
      rollout_agents=c.rollout_agents, rollout_horizon=c.rollout_horizon,
      epsilon=c.epsilon, her_fraction=c.her_fraction,
      target_tau=c.target_tau, steps_per_call=STEPS, refresh_every=period,
      seed=0, huber_delta=1.0)
  box = [p2v.init_state(jax.tree.map(jnp.array, params), opt)]

  def call():
    box[0], m = chunk(box[0], inputs, run.graph)
    return m
  return call


@jax.jit
def refresh_only(params, obs):
  def body(acc, _):
    # the input depends on the carry, so XLA cannot hoist the embedding
    # out of the loop and compute it once
    emb = p2v.embed_all(run.net, params, obs + acc * 1e-30)
    return acc + emb[0, 0], None
  return jax.lax.scan(body, jnp.float32(0), None, length=STEPS)[0]


batch = c.uniform_batch + c.rollout_agents * c.rollout_horizon
example_target = jax.vmap(p2v.bellman_target)
graph = run.graph


@jax.jit
def rollouts_only(node_emb):
  def body(acc, i):
    x, g = p2v.rollout_pairs(jax.random.fold_in(jax.random.key(0), i),
                             node_emb + acc * 1e-30, graph, c.rollout_agents,
                             c.rollout_horizon, c.epsilon, c.her_fraction)
    return acc + (x[0] + g[0]).astype(jnp.float32), None
  return jax.lax.scan(body, jnp.float32(0), jnp.arange(STEPS))[0]


@jax.jit
def targets_only(node_emb):
  def body(acc, i):
    k1, k2 = jax.random.split(jax.random.fold_in(jax.random.key(1), i))
    x = jax.random.randint(k1, (batch,), 0, graph.num_nodes)
    g = jax.random.randint(k2, (batch,), 0, graph.num_nodes)
    emb = node_emb + acc * 1e-30
    t = example_target(emb[graph.idx[x]], emb[g], graph.cost[x],
                       graph.mask[x], x == g)
    return acc + jnp.sum(jnp.where(jnp.isfinite(t), t, 0.0)), None
  return jax.lax.scan(body, jnp.float32(0), jnp.arange(STEPS))[0]


@jax.jit
def gradients_only(params, obs):
  def loss(p, x, g, t):
    model = run.net.bind(p)
    d = jnp.sqrt(jnp.sum((model(obs[x]) - model(obs[g])) ** 2, -1) + 1e-12)
    return jnp.mean((d - t) ** 2)

  def body(acc, i):
    k1, k2 = jax.random.split(jax.random.fold_in(jax.random.key(2), i))
    x = jax.random.randint(k1, (batch,), 0, obs.shape[0])
    g = jax.random.randint(k2, (batch,), 0, obs.shape[0])
    grads = jax.grad(loss)(jax.tree.map(lambda a: a + acc * 1e-30, params),
                           x, g, jnp.ones(batch))
    return acc + sum(jnp.sum(l) for l in jax.tree.leaves(grads)), None
  return jax.lax.scan(body, jnp.float32(0), jnp.arange(STEPS))[0]


node_emb = p2v.embed_all(run.net, params, inputs)
variants = {"chunk, refresh_every=1": build_chunk(1),
            "chunk, refresh_every=10": build_chunk(10),
            "embed_all of all nodes alone": lambda: refresh_only(params,
                                                                 inputs),
            "rollouts alone (32 agents x 8 steps)": lambda: rollouts_only(
                node_emb),
            f"Bellman targets alone ({batch} pairs)": lambda: targets_only(
                node_emb),
            f"gradient alone ({batch} pairs, L2 loss)": lambda: gradients_only(
                params, inputs)}
for call in variants.values():
  # compile; twice: with parameters restored from a checkpoint the chunk's
  # second call compiled again before 7f3e03f (training.init_state)
  jax.block_until_ready(call())
  jax.block_until_ready(call())
times = {k: [] for k in variants}
for _ in range(10):
  for name, call in variants.items():
    t = time.perf_counter()
    jax.block_until_ready(call())
    times[name].append((time.perf_counter() - t) / STEPS * 1e3)
print(f"nodes {inputs.shape[0]}, inputs {inputs.shape[1]}, "
      f"{STEPS} steps per call, 10 interleaved calls each")
for name, ts in times.items():
  print(f"{name}: median {np.median(ts):.2f} ms/step, "
        f"min {min(ts):.2f}, max {max(ts):.2f}")
