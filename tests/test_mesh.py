"""Data-parallel stages on a forced 4-device CPU mesh against one device."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from p2v_jax import mesh as mesh_lib

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_one_device_mesh_is_the_identity_and_bad_sizes_fail():
  mesh = mesh_lib.data_mesh(1)
  assert mesh_lib.describe(mesh) == {"devices": 1, "processes": 1}
  assert mesh_lib.describe(None) == {"devices": 1, "processes": 1}
  with pytest.raises(ValueError, match="devices asked for"):
    mesh_lib.data_mesh(10_000)


def test_grouped_gradient_is_the_batch_mean_gradient():
  """Math check on one device: the mean over 4 fixed slices is the
  batch-mean loss and gradient, and the per-example aux keeps its order."""
  rng = np.random.default_rng(0)
  params = {"w": jnp.asarray(rng.normal(size=(3, 2)), jnp.float32)}
  x = jnp.asarray(rng.normal(size=(8, 3)), jnp.float32)
  y = jnp.asarray(rng.normal(size=(8, 2)), jnp.float32)

  def loss_fn(p, x, y):
    err = x @ p["w"] - y
    return jnp.mean(err ** 2), jnp.sum(err, axis=1)

  (loss, aux), grads = jax.jit(mesh_lib.grouped_value_and_grad(
      loss_fn, 4, None))(params, x, y)
  (want, want_aux), want_grads = jax.value_and_grad(
      loss_fn, has_aux=True)(params, x, y)
  np.testing.assert_allclose(loss, want, rtol=1e-6)
  np.testing.assert_allclose(aux, want_aux, rtol=1e-6)
  np.testing.assert_allclose(grads["w"], want_grads["w"], rtol=1e-5,
                             atol=1e-7)
  rows = mesh_lib.grouped_rows(lambda a: 2.0 * a, 4, None, x)
  np.testing.assert_array_equal(rows, 2.0 * x)
  with pytest.raises(ValueError, match="divide into 3 groups"):
    mesh_lib.grouped_value_and_grad(loss_fn, 3, None)(params, x, y)


@pytest.mark.slow
def test_grouped_stages_are_bit_identical_on_four_devices_and_one(tmp_path):
  """With --mesh_groups=4 the local metric's, Plan2Vec's and the VAE's
  trainings give the same bits on a forced 4-device mesh as on one device
  (without it their bits depend on the mesh size: RESULTS.md). Every
  logged Plan2Vec mean is the same float over 10 chunks, the mean Bellman
  target (a diagnostic outside the gradient) included: its sum took the
  mesh's order before it was made whole (it then differed at 1e-7 in 5 of
  10 chunks)."""
  out = tmp_path / "mesh.json"
  env = dict(os.environ,
             XLA_FLAGS="--xla_force_host_platform_device_count=4",
             MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
  proc = subprocess.run(
      [sys.executable, "-m", "experiments.mesh_check", "--devices=1,4",
       "--steps=100", "--steps_per_call=10", "--rollouts=40",
       "--mesh_groups=4", f"--out={out}"],
      cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
      check=False)
  assert proc.returncode == 0, proc.stderr[-2000:]
  report = json.loads(out.read_text())
  assert [r["devices"] for r in report["rows"]] == [1, 4]
  assert report["mesh_groups"] == 4
  assert report["max_relative_loss_difference"]["local_metric"] == 0.0
  assert report["max_relative_loss_difference"]["plan2vec"] == 0.0
  assert report["max_relative_loss_difference"]["plan2vec_mean_target"] == 0.0
  assert report["max_relative_loss_difference"]["plan2vec_abs_residual"] == 0.0
  assert all(len(r["plan2vec_mean_target"]) == 10 for r in report["rows"])
  assert report["max_metric_param_difference"] == 0.0
  assert report["identical_neighbors"]
  assert report["max_relative_loss_difference"]["vae"] == 0.0
  assert all(r["own_metric_neighbors_differ"] == 0.0 for r in report["rows"])


_IMAGE_CHECK = r"""
import json, sys
import jax, numpy as np, optax
from experiments.configs import nav
from p2v_jax import local_metric as lm_lib, mesh as mesh_lib, models
from p2v_jax.baselines import vae
from p2v_jax.data import pairs as pairs_lib
from p2v_jax.data.dataset import TrajectoryDataset

