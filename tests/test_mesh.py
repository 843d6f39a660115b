"""Data-parallel stages on a forced 4-device CPU mesh against one device."""

import json
import os
import subprocess
import sys

import pytest

from p2v_jax import mesh as mesh_lib

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_one_device_mesh_is_the_identity_and_bad_sizes_fail():
  mesh = mesh_lib.data_mesh(1)
  assert mesh_lib.describe(mesh) == {"devices": 1, "processes": 1}
  assert mesh_lib.describe(None) == {"devices": 1, "processes": 1}
  with pytest.raises(ValueError, match="devices asked for"):
    mesh_lib.data_mesh(10_000)


@pytest.mark.slow
def test_four_devices_match_one(tmp_path):
  out = tmp_path / "mesh.json"
  env = dict(os.environ,
             XLA_FLAGS="--xla_force_host_platform_device_count=4",
             MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
  proc = subprocess.run(
      [sys.executable, "-m", "experiments.mesh_check", "--devices=1,4",
       "--steps=100", "--rollouts=40", f"--out={out}"],
      cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
      check=False)
  assert proc.returncode == 0, proc.stderr[-2000:]
  report = json.loads(out.read_text())
  assert [r["devices"] for r in report["rows"]] == [1, 4]
  assert report["max_relative_loss_difference"]["local_metric"] <= 1e-5
  assert report["max_relative_loss_difference"]["vae"] <= 1e-5
  assert report["identical_neighbors"]
  one, four = (r["plan2vec"] for r in report["rows"])
  assert abs(four[0] - one[0]) <= 1e-5 * abs(one[0])  # the first chunk
