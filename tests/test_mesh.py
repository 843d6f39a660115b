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
  (without it their bits depend on the mesh size: RESULTS.md)."""
  out = tmp_path / "mesh.json"
  env = dict(os.environ,
             XLA_FLAGS="--xla_force_host_platform_device_count=4",
             MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
  proc = subprocess.run(
      [sys.executable, "-m", "experiments.mesh_check", "--devices=1,4",
       "--steps=100", "--rollouts=40", "--mesh_groups=4", f"--out={out}"],
      cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
      check=False)
  assert proc.returncode == 0, proc.stderr[-2000:]
  report = json.loads(out.read_text())
  assert [r["devices"] for r in report["rows"]] == [1, 4]
  assert report["mesh_groups"] == 4
  assert report["max_relative_loss_difference"]["local_metric"] == 0.0
  assert report["max_relative_loss_difference"]["plan2vec"] == 0.0
  assert report["max_metric_param_difference"] == 0.0
  assert report["identical_neighbors"]
  assert report["max_relative_loss_difference"]["vae"] == 0.0
  assert all(r["own_metric_neighbors_differ"] == 0.0 for r in report["rows"])
