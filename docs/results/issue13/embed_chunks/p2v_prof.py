"""Times Plan2Vec's jitted chunk on a finished c_maze_state run, with variants."""
import sys, time, json
import jax, jax.numpy as jnp, numpy as np, optax
from p2v_jax import pipeline, models, plan2vec as p2v, training
from experiments.configs import nav
cfg = nav.get_config("c_maze_state")
cfg.eval.closed_loop_episodes = 0; cfg.agent.practice_episodes = 0
run = pipeline.load_trained(cfg, "/work/runs/state_head")
c = cfg.plan2vec
inputs = jnp.asarray(run.inputs); graph = run.graph
print("inputs", inputs.shape, "graph", graph.idx.shape)
net, params = models.build_embedding(cfg, run.inputs, 7)
def time_variant(name, **kw):
  args = dict(uniform_batch=c.uniform_batch, rollout_agents=c.rollout_agents,
              rollout_horizon=c.rollout_horizon, epsilon=c.epsilon,
              her_fraction=c.her_fraction, target_tau=c.target_tau,
              steps_per_call=50, refresh_every=1, seed=0, huber_delta=1.0)
  args.update(kw)
  opt = optax.adam(1e-3)
  chunk = p2v.make_train_chunk(net, opt, **args)
  state = p2v.init_state(jax.tree.map(jnp.array, params), opt)
  t = time.perf_counter(); state, m = chunk(state, inputs, graph); jax.block_until_ready(m); t1 = time.perf_counter() - t
  ts = []
  for _ in range(4):
    t = time.perf_counter(); state, m = chunk(state, inputs, graph); jax.block_until_ready(m); ts.append(time.perf_counter() - t)
  print(f"{name}: first {t1:.2f}s, then {min(ts)/args['steps_per_call']*1e3:.2f} ms/step", flush=True)
time_variant("default")
time_variant("refresh50", refresh_every=50)
time_variant("no_rollouts", rollout_agents=0, uniform_batch=512, refresh_every=50)