rng = np.random.default_rng(0)
frames = rng.integers(0, 256, (12, 10, 64, 64)).astype(np.uint8)
ds = TrajectoryDataset(obs=frames.reshape(-1, 64, 64),
                       traj_id=np.repeat(np.arange(12), 10).astype(np.int32),
                       t=np.tile(np.arange(10), 12).astype(np.int32))
config = nav.get_config("c_maze_image,smoke")
c = config.local_metric
tables = pairs_lib.build_pair_tables(ds, np.arange(12), c.max_k)

def metric_params(devices):
  mesh = mesh_lib.data_mesh(devices)
  metric, params = models.build_local_metric(config, ds.obs, 0)
  optimizer = optax.adam(c.learning_rate)
  chunk = lm_lib.make_train_chunk(metric, optimizer, 16, 3, 0, stepwise=True,
                                  mesh=mesh, mesh_groups=2)
  state = mesh_lib.replicate(lm_lib.init_state(params, optimizer), mesh)
  data = lm_lib.PairData.from_tables(ds.obs, tables, mesh)
  for _ in range(2):
    state, _ = chunk(state, data)
  return jax.device_get(state.params)

def vae_params(devices):
  result = vae.train_vae(ds.obs, steps=6, steps_per_call=3, batch_size=8,
                         seed=0, mesh=mesh_lib.data_mesh(devices),
                         mesh_groups=2)
  return jax.device_get(result.params)

def largest(a, b):
  return max(float(np.max(np.abs(x - y))) for x, y in zip(
      jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))

mesh = mesh_lib.data_mesh(2)
frames = lm_lib.PairData.from_tables(ds.obs, tables, mesh).obs
odd = np.arange(21, dtype=np.float32).reshape(7, 3)
split = mesh_lib.split_rows(odd, mesh)
shards = sorted(split.addressable_shards, key=lambda s: s.index[0].start)
print(json.dumps({"local_metric": largest(metric_params(1), metric_params(2)),
                  "vae": largest(vae_params(1), vae_params(2)),
                  "frame_rows_per_device": sorted(
                      s.data.shape[0] for s in frames.addressable_shards),
                  "odd_shards": [np.asarray(s.data).tolist() for s in shards],
                  "gathered": np.asarray(jax.jit(lambda a, i: a[i])(
                      split, np.array([6, 0, 3, 4]))).tolist()}))
"""


@pytest.mark.slow
def test_grouped_conv_trainings_are_bit_identical_on_two_devices_and_one():
  """The conv learners (image local metric, image VAE) under mesh_groups
  run one jitted step at a time: an unrolled run of Adam steps compiles
  to other bits on one device and on two. The metric's frames are split
  over the devices by rows (`mesh_lib.split_rows`), padded to equal parts,
  and a gather from them inside jit is the numpy gather."""
  env = dict(os.environ,
             XLA_FLAGS="--xla_force_host_platform_device_count=2")
  proc = subprocess.run([sys.executable, "-c", _IMAGE_CHECK], cwd=REPO,
                        env=env, capture_output=True, text=True, timeout=600,
                        check=False)
  assert proc.returncode == 0, proc.stderr[-2000:]
  report = json.loads(proc.stdout.strip().splitlines()[-1])
  assert report["local_metric"] == 0.0
  assert report["vae"] == 0.0
  # the local metric's frames are split by rows, never whole on a device
  assert report["frame_rows_per_device"] == [60, 60]
  odd = np.arange(21, dtype=np.float32).reshape(7, 3)
  assert report["odd_shards"] == [odd[:4].tolist(),
                                  np.concatenate([odd[4:], odd[:1]]).tolist()]
  assert report["gathered"] == odd[[6, 0, 3, 4]].tolist()
