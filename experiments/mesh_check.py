r"""Data-parallel stages on a device mesh against one device, same seed.

  XLA_FLAGS=--xla_force_host_platform_device_count=4 \
      python -m experiments.mesh_check --devices=1,4 [--steps=200] \
      [--steps_per_call=50] [--out=F.json]

Each stage runs once per mesh size (p2v_jax/mesh.py; one process, the
first D devices) from the same seed and the same inputs: the state local
metric trained on c_maze rollouts; the batched neighbour search with the
first mesh's trained metric; Plan2Vec value iteration on the first mesh's
graph; the VAE baseline trained on the same states. Prints (and with
--out writes) per mesh size the chunk losses of the trainings (and
Plan2Vec's other logged means: its mean Bellman target and absolute
residual) and a hash of the neighbour lists, the largest relative
loss difference against the first mesh size, whether the lists are
identical, and, end to end, how many neighbour slots differ when each mesh
searches with its own trained metric (gradients averaged in another order
differ in the last bits, which can swap near-tied neighbours). Exits 1
when the local-metric losses differ by more than --tolerance or the lists
differ. Plan2Vec's difference is reported, not required: its training
pairs come from greedy rollouts on the target network's embeddings, and
a last-bit difference there can change which node an argmin picks, so
its losses part after a few chunks (RESULTS.md). With --mesh_groups=G
(every mesh size dividing G) the trainings are bit-identical by
construction and Plan2Vec's and the VAE's losses are required to agree
as well.
"""

import hashlib
import json
import sys

from absl import app
from absl import flags
import jax
import jax.numpy as jnp
import numpy as np
import optax

_DEVICES = flags.DEFINE_list("devices", ["1", "4"], "Mesh sizes to run.")
_STEPS = flags.DEFINE_integer("steps", 200, "Steps of each training stage.")
_ROLLOUTS = flags.DEFINE_integer("rollouts", 100, "c_maze rollouts of 10.")
_TOLERANCE = flags.DEFINE_float("tolerance", 1e-5, "Relative loss tolerance.")
_OUT = flags.DEFINE_string("out", None, "Write the JSON here too.")
_GROUPS = flags.DEFINE_integer(
    "mesh_groups", 0, "> 0: the trainings' gradients (and Plan2Vec's "
    "refresh) in this many fixed slices (config.mesh_groups), which makes "
    "them bit-identical across mesh sizes that divide it; then Plan2Vec's "
    "and the VAE's losses must agree too.")


_PER_CALL = flags.DEFINE_integer(
    "steps_per_call", 50, "Steps per jitted chunk of each training; every "
    "chunk's logged means are compared.")


