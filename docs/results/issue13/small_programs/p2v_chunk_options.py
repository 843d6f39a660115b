"""The c_maze state Plan2Vec chunk (50 steps, 10 000 nodes) under XLA:CPU
compiler options, and with JAX's threefry lowered unrolled on CPU (JAX
lowers it as a 5-trip while loop there; a step draws about a dozen times).
Each variant is its own jitted chunk from the same restored parameters,
called in turn in one process; the parameters after the first call and
every chunk's metrics are compared bit for bit with the default's.

  python docs/results/issue13/small_programs/p2v_chunk_options.py WORKDIR ROUNDS
WORKDIR: a finished c_maze_state run (closed loop and practice off).
"""
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax._src.interpreters import mlir  # private: the unrolled-threefry variant only
from jax._src.random import threefry2x32

from experiments.configs import nav
from p2v_jax import pipeline
from p2v_jax import plan2vec as p2v
from p2v_jax import xla_options

STEPS = 50
OPTIONS = {
    "default": {},
    "concurrency-optimized scheduler on": {
        "xla_cpu_enable_concurrency_optimized_scheduler": True},
    "concurrency-optimized scheduler off": {
        "xla_cpu_enable_concurrency_optimized_scheduler": False},
    "prefer vector width 512": {"xla_cpu_prefer_vector_width": 512},
    "Eigen single-threaded": {"xla_cpu_multi_thread_eigen": False},
}

cfg = nav.get_config("c_maze_state")
cfg.eval.closed_loop_episodes = 0
cfg.agent.practice_episodes = 0
run = pipeline.load_trained(cfg, sys.argv[1])
c = cfg.plan2vec
inputs = jnp.asarray(run.inputs)
conv_options = xla_options.conv_compiler_options()


def build(extra):
  """A fresh jitted chunk compiled with `extra` options, called once."""
  xla_options.conv_compiler_options = lambda: {**conv_options, **extra}
  opt = optax.adam(1e-3)
  chunk = p2v.make_train_chunk(
      run.net, opt, uniform_batch=c.uniform_batch,
      rollout_agents=c.rollout_agents, rollout_horizon=c.rollout_horizon,
      epsilon=c.epsilon, her_fraction=c.her_fraction,
      target_tau=c.target_tau, steps_per_call=STEPS, refresh_every=1,
      seed=0, huber_delta=1.0)
  box = [p2v.init_state(jax.tree.map(jnp.array, run.params), opt)]
  start = time.perf_counter()
  box[0], metrics = chunk(box[0], inputs, run.graph)
  jax.block_until_ready(box[0])
  first = time.perf_counter() - start
  params = np.concatenate([np.ravel(np.asarray(leaf))
                           for leaf in jax.tree.leaves(box[0].params)])

  def call():
    box[0], m = chunk(box[0], inputs, run.graph)
    return {k: float(v) for k, v in m.items()}
  return call, first, params, {k: float(v) for k, v in metrics.items()}


variants = {name: build(extra) for name, extra in OPTIONS.items()}
mlir.register_lowering(threefry2x32.threefry2x32_p,
                       threefry2x32._threefry2x32_lowering_rule,
                       platform="cpu")
variants["threefry unrolled"] = build({})
_, _, ref_params, ref_metrics = variants["default"]
times = {name: [] for name in variants}
metrics = {name: [] for name in variants}
for _ in range(int(sys.argv[2])):
  for name, (call, _, _, _) in variants.items():
    start = time.perf_counter()
    metrics[name].append(call())
    times[name].append((time.perf_counter() - start) / STEPS * 1e3)
print(f"{inputs.shape[0]} nodes, {STEPS} steps a call, {sys.argv[2]} "
      f"interleaved calls each after the first")
for name, (_, first, params, first_metrics) in variants.items():
  same = (np.array_equal(params, ref_params) and first_metrics == ref_metrics
          and metrics[name] == metrics["default"])
  ts = times[name]
  print(f"{name}: median {np.median(ts):.2f} ms/step (min {min(ts):.2f}, "
        f"max {max(ts):.2f}); first call {first:.1f} s; "
        f"same bits as default: {same}")