def train_metric(mesh, ds, config, steps):
  """The local metric trained on `mesh`: (metric, params, chunk losses)."""
  # pylint: disable=import-outside-toplevel
  from p2v_jax import local_metric as lm_lib
  from p2v_jax import mesh as mesh_lib
  from p2v_jax import models
  from p2v_jax.data import pairs as pairs_lib
  c = config.local_metric
  ids, _ = pairs_lib.split_trajectories(ds, c.holdout_fraction, config.seed)
  tables = pairs_lib.build_pair_tables(ds, ids, c.max_k)
  metric, params = models.build_local_metric(config, ds.obs, config.seed)
  optimizer = optax.adam(c.learning_rate)
  chunk = lm_lib.make_train_chunk(metric, optimizer, c.batch_size,
                                  _PER_CALL.value, config.seed, mesh=mesh,
                                  mesh_groups=_GROUPS.value)
  state = mesh_lib.replicate(lm_lib.init_state(params, optimizer), mesh)
  data = lm_lib.PairData.from_tables(ds.obs, tables, mesh)
  losses = []
  for _ in range(steps // _PER_CALL.value):
    state, metrics = chunk(state, data)
    losses.append(float(metrics["local_metric/loss"]))
  return metric, jax.device_get(state.params), losses


def search(mesh, ds, config, metric, params):
  """Neighbour lists (int32 [N, K]) of the batched search on `mesh`."""
  # pylint: disable=import-outside-toplevel
  from p2v_jax import neighbors as nbr_lib
  g = config.graph
  forced = nbr_lib.trajectory_neighbors(ds.prev_index(), ds.next_index())
  return nbr_lib.search_neighbors(
      metric, params, ds.obs, forced, num_neighbors=g.num_neighbors,
      radius=g.radius, min_score=g.min_score, min_neighbors=g.min_neighbors,
      fallback_radius=g.fallback_radius, chunk_size=g.chunk_size,
      key_block=g.key_block, mesh=mesh)


def train_phi(mesh, config, inputs, graph, steps):
  """Plan2Vec's logged chunk means on `mesh`: {'loss', 'mean_target' (a
  diagnostic outside the gradient), 'abs_residual'}, one value a chunk."""
  # pylint: disable=import-outside-toplevel
  from p2v_jax import mesh as mesh_lib
  from p2v_jax import models
  from p2v_jax import plan2vec as p2v_lib
  p = config.plan2vec
  net, params = models.build_embedding(config, inputs, config.seed + 7)
  optimizer = optax.adam(p.learning_rate)
  chunk = p2v_lib.make_train_chunk(
      net, optimizer, uniform_batch=p.uniform_batch,
      rollout_agents=p.rollout_agents, rollout_horizon=p.rollout_horizon,
      epsilon=p.epsilon, her_fraction=p.her_fraction,
      target_tau=p.target_tau, steps_per_call=_PER_CALL.value,
      refresh_every=p.refresh_every, seed=config.seed,
      huber_delta=p.huber_delta, mesh=mesh, mesh_groups=_GROUPS.value)
  state = mesh_lib.replicate(p2v_lib.init_state(params, optimizer), mesh)
  obs, graph = mesh_lib.replicate((jnp.asarray(inputs), graph), mesh)
  logged = {"loss": [], "mean_target": [], "abs_residual": []}
  for _ in range(steps // _PER_CALL.value):
    state, metrics = chunk(state, obs, graph)
    for name, values in logged.items():
      values.append(float(metrics[f"plan2vec/{name}"]))
  return logged


def train_vae(mesh, ds, steps):
  """The VAE baseline's per-chunk training losses on `mesh` (states)."""
  # pylint: disable-next=import-outside-toplevel
  from p2v_jax.baselines import vae
  losses = []

  class Rows:  # the MetricWriter interface train_vae calls
    def write(self, stage, step, **metrics):
      del stage, step
      losses.append(float(metrics["vae/loss"]))
      return metrics

    def truncate(self, *args):
      del args

  vae.train_vae(ds.obs, steps=steps, steps_per_call=_PER_CALL.value,
                seed=0, writer=Rows(), mesh=mesh, mesh_groups=_GROUPS.value)
  return losses


def _sha(idx):
  return hashlib.sha256(np.ascontiguousarray(idx).tobytes()).hexdigest()


def _relative(a, b):
  return float(np.max(np.abs(np.subtract(a, b))
                      / np.maximum(np.abs(b), 1e-12)))


def main(argv):
  del argv
  # pylint: disable=import-outside-toplevel
  from data_gen import navigation
  from data_gen import layouts
  from experiments.configs import nav
  from p2v_jax import graph as graph_lib
  from p2v_jax import mesh as mesh_lib
  from p2v_jax import models
  config = nav.get_config("c_maze_state,smoke")
  sizes = [int(d) for d in _DEVICES.value]
  if max(sizes) > jax.device_count():
    print(f"error: --devices asks for {max(sizes)} devices, "
          f"{jax.device_count()} available (set XLA_FLAGS="
          f"--xla_force_host_platform_device_count=N)", file=sys.stderr)
    return 1
  ds = navigation.generate(layouts.load_layout("c_maze"),
                           n_rollouts=_ROLLOUTS.value, rollout_len=10,
                           seed=config.seed)
  meshes = [mesh_lib.data_mesh(size) for size in sizes]
  # each stage from the same inputs on every mesh: the first mesh's trained
  # metric for the search, its graph and features for Plan2Vec
  trained = [train_metric(m, ds, config, _STEPS.value) for m in meshes]
  metric, params, _ = trained[0]
  found = [search(m, ds, config, metric, params) for m in meshes]
  graph = graph_lib.from_neighbors(found[0]["idx"], found[0]["score"],
                                   found[0]["valid"], config.graph.min_cost,
                                   config.graph.cost_offset)
  inputs = models.phi_inputs(config, metric, params, ds.obs)
  phi = [train_phi(m, config, inputs, graph, _STEPS.value) for m in meshes]
  vaes = [train_vae(m, ds, _STEPS.value) for m in meshes]
  # end to end: the search with each mesh's own trained metric
  own = [search(m, ds, config, metric, t[1])["idx"]
         for m, t in zip(meshes, trained)]
  rows = [dict(devices=size, local_metric=t[2], plan2vec=p["loss"],
               plan2vec_mean_target=p["mean_target"],
               plan2vec_abs_residual=p["abs_residual"], vae=v,
               neighbors_sha256=_sha(f["idx"]),
               own_metric_neighbors_differ=float(np.mean(o != own[0])))
          for size, t, p, v, f, o in zip(sizes, trained, phi, vaes, found,
                                         own)]
  base = rows[0]
  worst = {k: max(_relative(r[k], base[k]) for r in rows)
           for k in ("local_metric", "plan2vec", "plan2vec_mean_target",
                     "plan2vec_abs_residual", "vae")}
  same = all(r["neighbors_sha256"] == base["neighbors_sha256"] for r in rows)
  param_diff = max(
      float(np.max(np.abs(a - b))) for t in trained[1:]
      for a, b in zip(jax.tree_util.tree_leaves(t[1]),
                      jax.tree_util.tree_leaves(params)))
  report = dict(rows=rows, max_relative_loss_difference=worst,
                tolerance=_TOLERANCE.value, mesh_groups=_GROUPS.value,
                identical_neighbors=same,
                max_metric_param_difference=param_diff, steps=_STEPS.value,
                frames=int(ds.num_frames))
  text = json.dumps(report, indent=2)
  print(text)
  if _OUT.value:
    from p2v_jax import files
    files.write_text(_OUT.value, text + "\n")
  required = ["local_metric"] + (
      ["plan2vec", "plan2vec_mean_target", "plan2vec_abs_residual", "vae"]
      if _GROUPS.value else [])
  ok = all(worst[k] <= _TOLERANCE.value for k in required)
  return 0 if ok and same else 1


if __name__ == "__main__":
  app.run(main)
